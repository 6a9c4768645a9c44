"""
identify against a known truth: a model with a payload and leg friction through solve.

One synthetic data set a module (fixtures): 20 s at 1 kHz of excite's trajectory, the
actuator forces of a TRUE model (the paper model + 1.2 kg off-centre on the platform, leg
friction on) by ``solve_batch``, Gaussian noise of σ = 1 % of each leg's RMS force, and the
leg positions q4 of the same solve with σ = 1 µm.  ``identify`` starts from the paper model
(no payload, no friction) and must find the truth within the issue's targets.
"""
from __future__ import annotations

import csv
import dataclasses
from pathlib import Path

import installed
import numpy as np
import pytest
from rrrp_dynamics import cli
from rrrp_dynamics import identification
from rrrp_dynamics.contract import ACTUATOR_NAMES, JOINT_STATE
from rrrp_dynamics.csv_io import INPUT_COLUMNS
from rrrp_dynamics.dynamics import InverseDynamics
from rrrp_dynamics.identify_input import CURRENT_COLUMNS, FORCE_COLUMNS, LEG_POSITION_COLUMNS
from rrrp_dynamics.model import default_model, LinkInertia, load_model
from rrrp_dynamics.rotation import quaternion_to_matrix

DURATION, RATE = 20.0, 1000.0
PARAMS = ('payload', 'friction')
PAYLOAD_MASS = 1.2
PAYLOAD_COM = np.array([0.030, -0.020, 0.045])              # in P (m): off-centre
PAYLOAD_INERTIA = np.diag([2.0e-3, 3.0e-3, 4.0e-3])          # about its own centre (kg m²)
VISCOUS = np.array([30.0, 35.0, 25.0, 40.0, 30.0, 28.0])     # N s/m
COULOMB = np.array([2.0, 2.5, 1.5, 3.0, 2.0, 2.2])           # N
NOISE_FRACTION, LEG_POSITION_NOISE = 0.01, 1e-6
EXCITE_BUDGET = 5.0                                          # s


def true_model(base):
    """Return the base model with a payload on its platform (parallel axes), leg friction."""
    platform = base.links['MP']
    mass = platform.mass + PAYLOAD_MASS
    com = (platform.mass * platform.com + PAYLOAD_MASS * PAYLOAD_COM) / mass

    def about(centre, body_mass, body_com, inertia):       # parallel-axis theorem
        d = body_com - centre
        return inertia + body_mass * (d @ d * np.eye(3) - np.outer(d, d))

    inertia = (about(com, platform.mass, platform.com, np.diag(platform.inertia)
                     if np.ndim(platform.inertia) == 1 else platform.inertia)
               + about(com, PAYLOAD_MASS, PAYLOAD_COM, PAYLOAD_INERTIA))
    links = dict(base.links, MP=LinkInertia(mass, com, inertia))
    return dataclasses.replace(base, links=links, leg_viscous_friction=VISCOUS,
                               leg_coulomb_friction=COULOMB)


def write_csv(path: Path, header, rows) -> Path:
    with open(path, 'w', newline='', encoding='utf-8') as stream:
        writer = csv.writer(stream)
        writer.writerow(header)
        writer.writerows([[repr(float(v)) for v in row] for row in rows])
    return path


def identify(*args):
    """Run ``rrrp-dynamics identify`` in this process: its exit code."""
    return cli.main(['identify', *map(str, args)])


@dataclasses.dataclass
class Synthetic:
    base: object
    truth: object
    table: np.ndarray           # (N, 26) solve's input columns
    forces: np.ndarray          # (N, 6) measured (noisy)
    noise: np.ndarray           # (6,) σ per leg (N)
    q4: np.ndarray              # (N, 6) measured leg positions (noisy)
    directory: Path

    @property
    def csv(self) -> Path:
        return self.directory / 'data.csv'

    @property
    def leg_csv(self) -> Path:
        return self.directory / 'legs.csv'


@pytest.fixture(scope='module')
def synthetic(tmp_path_factory) -> Synthetic:
    from rrrp_dynamics import excite
    base = default_model()
    truth = true_model(base)
    # A shorter optimisation than the command's (the targets hold for any good excitation).
    table = np.asarray(excite.excitation(base, DURATION, PARAMS, RATE,
                                         time_budget=EXCITE_BUDGET), float)
    result = InverseDynamics(truth).solve_batch(table[:, 1:4], table[:, 4:8], table[:, 8:14],
                                                table[:, 14:20], table[:, 20:26])
    rng = np.random.default_rng(2020)
    forces = result.actuator_forces
    noise = NOISE_FRACTION * np.sqrt(np.mean(forces ** 2, axis=0))
    measured = forces + rng.normal(size=forces.shape) * noise
    q4 = result.q[:, :, 3] + rng.normal(size=forces.shape) * LEG_POSITION_NOISE
    directory = tmp_path_factory.mktemp('identify')
    data = Synthetic(base, truth, table, measured, noise, q4, directory)
    write_csv(data.csv, INPUT_COLUMNS + FORCE_COLUMNS, np.column_stack([table, measured]))
    write_csv(data.leg_csv, LEG_POSITION_COLUMNS + FORCE_COLUMNS,
              np.column_stack([table[:, 0], q4, measured]))
    return data


@pytest.fixture(scope='module')
def fitted(synthetic):
    """Fit payload,friction to the setpoint CSV: (fitted model, report dir)."""
    output, report = synthetic.directory / 'fitted.yaml', synthetic.directory / 'report'
    code = identify('--input', synthetic.csv, '--params', ','.join(PARAMS), '--output', output,
                    '--report', report)
    assert code == 0
    return load_model(output), report


def test_payload_and_friction_within_the_targets(synthetic, fitted):
    model, _ = fitted
    platform, true_platform = model.links['MP'], synthetic.truth.links['MP']
    assert abs(platform.mass / true_platform.mass - 1) <= 0.005
    assert np.max(np.abs(platform.com - true_platform.com)) <= 1e-3
    np.testing.assert_allclose(model.leg_viscous_friction, VISCOUS, rtol=0.05)
    np.testing.assert_allclose(model.leg_coulomb_friction, COULOMB, rtol=0.05)
    # What the fit does not touch is the base model's.
    for name in ('L1', 'L2', 'L3', 'L4', 'L5'):
        assert model.links[name].mass == synthetic.base.links[name].mass
    assert model.stroke == synthetic.base.stroke


def test_the_fitted_model_predicts_the_held_out_part(synthetic, fitted):
    model, _ = fitted
    held = slice(len(synthetic.table) - int(round(0.2 * len(synthetic.table))), None)
    rows = synthetic.table[held]
    predicted = InverseDynamics(model).solve_batch(rows[:, 1:4], rows[:, 4:8], rows[:, 8:14],
                                                   rows[:, 14:20], rows[:, 20:26])
    rms = np.sqrt(np.mean((synthetic.forces[held] - predicted.actuator_forces) ** 2, axis=0))
    assert np.all(rms <= 1.5 * synthetic.noise), (rms, synthetic.noise)
    base = InverseDynamics(synthetic.base).solve_batch(rows[:, 1:4], rows[:, 4:8],
                                                       rows[:, 8:14], rows[:, 14:20],
                                                       rows[:, 20:26])
    base_rms = np.sqrt(np.mean((synthetic.forces[held] - base.actuator_forces) ** 2, axis=0))
    assert np.all(base_rms > 3 * synthetic.noise)           # the payload mattered


def test_the_report(synthetic, fitted, capsys):
    _, report = fitted
    text = (report / 'report.txt').read_text(encoding='utf-8')
    for needle in ('MP.m ', 'leg1.Fv', 'leg6.Fc', '± σ', 'condition number',
                   'residual RMS (N)', 'fitted, held-out', 'base model, held-out'):
        assert needle in text
    line = next(line for line in text.splitlines() if line.startswith('MP.m '))
    value, sigma = map(float, line.split()[1:3])
    assert abs(value - synthetic.truth.links['MP'].mass) < 5 * sigma + 1e-9
    assert 0 < sigma < 0.005 * value
    with open(report / 'forces.csv', newline='') as stream:
        rows = list(csv.reader(stream))
    assert rows[0][:2] == ['t', 'measured1'] and len(rows) == len(synthetic.table) + 1
    pytest.importorskip('matplotlib')
    assert (report / 'forces.png').stat().st_size > 10_000


def test_the_fitted_file_is_a_model_the_node_loads(synthetic, fitted):
    model, _ = fitted
    dynamics = InverseDynamics(model)           # what the node's start-up makes of it
    home = dynamics.solve(model.home_position, [0, 0, 0, 1], np.zeros(6), np.zeros(6))
    # At rest at home the legs carry the platform's and the payload's weight.
    truth = InverseDynamics(synthetic.truth).solve(model.home_position, [0, 0, 0, 1],
                                                   np.zeros(6), np.zeros(6))
    np.testing.assert_allclose(home.actuator_forces, truth.actuator_forces, atol=0.05)


def test_leg_positions_only(synthetic):
    output = synthetic.directory / 'fitted_legs.yaml'
    assert identify('--input', synthetic.leg_csv, '--params', ','.join(PARAMS), '--output',
                    output) == 0
    mass = load_model(output).links['MP'].mass
    assert abs(mass / synthetic.truth.links['MP'].mass - 1) <= 0.02


def test_the_installed_command(synthetic, tmp_path):
    """The console script, as a user runs it (a smaller part of the data: quicker)."""
    import subprocess
    part = write_csv(tmp_path / 'part.csv', INPUT_COLUMNS + FORCE_COLUMNS,
                     np.column_stack([synthetic.table, synthetic.forces])[::4])
    output = tmp_path / 'fitted.yaml'
    run = subprocess.run([installed.script('rrrp-dynamics'), 'identify', '--input', part,
                          '--params', ','.join(PARAMS), '--output', output, '--validate',
                          '0.25'],
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    assert 'MP.m ' in run.stdout and f'wrote {output}' in run.stdout
    assert abs(load_model(output).links['MP'].mass / synthetic.truth.links['MP'].mass - 1) \
        <= 0.005


# ----- a bag of the node's inputs and a measured JointState ------------------------------
def _joint_states(stamps, efforts, names):
    from rrrp_dynamics import rosbag_io
    store = rosbag_io.typestore()
    JointState = store.types[JOINT_STATE]
    Header, Time = store.types['std_msgs/msg/Header'], store.types['builtin_interfaces/msg/Time']
    for stamp, effort in zip(stamps, efforts):
        header = Header(stamp=Time(sec=int(stamp // 10**9), nanosec=int(stamp % 10**9)),
                        frame_id='')
        yield stamp, rosbag_io.serialize(JointState(
            header=header, name=list(names), position=np.zeros(len(names)),
            velocity=np.zeros(len(names)), effort=np.asarray(effort, float)))


def write_bag(path, table, forces, names=None, topic='/measured_efforts'):
    """make_bag's input bag of the setpoints, plus the forces as a measured JointState."""
    from rrrp_dynamics import rosbag_io
    # A robot's JointState: more joints than the legs' actuators, in an order of its own.
    names = names or ('gripper', *reversed(ACTUATOR_NAMES))
    order = [ACTUATOR_NAMES.index(n) if n in ACTUATOR_NAMES else None for n in names]
    setpoints = [rosbag_io.Setpoint(rosbag_io.stamp_of_time(row[0]), row[1:4], row[4:8],
                                    row[8:14], row[14:20], row[20:26]) for row in table]
    types = dict(rosbag_io.INPUT_TOPICS, **{topic: JOINT_STATE})
    efforts = [[0.0 if k is None else f[k] for k in order] for f in forces]
    with rosbag_io.BagWriter(path, types) as writer:
        for setpoint, (stamp, raw) in zip(setpoints, _joint_states(
                [s.stamp for s in setpoints], efforts, names)):
            for input_topic, data in setpoint.messages():
                writer.write(input_topic, setpoint.stamp, data)
            writer.write(topic, stamp, raw)
    return path


def test_a_bag_gives_the_fit_of_the_same_samples_as_a_csv(synthetic, tmp_path):
    pytest.importorskip('rosbags', reason=installed.ROSBAGS_MISSING)
    rows = slice(0, None, 10)
    table, forces = synthetic.table[rows], synthetic.forces[rows]
    bag = write_bag(tmp_path / 'run_bag', table, forces)
    part = write_csv(tmp_path / 'part.csv', INPUT_COLUMNS + FORCE_COLUMNS,
                     np.column_stack([table, forces]))
    from_bag, from_csv = tmp_path / 'bag.yaml', tmp_path / 'csv.yaml'
    assert identify('--input', bag, '--measured-topic', '/measured_efforts', '--params',
                    ','.join(PARAMS), '--output', from_bag) == 0
    assert identify('--input', part, '--params', ','.join(PARAMS), '--output', from_csv) == 0
    a, b = load_model(from_bag), load_model(from_csv)
    assert a.links['MP'].mass == pytest.approx(b.links['MP'].mass, rel=1e-9)
    np.testing.assert_allclose(a.links['MP'].com, b.links['MP'].com, atol=1e-9)
    np.testing.assert_allclose(a.leg_viscous_friction, b.leg_viscous_friction, rtol=1e-9)
    assert abs(a.links['MP'].mass / synthetic.truth.links['MP'].mass - 1) <= 0.005


# ----- bad input: a clear error naming what is wrong, and nothing written ------------------
def bad_rows(synthetic, count=2000):
    return np.column_stack([synthetic.table, synthetic.forces])[:count].copy()


def _nan_row(synthetic, path):
    rows = bad_rows(synthetic)
    rows[9, len(INPUT_COLUMNS) + 2] = np.nan             # f3 of the 10th sample
    return write_csv(path, INPUT_COLUMNS + FORCE_COLUMNS, rows)


def _unordered(synthetic, path):
    rows = bad_rows(synthetic)
    rows[[20, 21], 0] = rows[[21, 20], 0]
    return write_csv(path, INPUT_COLUMNS + FORCE_COLUMNS, rows)


def _missing_column(synthetic, path):
    rows = bad_rows(synthetic)
    keep = [k for k, name in enumerate(INPUT_COLUMNS + FORCE_COLUMNS) if name != 'f4']
    return write_csv(path, tuple(np.array(INPUT_COLUMNS + FORCE_COLUMNS)[keep]), rows[:, keep])


def _too_few(synthetic, path):
    return write_csv(path, INPUT_COLUMNS + FORCE_COLUMNS, bad_rows(synthetic, 40))


def _constant_pose(synthetic, path):
    """Write 2 s of a robot standing still at home: its forces, and nothing to identify."""
    model = synthetic.truth
    count = 2000
    table = np.zeros((count, len(INPUT_COLUMNS)))
    table[:, 0] = np.arange(count) / RATE
    table[:, 1:4], table[:, 7] = model.home_position, 1.0
    forces = InverseDynamics(model).solve_batch(table[:, 1:4], table[:, 4:8], table[:, 8:14],
                                                table[:, 14:20]).actuator_forces
    forces = forces + np.random.default_rng(1).normal(size=forces.shape) * 0.1
    return write_csv(path, INPUT_COLUMNS + FORCE_COLUMNS, np.column_stack([table, forces]))


def _names_missing(synthetic, path):
    pytest.importorskip('rosbags', reason=installed.ROSBAGS_MISSING)
    rows = bad_rows(synthetic, 300)
    names = tuple(n for n in ACTUATOR_NAMES if n != 'leg3_actuator')
    return write_bag(path, rows[:, :len(INPUT_COLUMNS)], rows[:, len(INPUT_COLUMNS):], names)


BAD_INPUTS = {
    'nan': (_nan_row, [':11:', 'column f3', 'not finite']),
    'unordered': (_unordered, [':23:', 'does not increase']),
    'missing': (_missing_column, [':1:', 'missing column(s) f4']),
    'few': (_too_few, ['too few samples: 40']),
    'constant': (_constant_pose, ['no excitation', 'MP.']),
    'names': (_names_missing, ['measured names missing: leg3_actuator']),
}


@pytest.mark.parametrize('case', BAD_INPUTS)
def test_bad_input_is_refused_naming_what_is_wrong(synthetic, tmp_path, capsys, case):
    make, needles = BAD_INPUTS[case]
    path = make(synthetic, tmp_path / ('bad_bag' if case == 'names' else 'bad.csv'))
    output = tmp_path / 'fitted.yaml'
    extra = ['--measured-topic', '/measured_efforts'] if case == 'names' else []
    assert identify('--input', path, '--params', 'payload', '--output', output, *extra) == 1
    err = capsys.readouterr().err
    assert err.startswith('rrrp-dynamics: error: ') and len(err.strip().splitlines()) == 1
    for needle in needles:
        assert needle in err, err
    assert not output.exists()
    assert not list(tmp_path.glob('*.partial'))


def test_a_physically_inconsistent_fit_is_not_written(synthetic, tmp_path, capsys):
    """Forces of a platform of negative mass (the regressor, linear): refused, saying so."""
    from rrrp_dynamics import inertial_parameters
    rows = synthetic.table[:3000]
    dynamics = InverseDynamics(synthetic.base)
    regressor = identification.regressor_of(dynamics, rows, ('payload',))
    values = inertial_parameters.parameter_vector(synthetic.base, ('payload',)).copy()
    values[list(regressor.names).index('MP.m')] = -2.0
    forces = (regressor.matrix @ values + regressor.offset).reshape(-1, 6)
    path = write_csv(tmp_path / 'negative.csv', INPUT_COLUMNS + FORCE_COLUMNS,
                     np.column_stack([rows, forces]))
    output = tmp_path / 'fitted.yaml'
    assert identify('--input', path, '--params', 'payload', '--output', output) == 1
    captured = capsys.readouterr()
    assert 'not physically consistent' in captured.err and 'MP' in captured.err
    assert 'NOT PHYSICALLY CONSISTENT' in captured.out
    assert not output.exists()


def test_options_are_checked(tmp_path, capsys):
    for args in (['--params', 'payload,mass'], ['--params', 'payload', '--validate', '1'],
                 ['--params', 'payload', '--cutoff', '-3']):
        with pytest.raises(SystemExit) as exit_info:
            identify('--input', tmp_path / 'x.csv', '--output', tmp_path / 'y.yaml', *args)
        assert exit_info.value.code == 2
    assert 'payload, friction, links, drive' in capsys.readouterr().err


def test_the_drive_set_fits_the_motor_currents(synthetic, tmp_path):
    """A drive whose rotor inertia and motor friction differ from the file's, from currents."""
    example = Path(__file__).resolve().parents[1] / 'config' / 'example_drive_6rrrprr.yaml'
    base = load_model(example)
    drive = dataclasses.replace(base.drive, rotor_inertia=1.3 * base.drive.rotor_inertia,
                                viscous_friction=0.7 * base.drive.viscous_friction)
    rows = synthetic.table[::5]
    result = InverseDynamics(dataclasses.replace(base, drive=drive)).solve_batch(
        rows[:, 1:4], rows[:, 4:8], rows[:, 8:14], rows[:, 14:20], rows[:, 20:26])
    currents = result.motor_currents
    noise = NOISE_FRACTION * np.sqrt(np.mean(currents ** 2, axis=0))
    measured = currents + np.random.default_rng(5).normal(size=currents.shape) * noise
    path = write_csv(tmp_path / 'currents.csv', INPUT_COLUMNS + CURRENT_COLUMNS,
                     np.column_stack([rows, measured]))
    output = tmp_path / 'fitted.yaml'
    assert identify('--input', path, '--params', 'drive', '--model', example, '--output',
                    output) == 0
    fitted = load_model(output).drive
    assert fitted.rotor_inertia == pytest.approx(drive.rotor_inertia, rel=0.02)
    assert fitted.viscous_friction == pytest.approx(drive.viscous_friction, rel=0.05)
    assert fitted.coulomb_friction == pytest.approx(drive.coulomb_friction, rel=0.02)
    assert fitted.screw_lead == drive.screw_lead and fitted.efficiency == drive.efficiency


def test_data_of_the_twin_an_independent_plant(synthetic, tmp_path):
    """
    Check identify on data of the MuJoCo twin: a plant that is not the solver.

    The twin of a model with the payload (no friction: MuJoCo's frictionloss is not the tanh
    law) tracks the excitation with leg PD plus the feedforward of the base model; the
    encoders' q4 and the forces the legs applied, as a robot would log them, go to
    ``identify`` from leg positions only.
    """
    pytest.importorskip('mujoco')
    from rrrp_dynamics import plant as plant_tool
    from rrrp_dynamics import simulate
    truth = dataclasses.replace(synthetic.truth, leg_viscous_friction=0.0,
                                leg_coulomb_friction=0.0)
    table = synthetic.table
    rotations = np.array([quaternion_to_matrix(q) for q in table[:, 4:8]])
    setpoints = simulate.Setpoints(table[:, 0], table[:, 1:4], rotations, table[:, 8:14],
                                   table[:, 14:20], table[:, 20:26], truth.gravity)
    reference = simulate.reference(InverseDynamics(synthetic.base), setpoints)
    twin = plant_tool.Plant(truth, gravity=truth.gravity)
    run = simulate.run_controller(twin, setpoints, reference, 'pd+ff',
                                  simulate.leg_gains(synthetic.base, simulate.BANDWIDTH))
    q4 = run.leg_error + reference.q[:, :, 3]
    path = write_csv(tmp_path / 'twin.csv', LEG_POSITION_COLUMNS + FORCE_COLUMNS,
                     np.column_stack([table[:, 0], q4, run.forces]))
    output = tmp_path / 'fitted_twin.yaml'
    assert identify('--input', path, '--params', 'payload', '--output', output) == 0
    fitted, true = load_model(output).links['MP'], truth.links['MP']
    assert abs(fitted.mass / true.mass - 1) <= 0.005     # the targets of solve's data
    assert np.linalg.norm(fitted.com - true.com) <= 1e-3
