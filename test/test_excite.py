"""
The excitation trajectory against independent truths.

The truths: the inverse dynamics of its samples (solve_batch: the IK, the forces), the IK
of every sample, the regressor of the real branch with base_parameters, and the paper's
spiral; and the command line writes a file that ``solve`` reads as it is.
"""
import csv

import numpy as np
import pytest

from rrrp_dynamics import excite, InverseDynamics
from rrrp_dynamics.cli import main
from rrrp_dynamics.kinematics import LegKinematics
from rrrp_dynamics.model import default_model
from rrrp_dynamics.rotation import quaternion_to_matrix

MODEL = default_model()
LIMITS = {'max_leg_speed': 0.08, 'max_leg_acceleration': 1.0, 'max_force': 60.0,
          'stroke_margin': 0.004}


@pytest.fixture(scope='module')
def made():
    return excite.design(MODEL, 12.0, ('payload',), 200.0, seed=1, time_budget=8.0, **LIMITS)


def test_it_keeps_every_limit_by_the_inverse_dynamics_and_the_ik(made):
    table = made.table
    result = InverseDynamics(MODEL, solver='direct').solve_batch(*excite.setpoints(table))
    q4, qd4, qdd4 = result.q[:, :, 3], result.qd[:, :, 3], result.qdd[:, :, 3]
    low, high = MODEL.stroke
    assert q4.min() >= low + LIMITS['stroke_margin']
    assert q4.max() <= high - LIMITS['stroke_margin']
    assert np.abs(qd4).max() <= LIMITS['max_leg_speed']
    assert np.abs(qdd4).max() <= LIMITS['max_leg_acceleration']
    assert np.abs(result.actuator_forces).max() <= LIMITS['max_force']
    ik = LegKinematics(MODEL)                    # every sample from q_home: the workspace
    for row in table[::25]:
        q = ik.inverse(row[1:4], quaternion_to_matrix(row[4:8]), q_start=MODEL.q_home)[0]
        np.testing.assert_allclose(q[:, 3], result.q[int(round(row[0] * 200)), :, 3],
                                   rtol=0, atol=1e-10)
    # it moves: well beyond round-off, a fair part of the limits
    assert np.ptp(q4) > 0.01 and np.abs(qd4).max() > 0.2 * LIMITS['max_leg_speed']


def test_it_starts_and_ends_at_rest_at_home(made):
    table = made.table
    home = np.concatenate([MODEL.home_position, [0, 0, 0, 1]])
    for row in (table[0], table[-1]):
        np.testing.assert_allclose(row[1:8], home, rtol=0, atol=1e-15)
        assert np.all(row[8:26] == 0.0)
    assert table[0, 0] == 0.0 and table[-1, 0] == pytest.approx(12.0, abs=1e-12)
    np.testing.assert_allclose(np.diff(table[:, 0]), 1 / 200.0, rtol=0, atol=1e-12)
    # the fade: within 0.05 s of either end still close to rest (w, ẇ, ẅ all 0 there)
    assert np.abs(table[:10, 14:20]).max() < 0.05 * np.abs(table[:, 14:20]).max()


def test_the_twist_and_acceleration_are_the_poses_derivatives(made):
    """Central differences of the positions against the table's v and a (and ω by R)."""
    table, step = made.table, 1 / 200.0
    velocity = (table[2:, 1:4] - table[:-2, 1:4]) / (2 * step)
    acceleration = (table[2:, 1:4] - 2 * table[1:-1, 1:4] + table[:-2, 1:4]) / step ** 2
    scale_v, scale_a = np.abs(table[:, 8:11]).max(), np.abs(table[:, 14:17]).max()
    assert np.abs(velocity - table[1:-1, 8:11]).max() <= 2e-3 * scale_v
    assert np.abs(acceleration - table[1:-1, 14:17]).max() <= 2e-3 * scale_a
    rotations = quaternion_to_matrix(table[:, 4:8])
    turn = (rotations[2:] - rotations[:-2]) / (2 * step) @ np.swapaxes(rotations[1:-1], 1, 2)
    omega = 0.5 * np.stack([turn[:, 2, 1] - turn[:, 1, 2], turn[:, 0, 2] - turn[:, 2, 0],
                            turn[:, 1, 0] - turn[:, 0, 1]], axis=1)
    assert np.abs(omega - table[1:-1, 11:14]).max() <= 2e-3 * np.abs(table[:, 11:14]).max()


def test_it_is_ten_times_better_conditioned_than_the_paper_spiral(made):
    spiral = excite.condition_number(MODEL, excite.paper_spiral_table(MODEL), ('payload',))
    assert made.condition_number == pytest.approx(
        excite.condition_number(MODEL, made.table, ('payload',)), rel=1e-9)
    assert spiral >= 10 * made.condition_number
    assert made.condition_number < 20          # measured 2 (the spiral's: 1.3e4)


def test_bad_options_are_refused_saying_which():
    with pytest.raises(excite.ExcitationError, match='duration must be a positive number'):
        excite.design(MODEL, -1.0)
    with pytest.raises(excite.ExcitationError, match='stroke margin'):
        excite.design(MODEL, 10.0, stroke_margin=0.05)
    with pytest.raises(excite.ExcitationError, match='no excitation keeps the limits'):
        excite.design(MODEL, 10.0, max_force=1.0, time_budget=2.0)


def test_the_command_writes_a_file_solve_reads(tmp_path, capsys):
    out = tmp_path / 'excite.csv'
    assert main(['excite', '--duration', '6', '--params', 'payload,friction', '--rate', '100',
                 '--time-budget', '3', '--output', str(out)]) == 0
    printed = capsys.readouterr().out
    assert 'the paper spiral' in printed and 'times as large' in printed
    with open(out, newline='', encoding='utf-8') as stream:
        header = next(csv.reader(stream))
    assert header[:8] == ['t', 'px', 'py', 'pz', 'qx', 'qy', 'qz', 'qw']
    forces = tmp_path / 'forces.csv'
    assert main(['solve', '--input', str(out), '--output', str(forces)]) == 0
    assert len(np.loadtxt(forces, delimiter=',', skiprows=1)) == 601
    with pytest.raises(SystemExit) as caught:
        main(['excite', '--params', 'bogus', '--output', str(tmp_path / 'x.csv')])
    assert caught.value.code == 2 and 'bogus' in capsys.readouterr().err
    assert main(['excite', '--duration', '6', '--max-force', '1', '--time-budget', '1',
                 '--output', str(tmp_path / 'x.csv')]) == 2
    assert 'no excitation keeps the limits' in capsys.readouterr().err
    assert not (tmp_path / 'x.csv').exists()
