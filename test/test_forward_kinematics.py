"""
Forward kinematics and the leg-position signal path against independent truths.

The truths: the leg IK (kinematics.LegKinematics, from q_home each time), the paper's
spiral with its exact derivatives (trajectory.paper_state), and the IK's own joint rates
and accelerations of a known motion.
"""
import numpy as np
import pytest

from rrrp_dynamics.cli import main
from rrrp_dynamics.csv_io import INPUT_COLUMNS, read_setpoint_table
from rrrp_dynamics.forward_kinematics import (ForwardKinematics, ForwardKinematicsError,
                                              quaternions_w_first)
from rrrp_dynamics.kinematics import LegKinematics
from rrrp_dynamics.leg_signals import LegSignalError, setpoints_from_leg_positions
from rrrp_dynamics.model import default_model, default_model_dict, model_from_dict
from rrrp_dynamics.rotation import quaternion_to_matrix, rot_z, rpy_to_matrix
from rrrp_dynamics.trajectory import paper_state, SinusoidalMotion

MODEL = default_model()


@pytest.fixture(scope='module')
def fk():
    return ForwardKinematics(MODEL)


def ik_q(ik, position, rotation):
    """Return the IK's joints of a pose, from q_home (independent of any warm start)."""
    return ik.inverse(position, rotation, q_start=MODEL.q_home)[0]


def random_poses(count, seed):
    rng = np.random.default_rng(seed)
    for _ in range(count):
        position = MODEL.home_position + rng.uniform(-1, 1, 3) * [0.02, 0.02, 0.012]
        yield position, rpy_to_matrix(*np.deg2rad(rng.uniform(-6, 6, 3)))


def test_fk_of_ik_and_ik_of_fk_are_the_identity(fk):
    ik = LegKinematics(MODEL)
    worst_pose = worst_q4 = 0.0
    for position, rotation in random_poses(100, 20):
        q4 = ik_q(ik, position, rotation)[:, 3]
        found, turned = fk.pose(q4)
        worst_pose = max(worst_pose, np.abs(found - position).max(),
                         np.abs(turned - rotation).max())
        worst_q4 = max(worst_q4, np.abs(ik_q(ik, found, turned)[:, 3] - q4).max())
    assert worst_pose <= 1e-12
    assert worst_q4 <= 1e-12


def test_a_stream_follows_the_spiral_and_its_quaternions(fk):
    ik = LegKinematics(MODEL)
    states = [paper_state(t) for t in np.arange(0.0, 3.0, 2e-3)]
    q4 = np.array([ik_q(ik, s.position, s.rotation)[:, 3] for s in states])
    positions, quaternions = fk.solve_stream(q4)
    assert np.abs(positions - [s.position for s in states]).max() <= 1e-12
    rotations = quaternion_to_matrix(quaternions[:, [1, 2, 3, 0]])
    assert np.abs(rotations - [s.rotation for s in states]).max() <= 1e-12
    assert np.all(quaternions[:, 0] >= 0)
    np.testing.assert_allclose(quaternions_w_first(rotations), quaternions, atol=1e-15)


def test_twist_and_acceleration_from_the_rates_of_q4(fk):
    """The IK's q̇4, q̈4 of a known motion give back its twist and acceleration."""
    ik = LegKinematics(MODEL)
    motion = SinusoidalMotion.random(np.random.default_rng(7))
    states = [motion.state(t) for t in np.arange(0.0, 1.0, 0.01)]
    rows = [ik.motion(s.position, s.rotation, s.twist, s.accel) for s in states]
    q4 = np.array([row.q[:, 3] for row in rows])
    qd4 = np.array([row.qd[:, 3] for row in rows])
    qdd4 = np.array([row.qdd[:, 3] for row in rows])
    positions, rotations, twists, accels = fk.motion_stream(q4, qd4, qdd4)
    twist_scale = np.abs([s.twist for s in states]).max()
    accel_scale = np.abs([s.accel for s in states]).max()
    assert np.abs(positions - [s.position for s in states]).max() <= 1e-12
    assert np.abs(twists - [s.twist for s in states]).max() <= 1e-11 * twist_scale
    assert np.abs(accels - [s.accel for s in states]).max() <= 1e-10 * accel_scale


def test_the_actuator_jacobian_maps_a_twist_as_the_ik(fk):
    """At home q̇4 = J·twist of the IK's own rates (J: the FK's Jacobian)."""
    ik = LegKinematics(MODEL)
    twist = np.array([0.02, -0.01, 0.03, 0.2, -0.1, 0.3])
    motion = ik.motion(MODEL.home_position, np.eye(3), twist, np.zeros(6))
    np.testing.assert_allclose(fk.home_jacobian @ twist, motion.qd[:, 3], rtol=0,
                               atol=1e-14)


def test_leg_positions_outside_the_stroke_are_refused_naming_the_sample(fk):
    ik = LegKinematics(MODEL)
    q4 = np.array([ik_q(ik, p, r)[:, 3] for p, r in random_poses(5, 3)])
    q4[3, 4] = MODEL.stroke[1] + 0.001
    with pytest.raises(ForwardKinematicsError) as caught:
        fk.solve_stream(q4)
    assert caught.value.reason == 'stroke_limit' and caught.value.sample == 3
    assert caught.value.leg == 5
    assert 'sample 3' in str(caught.value) and '0.281000' in str(caught.value)


def long_stroke_model():
    document = default_model_dict()
    document['joints']['stroke'] = [0.05, 0.6]
    return model_from_dict(document, 'long stroke')


def test_leg_positions_of_no_pose_are_past_the_workspace():
    """
    Legs 1 and 2 inside a long stroke but 0.45 m apart: no platform closes the loop.

    |O_Pj − O_Bj| is q4 ± (U_b + U_p), and by the triangle inequality over the two base and
    the two platform points of the pair |L_1 − L_2| ≤ |O_B1 − O_B2| + |O_P1 − O_P2|.
    """
    model = long_stroke_model()
    q4 = model.q_home[:, 3].copy()
    q4[0], q4[1] = 0.55, 0.10
    bound = (np.linalg.norm(model.base_points[0] - model.base_points[1])
             + np.linalg.norm(model.platform_points[0] - model.platform_points[1])
             + 2 * (model.base_offset + model.platform_offset))
    assert q4[0] - q4[1] > bound
    with pytest.raises(ForwardKinematicsError) as caught:
        ForwardKinematics(model).pose(q4)
    assert caught.value.reason == 'fk_not_converged' and caught.value.sample == 0
    assert 'past the workspace' in str(caught.value) and 'sample 0' in str(caught.value)


def test_a_stream_into_a_singularity_stops_there():
    """
    Turning about z beyond 90° (a model with a long stroke) the actuator Jacobian is singular.

    The stream stops at the sample where it reaches it, with platform_singularity; the
    samples before are the IK's poses.
    """
    model = long_stroke_model()
    ik, fk = LegKinematics(model), ForwardKinematics(model)
    yaws = np.deg2rad(np.arange(0.0, 93.0, 0.05))
    q4 = np.array([ik.inverse(model.home_position, rot_z(yaw), q_start=model.q_home)[0][:, 3]
                   for yaw in yaws])
    with pytest.raises(ForwardKinematicsError) as caught:
        fk.solve_stream(q4)
    assert caught.value.reason == 'platform_singularity'
    assert 90.0 < np.rad2deg(yaws[caught.value.sample]) < 93.0
    assert f'sample {caught.value.sample}' in str(caught.value)
    assert 'condition number' in str(caught.value)
    positions, quaternions = fk.solve_stream(q4[:caught.value.sample - 20])
    assert np.abs(positions - model.home_position).max() <= 1e-12
    np.testing.assert_allclose(quaternions[-1], [np.cos(yaws[caught.value.sample - 21] / 2),
                                                 0, 0, np.sin(yaws[caught.value.sample - 21]
                                                              / 2)], atol=1e-12)


# ----- leg_signals ----------------------------------------------------------------------
def spiral(rate=1000.0, duration=3.0):
    ik = LegKinematics(MODEL)
    t = np.arange(0.0, duration + 0.5 / rate, 1.0 / rate)
    states = [paper_state(x) for x in t]
    q4 = np.array([ik.inverse(s.position, s.rotation)[0][:, 3] for s in states])
    return t, q4, states


@pytest.fixture(scope='module')
def spiral_data():
    return spiral()


def test_noise_free_leg_positions_give_the_spiral(spiral_data, fk):
    t, q4, states = spiral_data
    truth = np.array([np.concatenate([s.position, s.twist, s.accel]) for s in states])
    raw = setpoints_from_leg_positions(MODEL, t, q4, cutoff_hz=None, forward=fk)
    assert np.abs(raw.table[:, 1:4] - truth[:, :3]).max() <= 1e-12
    assert np.abs(raw.q4 - q4).max() == 0.0
    filtered = setpoints_from_leg_positions(MODEL, t, q4, forward=fk)
    inside = slice(300, -300)            # the filter's edges: 0.3 s (doc/forward_kinematics.md)
    assert np.abs(filtered.table[inside, 1:4] - truth[inside, :3]).max() <= 1e-11
    assert np.abs(filtered.table[:, 1:4] - truth[:, :3]).max() <= 1e-7
    # the spiral's accelerations are 5 mm/s² and 0.087 rad/s²
    assert np.abs(filtered.table[inside, 14:17] - truth[inside, 9:12]).max() <= 1e-7
    assert np.abs(filtered.table[inside, 17:20] - truth[inside, 12:15]).max() <= 1e-6
    quaternion = filtered.table[:, 4:8]
    assert np.abs(quaternion_to_matrix(quaternion) - [s.rotation for s in states]).max() \
        <= 1e-7
    assert np.all(filtered.table[:, 20:] == 0.0) and np.all(filtered.table[:, 0] == t)


def test_one_micrometre_of_noise_leaves_a_small_acceleration_error(spiral_data, fk):
    t, q4, states = spiral_data
    noisy = q4 + np.random.default_rng(5).normal(0.0, 1e-6, q4.shape)
    signals = setpoints_from_leg_positions(MODEL, t, noisy, forward=fk)
    truth = np.array([s.accel for s in states])
    error = signals.table[300:-300, 14:20] - truth[300:-300]
    linear, angular = np.sqrt(np.mean(error[:, :3] ** 2)), np.sqrt(np.mean(error[:, 3:] ** 2))
    assert linear <= 5e-4 and angular <= 2.5e-3      # measured: 2.7e-4 m/s², 1.2e-3 rad/s²
    assert np.abs(signals.table[:, 1:4] - [s.position for s in states]).max() <= 2e-6


@pytest.mark.parametrize('defect, message', [
    ('unordered', r'must increase strictly: sample 6 \(t = 0.005 s\) follows t = 0.006 s'),
    ('repeated', 'must increase strictly: sample 5'),
    ('irregular', r'one fixed rate .*: sample 20 \(t = 0.0203 s\) comes 0.0013 s after'),
    ('nan_time', 'sample 5 is not finite'),
    ('nan_q4', 'q4: sample 5'),
])
def test_bad_time_or_samples_are_refused_naming_the_sample(spiral_data, defect, message):
    t, q4, _ = spiral_data
    t, q4 = t[:50].copy(), q4[:50].copy()
    if defect == 'unordered':
        t[5], t[6] = t[6], t[5]
    elif defect == 'repeated':
        t[5] = t[4]
    elif defect == 'irregular':
        t[20:] += 0.0003
    elif defect == 'nan_time':
        t[5] = np.nan
    else:
        q4[5, 2] = np.nan
    with pytest.raises(LegSignalError, match=message):
        setpoints_from_leg_positions(MODEL, t, q4)


# ----- rrrp-dynamics fk -------------------------------------------------------------------
def write_legs(path, t, q4, rates=None):
    header = 't,' + ','.join(f'q4_{j}' for j in range(1, 7))
    columns = [t[:, None], q4]
    if rates is not None:
        header += ',' + ','.join(f'qd4_{j}' for j in range(1, 7))
        header += ',' + ','.join(f'qdd4_{j}' for j in range(1, 7))
        columns += list(rates)
    np.savetxt(path, np.hstack(columns), delimiter=',', header=header, comments='',
               fmt='%.17g')


def test_the_fk_command_writes_solves_input(tmp_path, spiral_data, capsys):
    t, q4, states = spiral_data
    legs, poses = tmp_path / 'legs.csv', tmp_path / 'poses.csv'
    write_legs(legs, t[:1000], q4[:1000])
    assert main(['fk', '--input', str(legs), '--output', str(poses), '--no-filter']) == 0
    assert 'without a filter' in capsys.readouterr().out
    table, _ = read_setpoint_table(poses)
    assert table.shape == (1000, len(INPUT_COLUMNS))
    assert np.abs(table[:, 1:4] - [s.position for s in states[:1000]]).max() <= 1e-12
    assert main(['solve', '--input', str(poses), '--output', str(tmp_path / 'f.csv')]) == 0


def test_the_fk_command_takes_the_rates_given(tmp_path, fk):
    ik = LegKinematics(MODEL)
    motion = SinusoidalMotion.random(np.random.default_rng(2))
    t = np.arange(0.0, 0.5, 0.01)
    states = [motion.state(x) for x in t]
    rows = [ik.motion(s.position, s.rotation, s.twist, s.accel) for s in states]
    rates = (np.array([r.qd[:, 3] for r in rows]), np.array([r.qdd[:, 3] for r in rows]))
    legs, poses = tmp_path / 'legs.csv', tmp_path / 'poses.csv'
    write_legs(legs, t, np.array([r.q[:, 3] for r in rows]), rates)
    assert main(['fk', '--input', str(legs), '--output', str(poses)]) == 0
    table, _ = read_setpoint_table(poses)
    accel_scale = np.abs([s.accel for s in states]).max()
    assert np.abs(table[:, 14:20] - [s.accel for s in states]).max() <= 1e-10 * accel_scale


def test_the_fk_command_names_the_line_of_a_bad_sample(tmp_path, spiral_data, capsys):
    t, q4, _ = spiral_data
    legs, poses = tmp_path / 'legs.csv', tmp_path / 'poses.csv'
    bad = q4[:100].copy()
    bad[40, 2] = 0.3
    write_legs(legs, t[:100], bad)
    assert main(['fk', '--input', str(legs), '--output', str(poses)]) == 1
    err = capsys.readouterr().err
    assert f'{legs}:42:' in err and 'sample 40' in err and 'stroke' in err
    assert not poses.exists()
    legs.write_text('t,q4_1,q4_2\n0,0.2,0.2\n', encoding='utf-8')
    assert main(['fk', '--input', str(legs), '--output', str(poses)]) == 1
    assert 'missing column(s) q4_3' in capsys.readouterr().err
