"""
Benchmark: the dynamics regressor's setpoints per second (issue 20's target: ≥ 10,000/s).

A smooth random motion about home (the one base_parameters excites with), the regressor of
``--params`` (default payload,links,friction) over it, with one thread and with all; beside
it solve_batch over the same rows (the forces alone) in one thread.  Prints the figures;
asserts nothing.

    PYTHONPATH=$PWD python bench/regressor.py [--rows 20000] [--params payload,links,friction]
"""
import argparse
import time

from rrrp_dynamics import InverseDynamics
from rrrp_dynamics.base_parameters import excitation


def best_of(repeats, function):
    """Return the shortest of repeats timed calls (s)."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        times.append(time.perf_counter() - start)
    return min(times)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--rows', type=int, default=20000)
    parser.add_argument('--params', default='payload,links,friction')
    parser.add_argument('--repeats', type=int, default=3)
    args = parser.parse_args()
    dynamics = InverseDynamics()
    motion = excitation(dynamics.model, args.rows)
    dynamics.regressor(tuple(part[:8] for part in motion), args.params)   # load the kernel
    for formulation in ('exact', 'paper'):
        dynamics = InverseDynamics(formulation=formulation)
        one = best_of(args.repeats, lambda: dynamics.regressor(motion, args.params, threads=1))
        every = best_of(args.repeats, lambda: dynamics.regressor(motion, args.params))
        solve = best_of(args.repeats, lambda: dynamics.solve_batch(*motion, threads=1))
        print(f'{formulation}: regressor of {args.params} over {args.rows} setpoints: '
              f'{args.rows / one:,.0f} setpoints/s in one thread, {args.rows / every:,.0f}/s '
              f'in all; solve_batch (forces only) {args.rows / solve:,.0f}/s in one thread')


if __name__ == '__main__':
    main()
