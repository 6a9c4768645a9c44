"""
Kinematics against independent truths.

The spec's table, an independent forward kinematics (test/reference_dynamics.py), and finite
differences of the IK.
"""
import numpy as np
import pytest

import reference_dynamics as ref
from rrrp_dynamics.errors import KinematicsError
from rrrp_dynamics.kinematics import LegKinematics
from rrrp_dynamics.model import default_model
from rrrp_dynamics.rotation import matrix_to_quaternion, quaternion_to_matrix, rpy_to_matrix
from rrrp_dynamics.trajectory import paper_state, PAPER_TIMES, SinusoidalMotion

SPEC_Q_AT_1S = np.array([  # spec §7
    [0.047816637, 1.558733654, 0.079777606, 0.242767828, -1.583975445, 0.055406275],
    [-0.040611403, 1.581716205, 0.060858671, 0.234593799, -1.608896304, -0.059699273],
    [0.010443501, 1.561931105, 0.058780395, 0.246024033, -1.629173623, 0.031636750],
    [-0.024038064, 1.568291755, 0.078841885, 0.243542489, -1.569915956, -0.038634376],
    [0.030452507, 1.587288179, 0.064666427, 0.246315626, -1.589640791, -0.001389351],
    [-0.042583839, 1.549414087, 0.068240410, 0.237196175, -1.618880248, -0.012164299],
])


def vee(m):
    return 0.5 * np.stack([m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0],
                           m[..., 1, 0] - m[..., 0, 1]], axis=-1)


def assert_scaled_close(actual, expected, rel):
    """
    Assert |actual − expected| ≤ rel · max|expected| everywhere.

    |actual − expected| ≤ rel · max|expected| everywhere (finite differences of the IK
    have an absolute noise floor, so the bound scales with the quantity's size).
    """
    scale = np.max(np.abs(expected))
    assert scale > 0
    error = np.max(np.abs(np.asarray(actual) - expected))
    assert error <= rel * scale, f'error {error:.3g} > {rel:g} × {scale:.3g}'


def derivatives(f, t, h):
    """First and second derivative of f at t by 5-point central differences."""
    v = [np.asarray(f(t + k * h)) for k in (-2, -1, 0, 1, 2)]
    first = (v[0] - 8 * v[1] + 8 * v[3] - v[4]) / (12 * h)
    second = (-v[0] + 16 * v[1] - 30 * v[2] + 16 * v[3] - v[4]) / (12 * h * h)
    return first, second


@pytest.fixture
def kin():
    return LegKinematics(default_model())


def test_home_pose_gives_q_home(kin):
    model = kin.model
    q, *_ = kin.inverse(model.home_position, np.eye(3), q_start=model.q_home + 0.01)
    np.testing.assert_allclose(q, model.q_home, atol=1e-12)


def test_spec_table_at_one_second(kin):
    state = paper_state(1.0)
    q, *_ = kin.inverse(state.position, state.rotation)
    np.testing.assert_allclose(q, SPEC_Q_AT_1S, atol=1e-9)   # table rounded to 9 decimals


def test_ik_closes_every_leg_along_the_spiral(kin):
    params = ref.spec_parameters()
    q = None
    for t in PAPER_TIMES:
        state = paper_state(t)
        q, rotation, origin, _ = kin.inverse(state.position, state.rotation, q_start=q)
        # Independent forward kinematics (4×4 D–H products) of the reference.
        assert ref.closure_residual(params, state.position, state.rotation, q) <= 1e-12
        # The chain's last origin is the platform joint point (position closure in metres).
        target = state.position + kin.model.platform_points @ state.rotation.T
        assert np.max(np.abs(origin[:, 5] - target)) <= 1e-12


def test_cold_and_warm_start_reach_the_same_branch(kin):
    state = paper_state(2.5)
    warm = None
    for t in np.linspace(0, 2.5, 26):
        s = paper_state(t)
        warm, *_ = kin.inverse(s.position, s.rotation, q_start=warm)
    cold, *_ = kin.inverse(state.position, state.rotation, q_start=kin.model.q_home)
    np.testing.assert_allclose(warm, cold, atol=1e-12)


def test_warm_start_after_a_solution_that_took_no_step():
    """
    Check that a warm IK after a first one that needed no Newton step still converges.

    A first IK exactly at home takes no step, so it computes no inverse Jacobian; the next
    warm start must not use an unset one (it did: 'pose residual inf').
    """
    kin = LegKinematics(default_model())
    home = kin.model.home_position
    q, *_ = kin.inverse(home, np.eye(3))
    np.testing.assert_allclose(q, kin.model.q_home, atol=1e-12)
    turned = rpy_to_matrix(0.0, 0.0, np.radians(0.05))
    warm, *_ = kin.inverse(home, turned)
    cold, *_ = LegKinematics(default_model()).inverse(home, turned, q_start=kin.model.q_home)
    np.testing.assert_allclose(warm, cold, atol=1e-12)
    kin.reset()
    again, *_ = kin.inverse(home, turned)
    np.testing.assert_allclose(again, cold, atol=1e-12)


def _check_motion_against_finite_differences(kin, state_at, t, h):
    state = state_at(t)
    motion = kin.motion(state.position, state.rotation, state.twist, state.accel)

    def pose(time):
        s = state_at(time)
        q, rot, org, _ = kin.inverse(s.position, s.rotation, q_start=motion.q)
        com_local = np.array([kin.model.links[n].com for n in ('L1', 'L2', 'L3', 'L4', 'L5')])
        com = org[:, :5] + (rot[:, :5] @ com_local[:, :, None])[..., 0]
        return q, rot, org, com

    samples = [pose(t + k * h) for k in (-2, -1, 0, 1, 2)]
    fd = lambda i: derivatives(lambda time: samples[round((time - t) / h) + 2][i], t, h)  # noqa
    qd, qdd = fd(0)
    rot_d, rot_dd = fd(1)
    rot = motion.rotation
    omega = vee(rot_d @ np.swapaxes(rot, -1, -2))                 # [ω] = Ṙ Rᵀ
    omega_dot = vee(rot_dd @ np.swapaxes(rot, -1, -2))            # [ω̇] = skew part of R̈ Rᵀ
    vel, acc = fd(2)
    com_vel, com_acc = fd(3)
    # First derivatives to 1e-7, second to 1e-5 of each quantity's size (the finite
    # differences converge to the analytic values as h⁴ down to this noise floor).
    for actual, expected in ((motion.qd, qd), (motion.omega[:, :5], omega[:, :5]),
                             (motion.velocity, vel), (motion.com_velocity, com_vel)):
        assert_scaled_close(actual, expected, 1e-7)
    for actual, expected in ((motion.qdd, qdd), (motion.omega_dot[:, :5], omega_dot[:, :5]),
                             (motion.acceleration, acc),
                             (motion.com_acceleration, com_acc)):
        assert_scaled_close(actual, expected, 1e-5)
    # The last frame moves with the platform.
    np.testing.assert_allclose(motion.omega[:, 5], np.tile(state.twist[3:], (6, 1)), atol=1e-12)
    return motion


@pytest.mark.parametrize('t', [0.0, 0.8, 1.7, 2.9])
def test_joint_rates_and_link_motion_match_finite_differences_on_the_spiral(kin, t):
    # The spiral is slow (1 rad/s): a step of 0.01 s keeps clear of the IK's noise floor.
    motion = _check_motion_against_finite_differences(kin, paper_state, t, h=1e-2)
    assert np.max(np.abs(motion.qdd)) > 1e-3          # a real motion, not a trivial one


@pytest.mark.parametrize('seed', [1, 2, 3])
def test_link_motion_matches_finite_differences_on_fast_motions(kin, seed):
    motion = SinusoidalMotion.random(np.random.default_rng(seed), frequency_range=(1.0, 3.0))
    result = _check_motion_against_finite_differences(kin, motion.state, 0.37, h=1e-3)
    assert np.max(np.abs(result.omega_dot)) > 0.1


def test_trajectory_derivatives_match_finite_differences():
    """Eqs. 6–7 (RPY rates → ω, α) against differences of the pose itself."""
    for state_at in (paper_state, SinusoidalMotion.random(np.random.default_rng(7)).state):
        for t in (0.3, 1.9):
            s = state_at(t)
            v, a = derivatives(lambda time: state_at(time).position, t, 1e-3)
            rd, rdd = derivatives(lambda time: state_at(time).rotation, t, 1e-3)
            np.testing.assert_allclose(s.twist[:3], v, atol=1e-12)
            np.testing.assert_allclose(s.accel[:3], a, atol=1e-9)
            np.testing.assert_allclose(s.twist[3:], vee(rd @ s.rotation.T), atol=1e-10)
            np.testing.assert_allclose(s.accel[3:], vee(rdd @ s.rotation.T), atol=1e-8)


def test_quaternion_round_trip():
    rotation = rpy_to_matrix(0.3, -0.2, 2.9)
    q = matrix_to_quaternion(rotation)
    assert q[3] >= 0 and abs(np.linalg.norm(q) - 1) < 1e-15
    np.testing.assert_allclose(quaternion_to_matrix(q), rotation, atol=1e-15)
    # Against the closed form of a rotation about z.
    np.testing.assert_allclose(matrix_to_quaternion(rpy_to_matrix(0, 0, 0.5)),
                               [0, 0, np.sin(0.25), np.cos(0.25)], atol=1e-15)


def test_stroke_limit_is_a_typed_error_naming_the_leg(kin):
    with pytest.raises(KinematicsError) as caught:
        kin.motion(np.array([0, 0, 0.35]), np.eye(3), np.zeros(6), np.zeros(6))
    assert caught.value.reason == 'stroke_limit'
    assert caught.value.leg in range(1, 7)
    assert f'leg {caught.value.leg}' in str(caught.value)


@pytest.mark.parametrize('position', [[0, 0, 10.0], [5.0, 0, 0.3], [0, 0, -0.3]])
def test_unreachable_poses_are_typed_errors(kin, position):
    with pytest.raises(KinematicsError) as caught:
        kin.motion(np.array(position, float), np.eye(3), np.zeros(6), np.zeros(6))
    assert caught.value.reason in ('ik_not_converged', 'stroke_limit')
    # A failure does not spoil the warm start: the next good pose still solves.
    state = paper_state(1.0)
    q, *_ = kin.inverse(state.position, state.rotation)
    np.testing.assert_allclose(q, SPEC_Q_AT_1S, atol=1e-9)


def test_a_batch_of_setpoints_equals_one_at_a_time(kin):
    states = [paper_state(t) for t in np.linspace(0, 3, 17)]
    stack = lambda name: np.array([getattr(s, name) for s in states])  # noqa: E731
    batch = kin.motion(stack('position'), stack('rotation'), stack('twist'), stack('accel'))
    for i, s in enumerate(states):
        kin.reset()
        one = kin.motion(s.position, s.rotation, s.twist, s.accel)
        for name in ('q', 'qd', 'qdd', 'omega', 'omega_dot', 'acceleration', 'com',
                     'com_acceleration', 'leg_condition'):
            np.testing.assert_allclose(getattr(batch, name)[i], getattr(one, name),
                                       rtol=0, atol=1e-11, err_msg=name)
        assert abs(batch.platform_condition[i] - one.platform_condition) < 1e-9
