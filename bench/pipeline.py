"""Per-setpoint cost of the inverse-dynamics pipeline, by stage and solver variant.

    python bench/pipeline.py [--setpoints 3000] [--literal-every 30]

Streams the paper's spiral (condition 3) at 1 kHz and random smooth motions (1 kHz) through
three variants, side by side in one run:

  literal   the paper's pipeline as printed: IK from q_home every time, assemble, scipy GMRES
            from x0 = 0 with no preconditioner (unrestarted: restart = n, as the paper's
            Arnoldi process; with scipy's default restart of 20 it does not converge at all);
            run on every N-th setpoint only (it is slow);
  gmres     the default: warm-started IK (chord steps with the previous Jacobian), GMRES
            warm-started from the previous x and preconditioned with a lagged sparse LU;
  direct    sparse LU of every matrix.

For each: median / p99 / max µs of the stages (IK, link motion, assembly = A and b, solve =
linear solve + results) and of the whole ``InverseDynamics.solve`` call (quaternion input,
as the node calls it), the largest relative residual and the largest actuator-force
difference to ``direct``.  Prints the ratio literal / default of the median totals.
"""
import argparse
import time

import numpy as np
import scipy.sparse.linalg as spla

from rrrp_dynamics.dynamics import InverseDynamics
from rrrp_dynamics.rotation import matrix_to_quaternion
from rrrp_dynamics.trajectory import SinusoidalMotion, paper_state, paper_wrench_on_platform

STAGES = ('ik', 'link motion', 'assembly', 'solve')


def setpoint_streams(count):
    """(name, list of (position, rotation, quaternion, twist, accel, wrench))."""
    dt = 1e-3
    spiral = []
    for k in range(count):
        s = paper_state(k * dt)
        spiral.append((s.position, s.rotation, matrix_to_quaternion(s.rotation), s.twist,
                       s.accel, paper_wrench_on_platform(k * dt, s.rotation)))
    yield 'paper spiral, condition 3', spiral
    rng = np.random.default_rng(2026)
    smooth = []
    for _ in range(3):
        motion = SinusoidalMotion.random(rng)
        wrench = rng.uniform(-20, 20, 6) * [1, 1, 1, 0.1, 0.1, 0.1]
        for k in range(count // 3):
            s = motion.state(k * dt)
            smooth.append((s.position, s.rotation, matrix_to_quaternion(s.rotation), s.twist,
                           s.accel, wrench))
    yield 'random smooth motions (±15 mm, ±5°, 0.2–3 Hz)', smooth


def literal_solve(matrix, rhs):
    n = matrix.shape[0]
    counter = [0]
    x, _ = spla.gmres(matrix, rhs, x0=np.zeros(n), rtol=1e-12, atol=0.0, restart=n,
                      maxiter=10, callback=lambda _: counter.__setitem__(0, counter[0] + 1),
                      callback_type='pr_norm')
    return x, counter[0], float(np.linalg.norm(matrix @ x - rhs) / np.linalg.norm(rhs))


def run_stages(variant, stream, every):
    dyn = InverseDynamics(solver='direct' if variant == 'direct' else 'gmres')
    q_home = dyn.model.q_home
    times = {stage: [] for stage in STAGES}
    forces, residuals, iterations = {}, [], []
    for k, (p, rot, _, twist, accel, wrench) in enumerate(stream):
        if k % every:
            continue
        t0 = time.perf_counter()
        solution = dyn.kinematics.inverse(p, rot, q_home if variant == 'literal' else None)
        t1 = time.perf_counter()
        motion = dyn.kinematics.link_motion(solution, p, twist, accel)
        t2 = time.perf_counter()
        matrix = dyn.assemble(motion)
        rhs = dyn.right_hand_side(motion, p, rot, twist, accel, wrench, dyn.gravity)
        t3 = time.perf_counter()
        if variant == 'literal':
            x, its, res = literal_solve(matrix, rhs)
        else:
            x, its, res = dyn.solve_linear(matrix, rhs)
        result = dyn.result(motion, x, its, res)
        t4 = time.perf_counter()
        for stage, dt in zip(STAGES, (t1 - t0, t2 - t1, t3 - t2, t4 - t3)):
            times[stage].append(dt * 1e6)
        forces[k] = result.actuator_forces
        residuals.append(res)
        iterations.append(its)
    return times, forces, residuals, iterations


def run_total(variant, stream, every):
    if variant == 'literal':
        return None
    dyn = InverseDynamics(solver=variant)
    totals = []
    for k, (p, _, quaternion, twist, accel, wrench) in enumerate(stream):
        if k % every:
            continue
        t0 = time.perf_counter()
        dyn.solve(p, quaternion, twist, accel, wrench)
        totals.append((time.perf_counter() - t0) * 1e6)
    return totals


def stats(values):
    v = np.asarray(values)
    return f'{np.median(v):8.0f} {np.percentile(v, 99):8.0f} {np.max(v):8.0f}'


def main():
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--setpoints', type=int, default=3000)
    parser.add_argument('--literal-every', type=int, default=30,
                        help='run the literal pipeline on every N-th setpoint (default 30)')
    args = parser.parse_args()
    print(f'{"variant":<8} {"stage":<12} {"median":>8} {"p99":>8} {"max":>8}   µs')
    for name, stream in setpoint_streams(args.setpoints):
        print(f'\n== {name}: {len(stream)} setpoints at 1 kHz')
        results = {}
        for variant in ('direct', 'gmres', 'literal'):
            every = args.literal_every if variant == 'literal' else 1
            times, forces, residuals, iterations = run_stages(variant, stream, every)
            totals = run_total(variant, stream, every)
            stage_sum = np.sum([times[s] for s in STAGES], axis=0)
            results[variant] = (forces, residuals, iterations, stage_sum, totals)
            for stage in STAGES:
                print(f'{variant:<8} {stage:<12} {stats(times[stage])}')
            print(f'{variant:<8} {"stages sum":<12} {stats(stage_sum)}')
            if totals is not None:
                print(f'{variant:<8} {"solve() call":<12} {stats(totals)}')
        direct_forces = results['direct'][0]
        print()
        for variant, (forces, residuals, iterations, stage_sum, _) in results.items():
            diff = max(np.max(np.abs(f - direct_forces[k])) for k, f in forces.items())
            print(f'{variant:<8} samples {len(forces):5d}  solver iterations mean '
                  f'{np.mean(iterations):6.1f} max {np.max(iterations):4d}  max relative '
                  f'residual {np.max(residuals):.1e}  max |f − f_direct| {diff:.1e} N')
        literal = np.median(results['literal'][3])
        default = np.median(results['gmres'][3])
        print(f'ratio literal / default (median of the stage sums): {literal / default:.0f}×'
              f'  ({literal:.0f} µs / {default:.0f} µs)')


if __name__ == '__main__':
    main()
