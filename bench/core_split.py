"""
Where a setpoint's time goes inside the compiled core: µs per point of each stage.

    python bench/core_split.py [--points 1000] [--repeats 15]

A fixed smooth trajectory (``SinusoidalMotion.random`` of seed 2026, 1 kHz, a constant
external wrench: bench/batch.py's ``make_table``, also the first motion of
bench/pipeline.py's random stream) is first solved point by point with ``gmres`` (the whole
``newton_euler.setpoint`` kernel), keeping every point's motion, A and b.  Then each
stage's kernels run alone over all the points, in a compiled loop (one Python call a stage,
the best of ``--repeats``), on those stored values:

  inputs          validation, quaternion → R (``rotation_from_inputs``)
  IK              ``setpoint_kinematics`` without the motion, each point warm-started as in
                  the pipeline: the extrapolated last solutions, the last inverse Jacobians
  leg Jacobians   J, J⁻¹ and condition number of the six legs at the solution
  motion          the whole ``setpoint_kinematics`` less the IK: leg Jacobians, the actuator
                  Jacobian and its condition, joint rates/accelerations, link motion
  rates           ``leg_rates`` of the six legs alone (Eqs. 3–13)
  A, b            ``assemble``, ``right_hand_side``
  factorisation   the block elimination of A (``joint_geometry`` + ``block_factor``)
  block apply     one x = M·b, and one sparse product A·x
  GMRES           ``solve_gmres`` along the points (lagged preconditioner, warm starts; its
                  refactorisations included), then ``finish``
  residual        ``relative_residual``; ``finish`` alone

then the whole ``setpoint`` kernel along the points (gmres and block), for the sum.
Iterations, factorisations and IK steps are counted.  Last, ``solve_batch`` of the points
with one and with two threads (median and best of ``--repeats``); ``--batch-only`` prints
only that (public API only: it runs on any checkout, for a before/after in one run).
"""
import argparse
import time

from batch import make_table
import numba
from numba import njit
import numpy as np
from rrrp_dynamics import kinematics as kin
from rrrp_dynamics import newton_euler as ne
from rrrp_dynamics.dynamics import InverseDynamics
try:
    from rrrp_dynamics import system_layout as layout
    from rrrp_dynamics.kernel_state import StreamState
except ImportError:          # a checkout before the layout module: --batch-only runs alone
    layout = StreamState = None

N_LEGS = 6
#: The columns of bench/batch.py's table after its time: position, quaternion, twist,
#: acceleration, wrench.
TABLE_COLUMNS = ((1, 4), (4, 8), (8, 14), (14, 20), (20, 26))


def table_columns(table):
    """Return the (position, quaternion, twist, accel, wrench) columns of a table."""
    return tuple(table[:, start:stop] for start, stop in TABLE_COLUMNS)


def trajectory(table):
    """Return the inputs (points, INPUT_SIZE) of a table of bench/batch.py's."""
    inputs = np.zeros((len(table), layout.INPUT_SIZE))
    for name, column in zip(('position', 'quaternion', 'twist', 'acceleration', 'wrench'),
                            table_columns(table)):
        inputs[:, layout.INPUT[name]] = column
    inputs[:, layout.INPUT['gravity']] = (0.0, 0.0, -9.81)
    return inputs


@njit
def record(inputs, model, stream, outs, datas, rhss):
    """Run ``setpoint`` along the rows, keeping each row's out, A and b."""
    stats, info = np.zeros(layout.STATS_SIZE), np.zeros(kin.INFO_SIZE + 1)
    total = 0
    for row in range(len(inputs)):
        status = ne.setpoint(inputs[row], 0, model, stream, outs[row],
                             layout.motion_views(outs[row]), stats, info)
        if status != 0:
            return -status
        total += int(stats[layout.STAT_ITERATIONS])
        datas[row, :] = stream.data
        rhss[row, :] = stream.rhs
    return total


@njit
def whole(inputs, model, stream, out):
    """Run the whole ``setpoint`` kernel along the rows (one stream)."""
    stats, info = np.zeros(layout.STATS_SIZE), np.zeros(kin.INFO_SIZE + 1)
    motion = layout.motion_views(out)
    for row in range(len(inputs)):
        ne.setpoint(inputs[row], 0, model, stream, out, motion, stats, info)
    return stream.counters[ne.FACTORISATIONS]


@njit
def stage_inputs(inputs):
    rotation, info = np.empty((3, 3)), np.zeros(kin.INFO_SIZE)
    for row in range(len(inputs)):
        ne.rotation_from_inputs(inputs[row], 0, rotation, info)
    return 0


@njit
def solution_inverses(outs):
    """Return the inverse leg Jacobians at every row's solution (the next row's warm start)."""
    inverses, jac, work = np.empty((len(outs), N_LEGS, 6, 6)), np.empty((6, 6)), np.empty((6, 6))
    for row in range(len(outs)):
        rot, org = kin.motion_views(outs[row])[3:5]
        for j in range(N_LEGS):
            kin.leg_jacobian(rot[j], org[j], jac)
            kin.invert(jac, inverses[row, j], work)
    return inverses


@njit
def stage_kinematics(inputs, outs, inverses, legs, motion_wanted, out):
    """
    Run setpoint_kinematics on every row, warm-started as in the pipeline.

    Each row starts at the extrapolation of the last three rows' solutions (stored), with
    the previous row's inverse Jacobians; returns the sum of the IK steps (the leg that needs
    most).
    """
    q, jac_inv = np.empty((N_LEGS, 6)), np.empty((N_LEGS, 6, 6))
    rotation, info = np.empty((3, 3)), np.zeros(kin.INFO_SIZE)
    motion = layout.motion_views(out)
    steps = 0
    for row in range(3, len(inputs)):
        ne.warm_start(outs[row - 3:row, layout.MOTION_Q:layout.MOTION_Q_STOP], 3,
                      q.reshape(q.size))
        jac_inv[:, :, :] = inverses[row - 1]
        ne.rotation_from_inputs(inputs[row], 0, rotation, info)
        kin.setpoint_kinematics(inputs[row, layout.POSITION:layout.POSITION_STOP], rotation,
                                inputs[row, layout.TWIST:layout.TWIST_STOP],
                                inputs[row, layout.ACCELERATION:layout.ACCELERATION_STOP], q,
                                jac_inv, True, legs, motion_wanted, motion, info)
        steps += int(motion[-1][layout.IK_ITERATIONS])
    return steps


@njit
def stage_warm_copies(outs, inverses):
    """Copy the warm starts as stage_kinematics does (to subtract from it)."""
    q, jac_inv = np.empty((N_LEGS, 6)), np.empty((N_LEGS, 6, 6))
    total = 0.0
    for row in range(3, len(outs)):
        ne.warm_start(outs[row - 3:row, layout.MOTION_Q:layout.MOTION_Q_STOP], 3,
                      q.reshape(q.size))
        jac_inv[:, :, :] = inverses[row - 1]
        total += q[0, 0] + jac_inv[0, 0, 0]
    return total


@njit
def stage_leg_jacobians(outs, jacobian_scale, inverse_scale):
    jac, jac_inv, work = np.empty((6, 6)), np.empty((6, 6)), np.empty((6, 6))
    total = 0.0
    for row in range(len(outs)):
        rot, org = kin.motion_views(outs[row])[3:5]
        for j in range(N_LEGS):
            kin.leg_jacobian(rot[j], org[j], jac)
            kin.invert(jac, jac_inv, work)
            total += kin.frobenius_condition(jac, jac_inv, jacobian_scale, inverse_scale)
    return total


@njit
def stage_rates(inputs, outs, legs):
    com_local = legs.com_local
    jac, jac_inv, work = np.empty((6, 6)), np.empty((6, 6)), np.empty((6, 6))
    lever, scratch = np.empty(3), np.empty((4, 6))
    for row in range(len(outs)):
        (_, qd, qdd, rot, org, body_twist, body_twist_rate, com, com_acceleration,
         _) = kin.motion_views(outs[row])
        for j in range(N_LEGS):
            kin.leg_jacobian(rot[j], org[j], jac)
            kin.invert(jac, jac_inv, work)
        for j in range(N_LEGS):
            for c in range(3):
                lever[c] = org[j, 5, c] - inputs[row, c]
            kin.leg_rates(jac, jac_inv, lever, inputs[row, layout.TWIST:layout.TWIST_STOP],
                          inputs[row, layout.ACCELERATION:layout.ACCELERATION_STOP], com_local,
                          rot[j], org[j], qd[j], qdd[j], body_twist[j], body_twist_rate[j],
                          com[j], com_acceleration[j], scratch)
    return 0


@njit
def stage_leg_inverses(outs):
    """Compute the six J, J⁻¹ of stage_rates alone (to subtract from it)."""
    jac, jac_inv, work = np.empty((6, 6)), np.empty((6, 6)), np.empty((6, 6))
    for row in range(len(outs)):
        rot, org = kin.motion_views(outs[row])[3:5]
        for j in range(N_LEGS):
            kin.leg_jacobian(rot[j], org[j], jac)
            kin.invert(jac, jac_inv, work)
    return 0


@njit
def stage_assemble(outs, src, sign, data):
    for row in range(len(outs)):
        rot, org = kin.motion_views(outs[row])[3:5]
        ne.assemble(rot, org, src, sign, data)
    return 0


@njit
def stage_rhs(inputs, outs, mass, inertia, platform_mass, platform_com, platform_inertia, rhs):
    rotation, info = np.empty((3, 3)), np.zeros(kin.INFO_SIZE)
    for row in range(len(outs)):
        ne.rotation_from_inputs(inputs[row], 0, rotation, info)
        (_, _, _, rot, org, body_twist, body_twist_rate, com, com_acceleration,
         _) = kin.motion_views(outs[row])
        values = inputs[row]
        ne.right_hand_side(values[layout.POSITION:layout.POSITION_STOP], rotation,
                           values[layout.TWIST:layout.TWIST_STOP],
                           values[layout.ACCELERATION:layout.ACCELERATION_STOP],
                           values[layout.WRENCH:layout.WRENCH_STOP],
                           values[layout.GRAVITY:layout.GRAVITY_STOP], mass, inertia,
                           platform_mass, platform_com, platform_inertia, rot, org, body_twist,
                           body_twist_rate, com, com_acceleration, True, rhs)
    return 0


@njit
def stage_factor(outs, preconditioner):
    (joint_origins, joint_axes, leg_lu, leg_pivots, leg_n, platform_lu,
     platform_pivots) = preconditioner
    for row in range(len(outs)):
        rot, org = kin.motion_views(outs[row])[3:5]
        ne.joint_geometry(rot, org, joint_origins, joint_axes)
        ne.block_factor(joint_origins, joint_axes, leg_lu, leg_pivots, leg_n, platform_lu,
                        platform_pivots)
    return 0


@njit
def stage_apply(rhss, preconditioner, x):
    (joint_origins, joint_axes, leg_lu, leg_pivots, leg_n, platform_lu,
     platform_pivots) = preconditioner
    for row in range(len(rhss)):
        ne.block_apply(joint_origins, joint_axes, leg_lu, leg_pivots, leg_n, platform_lu,
                       platform_pivots, True, rhss[row], x)
    return 0


@njit
def stage_multiply(datas, indptr, indices, x, out):
    for row in range(len(datas)):
        ne.multiply(indptr, indices, datas[row], x, out)
    return 0


@njit
def stage_gmres(outs, datas, rhss, indptr, indices, model, preconditioner, x):
    """solve_gmres + finish along the rows; returns (iterations, factorisations)."""
    (joint_origins, joint_axes, leg_lu, leg_pivots, leg_n, platform_lu,
     platform_pivots) = preconditioner
    counters, history = np.zeros(ne.COUNTERS, np.int64), np.zeros((3, rhss.shape[1]))
    forces, stats, info = np.empty(6), np.zeros(2), np.zeros(kin.INFO_SIZE)
    total = 0
    for row in range(len(rhss)):
        motion = kin.motion_views(outs[row])
        qd, rot, org = motion[1], motion[3], motion[4]
        rhs = rhss[row]
        b_norm = np.sqrt(np.dot(rhs, rhs))
        status, iterations, residual = ne.solve_gmres(
            indptr, indices, datas[row], rhs, b_norm, True, model.settings[0], counters,
            history, joint_origins, joint_axes, leg_lu, leg_pivots, leg_n, platform_lu,
            platform_pivots, rot, org, x)
        ne.finish(x, b_norm, residual, iterations, rot, qd, model.settings,
                  model.leg_viscous_friction, model.leg_coulomb_friction,
                  model.leg_coulomb_velocity, counters, history, forces, stats, info)
        total += iterations
    return total, counters[ne.FACTORISATIONS]


@njit
def stage_residual(outs, datas, rhss, indptr, indices):
    total = 0.0
    for row in range(len(rhss)):
        x = outs[row, layout.OUT_X:]
        total += ne.relative_residual(indptr, indices, datas[row], x, rhss[row], 1.0)
    return total


@njit
def stage_finish(outs, model):
    counters = np.zeros(ne.COUNTERS, np.int64)
    history = np.zeros((3, layout.EXACT_SIZE))
    forces, stats, info = np.empty(6), np.zeros(2), np.zeros(kin.INFO_SIZE)
    for row in range(len(outs)):
        motion = kin.motion_views(outs[row])
        ne.finish(outs[row, layout.OUT_X:], 1.0, 0.0, 1, motion[3], motion[1], model.settings,
                  model.leg_viscous_friction, model.leg_coulomb_friction,
                  model.leg_coulomb_velocity, counters, history, forces, stats, info)
    return 0


def best(function, repeats, *args):
    """Best wall time (s) of function(*args) over repeats calls, and its last result."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        result = function(*args)
        times.append(time.perf_counter() - start)
    return min(times), result


def fresh_stream(dyn):
    """Return a fresh copy of an InverseDynamics' stream arrays (warm starts forgotten)."""
    stream = StreamState(**{name: a.copy() for name, a in dyn._stream._asdict().items()})
    stream.q_warm[:] = dyn.model.q_home
    stream.counters[:] = 0
    return stream


def print_batch_times(table, repeats):
    """Print solve_batch's wall time on the rows, gmres and block, one and two threads."""
    columns = table_columns(table)
    print(f'\nsolve_batch of {len(table)} points, median / best of {repeats} (ms):')
    for solver in ('gmres', 'block'):
        dyn = InverseDynamics(solver=solver)
        for count in (1, 2):
            dyn.solve_batch(*columns, threads=count)
            times = []
            for _ in range(repeats):
                start = time.perf_counter()
                result = dyn.solve_batch(*columns, threads=count)
                times.append(1e3 * (time.perf_counter() - start))
            print(f'  {solver:<6} {count} thread(s) '
                  f'{np.median(times):6.1f} / {min(times):6.1f}   solver iterations a point '
                  f'{np.mean(result.solver_iterations):.2f}')


def main():
    parser = argparse.ArgumentParser(description=__doc__.strip().split('\n')[0])
    parser.add_argument('--points', type=int, default=1000)
    parser.add_argument('--repeats', type=int, default=15)
    parser.add_argument('--batch-only', action='store_true',
                        help='print only the solve_batch times (public API)')
    args = parser.parse_args()
    table = make_table(args.points)     # its first motion: t, position, quaternion, …
    if args.batch_only:
        print_batch_times(table, args.repeats)
        return
    inputs = trajectory(table)
    numba.set_num_threads(1)
    n = args.points
    gmres, block = InverseDynamics(), InverseDynamics(solver='block')
    model, size = gmres._model_arrays, gmres.size
    legs = gmres.kinematics.geometry
    mass, inertia = model.mass, model.inertia
    platform = model.platform_mass, model.platform_com, model.platform_inertia
    src, sign, indices, indptr = model.src, model.sign, model.indices, model.indptr
    outs = np.zeros((n, layout.out_size(True)))
    datas, rhss = np.zeros((n, len(src))), np.zeros((n, size))
    start = time.perf_counter()
    total_iterations = record(inputs, model, fresh_stream(gmres), outs, datas, rhss)
    print(f'compiled the harness in {time.perf_counter() - start:.1f} s; {n} points, '
          f'gmres iterations {total_iterations / n:.2f} a point')
    preconditioner = tuple(a.copy() for a in gmres._preconditioner)
    out, x, product = np.zeros(layout.out_size(True)), np.zeros(size), np.zeros(size)
    data, rhs = np.zeros(len(src)), np.zeros(size)
    jac_scale, inv_scale = legs.jacobian_scale, legs.inverse_scale
    inverses = solution_inverses(outs)
    block_model = block._model_arrays
    stages = [
        ('inputs', stage_inputs, (inputs,)),
        ('warm-start copies', stage_warm_copies, (outs, inverses)),
        ('IK (with inputs)', stage_kinematics, (inputs, outs, inverses, legs, False, out)),
        ('kinematics (IK + motion, with inputs)', stage_kinematics,
         (inputs, outs, inverses, legs, True, out)),
        ('  leg J, J⁻¹, condition ×6', stage_leg_jacobians, (outs, jac_scale, inv_scale)),
        ('  leg J, J⁻¹ ×6', stage_leg_inverses, (outs,)),
        ('  leg J, J⁻¹ ×6 + rates ×6', stage_rates, (inputs, outs, legs)),
        ('assemble A', stage_assemble, (outs, src, sign, data)),
        ('right-hand side b (with inputs)', stage_rhs,
         (inputs, outs, mass, inertia, *platform, rhs)),
        ('block factorisation', stage_factor, (outs, preconditioner)),
        ('block apply (x = M b)', stage_apply, (rhss, preconditioner, x)),
        ('sparse product A x', stage_multiply, (datas, indptr, indices, x, product)),
        ('GMRES (solve_gmres + finish)', stage_gmres,
         (outs, datas, rhss, indptr, indices, model, preconditioner, x)),
        ('relative residual', stage_residual, (outs, datas, rhss, indptr, indices)),
        ('finish', stage_finish, (outs, model)),
    ]
    times, results = {}, {}
    for name, function, stage_args in stages:
        function(*stage_args)                             # compile
        times[name], results[name] = best(function, args.repeats, *stage_args)
    whole(inputs, model, fresh_stream(gmres), out)
    whole_gmres = min(best(lambda: whole(inputs, model, fresh_stream(gmres), out), 1)[0]
                      for _ in range(args.repeats))
    whole_block = min(best(lambda: whole(inputs, block_model, fresh_stream(block), out), 1)[0]
                      for _ in range(args.repeats))
    us = {name: 1e6 * t / n for name, t in times.items()}
    print(f'\nµs per point, best of {args.repeats} (one thread)')
    for name, value in us.items():
        print(f'  {name:<40} {value:7.2f}')
    ik_steps = results['IK (with inputs)']
    iterations, factorisations = results['GMRES (solve_gmres + finish)']
    print(f'\nIK Newton steps (the leg that needs most) {ik_steps / (n - 3):.2f} a point; GMRES '
          f'{iterations / n:.2f} iterations and {factorisations / n:.3f} factorisations a '
          'point')
    derived = {
        'IK': us['IK (with inputs)'] - us['inputs'] - us['warm-start copies'],
        'conditions and actuator Jacobian': (us['kinematics (IK + motion, with inputs)']
                                             - us['IK (with inputs)']
                                             - (us['  leg J, J⁻¹ ×6 + rates ×6']
                                                - us['  leg J, J⁻¹ ×6'])),
        'joint rates, link motion': us['  leg J, J⁻¹ ×6 + rates ×6'] - us['  leg J, J⁻¹ ×6'],
        'GMRES less its factorisations': (us['GMRES (solve_gmres + finish)']
                                          - factorisations / n * us['block factorisation']),
    }
    print('derived:')
    for name, value in derived.items():
        print(f'  {name:<40} {value:7.2f}')
    print(f'\nwhole setpoint kernel along the points: gmres {1e6 * whole_gmres / n:.2f}, '
          f'block {1e6 * whole_block / n:.2f} µs a point')
    print_batch_times(table, args.repeats)


if __name__ == '__main__':
    main()
