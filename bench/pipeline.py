"""
Per-setpoint cost of the whole inverse-dynamics pipeline, by solver.

    python bench/pipeline.py [--setpoints 3000] [--literal-every 30]

Streams the paper's spiral (condition 3) at 1 kHz and random smooth motions (1 kHz) through
the solvers, side by side in one run, each a whole ``InverseDynamics.solve`` call with a
quaternion input, as the node calls it (validation, IK, link motion, A and b, the solve, the
results — one compiled kernel):

  gmres     the default: GMRES warm-started from the extrapolated last solutions,
            preconditioned with a lagged block elimination of a recent A;
  block     the block elimination of this A (exact);
  direct    scipy's sparse LU of every A (the kernel assembles, scipy factorises);
  literal   the paper's pipeline as printed, on every N-th setpoint only (it is slow): IK
            from q_home every time, then scipy's GMRES from x0 = 0 with no preconditioner
            (unrestarted: restart = n, as the paper's Arnoldi process; with scipy's default
            restart of 20 it does not converge at all).  Its IK and assembly are the
            compiled ones (the kernel with ``block`` after ``reset()``), which adds about
            10 µs to ~70 ms.

For each: median / p99 / max µs, solver iterations a setpoint (mean, max), the largest
relative residual and the largest actuator-force difference to ``direct``; then the ratio
literal / default of the median times.  The kernels are compiled (or loaded from numba's
cache) before anything is timed.
"""
import argparse
import time

import numpy as np
from rrrp_dynamics.dynamics import InverseDynamics, warm_up
from rrrp_dynamics.rotation import matrix_to_quaternion
from rrrp_dynamics.system_layout import ACTUATOR_BLOCK, BLOCK_FORCES, force_column
from rrrp_dynamics.trajectory import paper_state, paper_wrench_on_platform, SinusoidalMotion
import scipy.sparse.linalg as spla

SOLVERS = ('direct', 'gmres', 'block')


def setpoint_streams(count):
    """(name, list of (position, quaternion, twist, accel, wrench)) at 1 kHz."""
    dt = 1e-3
    spiral = []
    for k in range(count):
        s = paper_state(k * dt)
        spiral.append((s.position, matrix_to_quaternion(s.rotation), s.twist, s.accel,
                       paper_wrench_on_platform(k * dt, s.rotation)))
    yield 'paper spiral, condition 3', spiral
    rng = np.random.default_rng(2026)
    smooth = []
    for _ in range(3):
        motion = SinusoidalMotion.random(rng)
        wrench = rng.uniform(-20, 20, 6) * [1, 1, 1, 0.1, 0.1, 0.1]
        for k in range(count // 3):
            s = motion.state(k * dt)
            smooth.append((s.position, matrix_to_quaternion(s.rotation), s.twist, s.accel,
                           wrench))
    yield 'random smooth motions (±15 mm, ±5°, 0.2–3 Hz)', smooth


def literal_solve(dyn, setpoint):
    """Run the literal paper pipeline: (forces, GMRES iterations, relative residual)."""
    dyn.reset()                                     # IK from q_home
    result = dyn.solve(*setpoint)
    matrix, rhs = dyn.linear_system()
    n = matrix.shape[0]
    counter = [0]
    x, _ = spla.gmres(matrix, rhs, x0=np.zeros(n), rtol=1e-12, atol=0.0, restart=n,
                      maxiter=10, callback=lambda _: counter.__setitem__(0, counter[0] + 1),
                      callback_type='pr_norm')
    z4 = result.motion.rotation[:, 3, :, 2]
    first = force_column(ACTUATOR_BLOCK, 0, 0)             # f_4j of the legs
    forces = np.einsum('jc,jc->j', x[first:first + BLOCK_FORCES].reshape(6, 3), z4)
    return forces, counter[0], float(np.linalg.norm(matrix @ x - rhs) / np.linalg.norm(rhs))


def run(variant, stream, every):
    """Return times (µs), forces by index, residuals and iterations of one variant."""
    dyn = InverseDynamics(solver='block' if variant == 'literal' else variant)
    times, forces, residuals, iterations = [], {}, [], []
    for k, setpoint in enumerate(stream):
        if k % every:
            continue
        start = time.perf_counter()
        if variant == 'literal':
            f, its, res = literal_solve(dyn, setpoint)
        else:
            result = dyn.solve(*setpoint)
            f, its, res = result.actuator_forces, result.solver_iterations, result.residual
        times.append((time.perf_counter() - start) * 1e6)
        forces[k] = f
        iterations.append(its)
        residuals.append(res)
    return times, forces, residuals, iterations


def stats(values):
    v = np.asarray(values)
    return f'{np.median(v):9.1f} {np.percentile(v, 99):9.1f} {np.max(v):9.1f}'


def main():
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--setpoints', type=int, default=3000)
    parser.add_argument('--literal-every', type=int, default=30,
                        help='run the literal pipeline on every N-th setpoint (default 30)')
    args = parser.parse_args()
    print(f'kernels ready in {warm_up():.2f} s (warm_up(): compiled, or loaded from the '
          'cache, and run once)')
    print(f'{"variant":<8} {"median":>9} {"p99":>9} {"max":>9}   µs a whole solve() call')
    for name, stream in setpoint_streams(args.setpoints):
        print(f'\n== {name}: {len(stream)} setpoints at 1 kHz')
        results = {}
        for variant in SOLVERS + ('literal',):
            every = args.literal_every if variant == 'literal' else 1
            results[variant] = run(variant, stream, every)
            print(f'{variant:<8} {stats(results[variant][0])}')
        direct_forces = results['direct'][1]
        print()
        for variant, (_, forces, residuals, iterations) in results.items():
            diff = max(np.max(np.abs(f - direct_forces[k])) for k, f in forces.items())
            print(f'{variant:<8} samples {len(forces):5d}  solver iterations mean '
                  f'{np.mean(iterations):6.2f} max {np.max(iterations):4d}  max relative '
                  f'residual {np.max(residuals):.1e}  max |f − f_direct| {diff:.1e} N')
        literal = np.median(results['literal'][0])
        default = np.median(results['gmres'][0])
        print(f'ratio literal / default (medians): {literal / default:.0f}×'
              f'  ({literal:.0f} µs / {default:.1f} µs)')


if __name__ == '__main__':
    main()
