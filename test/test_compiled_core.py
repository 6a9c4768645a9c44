"""
The compiled core (issue 10) on every solver and formulation.

Against the virtual-power reference (test_dynamics.py has the closed-form Stewart case and
the power balance on every solver); typed errors from inside the kernels; the parallel batch
path (independent of the thread count, first bad row in row order, two callers at once).
The helpers for a read-only install are used by test_kernel_cache.py.
"""
import os
from pathlib import Path
import subprocess
import threading

from fuzz_setpoints import long_stroke_model_dict, SINGULAR_YAW
import numpy as np
import pytest
import reference_dynamics as ref
from rrrp_dynamics.dynamics import InverseDynamics
from rrrp_dynamics.errors import InputError, KinematicsError, SolverError
from rrrp_dynamics.model import default_model_dict, model_from_dict
from rrrp_dynamics.rotation import matrix_to_quaternion, rpy_to_matrix
from rrrp_dynamics.trajectory import paper_condition, paper_state, SinusoidalMotion
from test_dynamics import assert_forces_close, reference_forces

SOLVERS = ('gmres', 'block', 'direct')
FORMULATIONS = ('exact', 'paper')
HOME = np.array([0.0, 0.0, 0.295])
IDENTITY = np.array([0.0, 0.0, 0.0, 1.0])
ZERO = np.zeros(6)
PACKAGE = Path(__file__).resolve().parents[1] / 'rrrp_dynamics'


def _zero_izz(data):
    """L3 without axial inertia: the paper formulation is then the exact physics."""
    data['links']['L3']['inertia'] = [8.8e-4, 8.8e-4, 0.0]
    return data


def _model_and_params(formulation):
    """(model, reference parameters) on which the formulation is the reference's physics."""
    if formulation == 'exact':
        return None, ref.spec_parameters()
    params = ref.spec_parameters()
    params['links']['L3']['inertia'] = [8.8e-4, 8.8e-4, 0.0]
    return model_from_dict(_zero_izz(default_model_dict())), params


@pytest.mark.parametrize('formulation', FORMULATIONS)
@pytest.mark.parametrize('solver', SOLVERS)
def test_every_solver_and_formulation_against_the_virtual_power_reference(solver, formulation):
    model, params = _model_and_params(formulation)
    dyn = InverseDynamics(model, solver=solver, formulation=formulation)
    worst = 0.0
    for t, state, gravity, wrench in paper_condition(3, [0.0, 1.1, 2.6]):
        result = dyn.solve(state.position, state.rotation, state.twist, state.accel, wrench,
                           gravity)
        expected = reference_forces(state, wrench, gravity, params)
        assert_forces_close(result.actuator_forces, expected, 1e-8)
        worst = max(worst, np.max(np.abs(result.actuator_forces - expected)))
    motion = SinusoidalMotion.random(np.random.default_rng(61), frequency_range=(1.0, 3.0))
    wrench = np.array([8.0, -5.0, 12.0, 0.4, -0.3, 0.2])
    gravity = np.array([0.7, -0.4, -9.7])
    dyn = InverseDynamics(model, solver=solver, formulation=formulation, gravity=gravity)
    for t in (0.3, 1.7):
        state = motion.state(t)
        result = dyn.solve(state.position, state.rotation, state.twist, state.accel, wrench)
        expected = reference_forces(state, wrench, gravity, params)
        assert_forces_close(result.actuator_forces, expected, 1e-8)
        worst = max(worst, np.max(np.abs(result.actuator_forces - expected)))
    print(f'{solver}/{formulation}: max |f − f_reference| = {worst:.2e} N')


def _leg_collapse_position(model, leg, q4):
    """Return a platform position at home orientation, leg ``leg``'s screw at about q4."""
    direction = model.platform_points[leg] + model.home_position - model.base_points[leg]
    direction /= np.linalg.norm(direction)
    return model.home_position - (model.q_home[leg, 3] - q4) * direction


@pytest.mark.parametrize('solver', SOLVERS)
def test_typed_errors_from_inside_the_kernels(solver):
    """Every reason the compiled path can give, as the same typed error as before."""
    cases = [
        (InputError, 'non_finite', {}, (HOME, IDENTITY, [0, 0, np.nan, 0, 0, 0], ZERO)),
        (InputError, 'non_finite', {}, (HOME, [0, np.inf, 0, 1], ZERO, ZERO)),
        (InputError, 'bad_quaternion', {}, (HOME, [0, 0, 0, 1.001], ZERO, ZERO)),
        (InputError, 'bad_rotation', {}, (HOME, rpy_to_matrix(0, 0, 0.1) * 1.01, ZERO, ZERO)),
        (KinematicsError, 'stroke_limit', {}, ([0, 0, 0.35], IDENTITY, ZERO, ZERO)),
        (KinematicsError, 'ik_not_converged', {}, ([0, 0, 10.0], IDENTITY, ZERO, ZERO)),
        (SolverError, 'force_limit', {'max_actuator_force': 10.0},
         (HOME, IDENTITY, ZERO, ZERO)),
        (SolverError, 'solver_not_converged', {'rtol': 1e-30}, (HOME, IDENTITY, ZERO, ZERO)),
        (SolverError, 'solver_not_converged', {},
         (HOME, IDENTITY, ZERO, [0, 0, 0, 1e300, 0, 0], [0, 0, 0, 1e300, 1e300, 0])),
    ]
    for error, reason, options, args in cases:
        dyn = InverseDynamics(solver=solver, **options)
        with pytest.raises(error) as caught:
            dyn.solve(*args)
        assert caught.value.reason == reason, (reason, str(caught.value))
        assert str(caught.value).strip()
    long_stroke = model_from_dict(long_stroke_model_dict())
    dyn = InverseDynamics(long_stroke, solver=solver)
    yaw = rpy_to_matrix(0.0, 0.0, SINGULAR_YAW)
    with pytest.raises(KinematicsError) as caught:
        dyn.solve(long_stroke.home_position, matrix_to_quaternion(yaw), ZERO, ZERO)
    assert caught.value.reason == 'platform_singularity'
    dyn = InverseDynamics(long_stroke, solver=solver)
    with pytest.raises(KinematicsError) as caught:
        dyn.solve(_leg_collapse_position(long_stroke, 2, 4e-7), IDENTITY, ZERO, ZERO)
    assert caught.value.reason == 'leg_singularity' and caught.value.leg == 3
    assert 'leg 3' in str(caught.value)
    # A failure does not spoil the stream: the next setpoint equals a fresh solve.
    state = paper_state(0.7)
    again = dyn.solve(state.position, state.rotation, state.twist, state.accel)
    fresh = InverseDynamics(long_stroke, solver='direct').solve(
        state.position, state.rotation, state.twist, state.accel)
    np.testing.assert_allclose(again.actuator_forces, fresh.actuator_forces, atol=1e-10)


def _table(count):
    """Quaternion setpoints (N, 4) and the rest of a 1 kHz stream of random motions."""
    rng = np.random.default_rng(64)
    states = []
    for _ in range(2):
        motion = SinusoidalMotion.random(rng)
        states += [motion.state(k * 1e-3) for k in range(count // 2)]
    wrench = np.tile([3.0, -2.0, 5.0, 0.1, 0.2, -0.1], (len(states), 1))
    return (np.array([s.position for s in states]),
            np.array([matrix_to_quaternion(s.rotation) for s in states]),
            np.array([s.twist for s in states]), np.array([s.accel for s in states]), wrench)


@pytest.mark.parametrize('solver', ['gmres', 'block'])
def test_batch_results_do_not_depend_on_the_thread_count(solver):
    table = _table(1200)                    # ≥ 2 × BATCH_MIN_ROWS: one chunk per thread
    results = {}
    for count in sorted({1, 2, 3}):
        results[count] = InverseDynamics(solver=solver).solve_batch(*table, threads=count)
    direct = InverseDynamics(solver='direct')
    for k in range(0, 1200, 97):
        expected = direct.solve(*(column[k] for column in table)).actuator_forces
        np.testing.assert_allclose(results[1].actuator_forces[k], expected, rtol=0, atol=1e-9)
    for count, batch in results.items():
        np.testing.assert_allclose(batch.actuator_forces, results[1].actuator_forces, rtol=0,
                                   atol=1e-9, err_msg=f'{count} threads')
        assert np.max(batch.residual) <= 1e-10


def test_two_threads_calling_solve_batch_at_once_both_get_their_own_answers():
    tables = [_table(1200), tuple(column[::-1].copy() for column in _table(1200))]
    dynamics = InverseDynamics()
    expected = [dynamics.solve_batch(*table, threads=1).actuator_forces for table in tables]
    results = [None, None]

    def run(k):
        results[k] = [dynamics.solve_batch(*tables[k], threads=2).actuator_forces
                      for _ in range(3)]
    workers = [threading.Thread(target=run, args=(k,)) for k in range(2)]
    for worker in workers:
        worker.start()
    for worker in workers:
        worker.join()
    for k in range(2):
        for forces in results[k]:
            np.testing.assert_allclose(forces, expected[k], rtol=0, atol=1e-9)


@pytest.mark.parametrize('solver', SOLVERS)
def test_batch_reports_the_first_bad_row_in_row_order(solver):
    """With two threads the rows are two chunks (0–449, 450–899): a bad row in each."""
    positions, quats, twists, accels, wrenches = _table(900)
    quats[800] *= 1.1                                  # bad_quaternion, second chunk, later
    positions[600] = [0, 0, 0.35]                      # stroke_limit, second chunk
    twists[220, 2] = np.nan                            # non_finite, first chunk: reported
    with pytest.raises(InputError) as caught:
        InverseDynamics(solver=solver).solve_batch(positions, quats, twists, accels, wrenches)
    assert caught.value.reason == 'non_finite' and caught.value.row == 220
    assert 'twist' in str(caught.value)
    twists[220] = twists[219]
    with pytest.raises(KinematicsError) as caught:
        InverseDynamics(solver=solver).solve_batch(positions, quats, twists, accels, wrenches)
    assert caught.value.reason == 'stroke_limit' and caught.value.row == 600


def _make_read_only(path):
    for root, dirs, files in os.walk(path):
        for name in files:
            os.chmod(os.path.join(root, name), 0o444)
        os.chmod(root, 0o555)


def _read_only_command(install, argv):
    """
    Return argv run so that install is read-only to it.

    argv run so that install is read-only to it: file modes do that for a normal user;
    root writes through them, so as root the directory is bind-mounted read-only in a
    mount namespace of the child's own (needs CAP_SYS_ADMIN, else the test is skipped).
    """
    if os.geteuid() != 0:
        return argv
    probe = subprocess.run(['unshare', '-m', 'sh', '-c', f'mount --bind -o ro {install} '
                            f'{install}'], capture_output=True)
    if probe.returncode:
        pytest.skip('running as root without CAP_SYS_ADMIN: cannot make a read-only '
                    f'directory ({probe.stderr.decode().strip()})')
    return ['unshare', '-m', 'sh', '-c', 'mount --bind -o ro "$0" "$0" && exec "$@"',
            str(install), *argv]
