"""
The digital twin (issue 21): the URDF and MJCF of ``describe`` and the MuJoCo plant.

Truths the twin does not share: an independent URDF parser's forward kinematics (yourdfpy)
against the model's joint points and the setpoint's pose; MuJoCo's own forward dynamics of
the MJCF, at a state of the core with the core's actuator forces applied, against the
setpoint's acceleration (the fidelity target of the issue); the bodies' inertia as MuJoCo
compiled it against the model file's numbers.  Skipped, saying why, without mujoco or
yourdfpy (the ``sim`` extra).
"""
from __future__ import annotations

import json
from pathlib import Path
import subprocess

import installed
import numpy as np
import pytest
from rrrp_dynamics import describe, simulate
from rrrp_dynamics.csv_io import INPUT_COLUMNS
from rrrp_dynamics.dynamics import InverseDynamics
from rrrp_dynamics.model import default_model, default_model_dict, load_model, model_from_dict
from rrrp_dynamics.plant import Plant, PlantError
from rrrp_dynamics.trajectory import paper_state, paper_wrench_on_platform, SinusoidalMotion
import yaml

SIM_MISSING = "the twin's tests need mujoco and yourdfpy: pip install -e '.[sim]'"
mujoco = pytest.importorskip('mujoco', reason=SIM_MISSING)
yourdfpy = pytest.importorskip('yourdfpy', reason=SIM_MISSING)

CONFIG = Path(__file__).resolve().parent.parent / 'config'
BUNDLED_MODELS = sorted(p for p in CONFIG.glob('*_6rrrprr.yaml'))
#: The issue's fidelity target: ‖Δa‖ ≤ 1e-3·(‖a‖ + g), ‖Δα‖ ≤ 1e-3·(‖α‖ + g/r_p).
FIDELITY = 1e-3
STATES = 200


def full_tensor(principal, angles):
    """Return the six elements of R diag(principal) Rᵀ, R = Rz(a)·Ry(b)·Rx(c)."""
    from rrrp_dynamics.rotation import rpy_to_matrix
    rotation = rpy_to_matrix(*reversed(angles))
    m = rotation @ np.diag(principal) @ rotation.T
    return [float(m[i, j]) for i, j in ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))]


def other_model():
    """
    Return a heavier platform on other geometry (a model file of another machine).

    Every body with a full inertia tensor (its principal axes turned off the link's
    frame) and the legs with viscous friction (the MJCF's joint 4 damping).
    """
    data = default_model_dict()
    data['geometry'].update(platform_radius=0.1, base_radius=0.18, base_pair_angle=80.0,
                            platform_pair_angle=30.0, home_height=0.31)
    data['joints']['stroke'] = [0.2, 0.32]
    data['links']['MP'] = {'mass': 9.0, 'com': [0.004, -0.003, -0.02],
                           'inertia': full_tensor([6e-2, 7e-2, 1.1e-1], (0.3, -0.2, 0.5))}
    for k, name in enumerate(describe.LEG_LINKS):
        link = data['links'][name]
        link['inertia'] = full_tensor(link['inertia'], (0.2 + 0.1 * k, 0.4, -0.3 * k))
    data['actuator']['leg_viscous_friction'] = [20.0, 35.0, 50.0, 10.0, 0.0, 80.0]
    return model_from_dict(data, '<heavier platform, other geometry>')


def homogeneous(rotation, position):
    matrix = np.eye(4)
    matrix[:3, :3], matrix[:3, 3] = rotation, position
    return matrix


def paper_states(count):
    for t in np.linspace(0.0, 3.0, count):
        state = paper_state(float(t))
        yield state, paper_wrench_on_platform(float(t), state.rotation)


def random_states(count, model, seed=7):
    rng = np.random.default_rng(seed)
    motion = SinusoidalMotion.random(rng, max_translation=(0.01, 0.01, 0.008))
    for t in np.linspace(0.0, 2.0, count):
        yield motion.state(float(t), model.home_height), rng.normal(0.0, [5, 5, 5, 0.5, 0.5, 0.5])


# ----- the URDF ------------------------------------------------------------------------------
def load_urdf(tmp_path, model):
    path = tmp_path / 'machine.urdf'
    path.write_text(describe.urdf(model), encoding='utf-8')
    return yourdfpy.URDF.load(str(path), build_collision_scene_graph=False, load_meshes=False)


@pytest.mark.parametrize('which', ['paper', 'other'])
def test_urdf_closes_every_loop_at_the_setpoint(tmp_path, which):
    model = default_model() if which == 'paper' else other_model()
    robot = load_urdf(tmp_path, model)
    assert sorted(robot.actuated_joint_names) == sorted(      # the node's joint_states names
        f'leg{leg}_joint{i}' for leg in range(1, 7) for i in range(1, 7))
    dynamics = InverseDynamics(model)
    rng = np.random.default_rng(3)
    motion = SinusoidalMotion.random(rng, max_translation=(0.01, 0.01, 0.008))
    for state in [paper_state(1.0, model.home_height), motion.state(0.37, model.home_height)]:
        q = dynamics.solve(state.position, state.rotation, state.twist, state.accel).motion.q
        robot.update_cfg({describe.joint_name(leg + 1, i + 1): q[leg, i]
                          for leg in range(6) for i in range(6)})
        platform = robot.get_transform('platform', 'base')
        assert np.abs(platform[:3, 3] - state.position).max() <= 1e-9
        assert np.abs(platform[:3, :3] - state.rotation).max() <= 1e-9
        for leg in range(6):
            tip = robot.get_transform(describe.link_name(leg + 1, 6), 'base')
            wanted = platform @ homogeneous(model.platform_frames[leg], model.platform_points[leg])
            assert np.abs(tip[:3, 3] - wanted[:3, 3]).max() <= 1e-9, leg
            assert np.abs(tip[:3, :3] - wanted[:3, :3]).max() <= 1e-9, leg


def test_urdf_inertials_and_limits_are_the_models(tmp_path):
    model = other_model()
    robot = load_urdf(tmp_path, model)
    for leg in range(1, 7):
        for i, name in enumerate(describe.LEG_LINKS, start=1):
            inertial = robot.link_map[describe.link_name(leg, i)].inertial
            link = model.link(name)
            assert inertial.mass == link.mass
            assert np.array_equal(inertial.origin[:3, 3], link.com)
            assert np.array_equal(inertial.origin[:3, :3], np.eye(3))
            assert np.array_equal(inertial.inertia, link.inertia)
        assert robot.link_map[describe.link_name(leg, 6)].inertial is None
        limit = robot.joint_map[describe.joint_name(leg, 4)].limit
        assert (limit.lower, limit.upper) == model.stroke
        assert robot.joint_map[describe.joint_name(leg, 4)].type == 'prismatic'
    inertial = robot.link_map['platform'].inertial
    assert inertial.mass == 9.0 and np.array_equal(inertial.origin[:3, 3], model.link('MP').com)
    assert np.array_equal(inertial.inertia, model.link('MP').inertia)


# ----- the MJCF ------------------------------------------------------------------------------
def test_mjcf_bodies_carry_the_models_inertia():
    model = other_model()
    plant = Plant(model)
    dynamics = InverseDynamics(model)
    state = paper_state(0.8, model.home_height)
    q = dynamics.solve(state.position, state.rotation, state.twist, state.accel).motion
    plant.assemble(q.q, q.qd, state.position, state.rotation, state.twist)
    mj, data = plant.mj_model, plant.data
    for leg in range(1, 7):
        for i, name in enumerate(describe.LEG_LINKS, start=1):
            body = mj.body(describe.link_name(leg, i)).id
            link = model.link(name)
            assert mj.body_mass[body] == pytest.approx(link.mass, rel=1e-12)
            # MuJoCo's principal moments and axes (body_iquat) give the full tensor again.
            axes = np.zeros(9)
            mujoco.mju_quat2Mat(axes, mj.body_iquat[body])
            axes = axes.reshape(3, 3)
            tensor = axes @ np.diag(mj.body_inertia[body]) @ axes.T
            assert np.count_nonzero(link.inertia - np.diag(np.diagonal(link.inertia)))
            assert np.abs(tensor - link.inertia).max() <= 1e-12 * np.abs(link.inertia).max()
            assert np.abs(mj.body_ipos[body] - link.com).max() <= 1e-15
    # The platform and the six tips, welded: together the model's platform, about O_P in P.
    position, rotation = plant.pose()
    bodies = [mj.body('platform').id] + [mj.body(describe.link_name(j, 6)).id
                                         for j in range(1, 7)]
    mass = sum(mj.body_mass[b] for b in bodies)
    first = sum(mj.body_mass[b] * rotation.T @ (data.xipos[b] - position) for b in bodies)
    inertia = np.zeros((3, 3))
    for b in bodies:
        axes = rotation.T @ data.ximat[b].reshape(3, 3)
        c = rotation.T @ (data.xipos[b] - position)
        about_com = axes @ np.diag(mj.body_inertia[b]) @ axes.T
        inertia += about_com + mj.body_mass[b] * (c @ c * np.eye(3) - np.outer(c, c))
    link = model.link('MP')
    c = link.com
    wanted = link.inertia + link.mass * (c @ c * np.eye(3) - np.outer(c, c))
    assert mass == pytest.approx(link.mass, rel=1e-12)
    assert np.abs(first / mass - c).max() <= 1e-12
    assert np.abs(inertia - wanted).max() <= 1e-12 * np.abs(wanted).max()


def test_mjcf_assembled_at_home_has_closed_welds():
    model = default_model()
    plant = Plant(model)
    assert plant.weld_violation() <= 1e-9           # the MJCF's keyframe: home, at rest
    result = InverseDynamics(model).solve(model.home_position, np.eye(3), np.zeros(6),
                                          np.zeros(6))
    assert plant.assemble(result.motion.q, result.motion.qd, model.home_position,
                          np.eye(3)) <= 1e-9
    assert np.abs(plant.leg_positions() - model.q_home[:, 3]).max() <= 1e-12
    position, rotation = plant.pose()
    assert np.abs(position - model.home_position).max() <= 1e-12
    assert np.abs(rotation - np.eye(3)).max() <= 1e-12


def fidelity(model, states):
    """Worst ‖Δa‖/(‖a‖ + g) and ‖Δα‖/(‖α‖ + g/r_p) of the twin over the states."""
    plant = Plant(model)
    dynamics = InverseDynamics(model)
    g = np.linalg.norm(model.gravity)
    worst = np.zeros(3)
    for state, wrench in states:
        result = dynamics.solve(state.position, state.rotation, state.twist, state.accel,
                                wrench=wrench)
        violation = plant.assemble(result.motion.q, result.motion.qd, state.position,
                                   state.rotation, state.twist)
        plant.apply(result.actuator_forces, wrench)
        plant.forward()
        acceleration = plant.acceleration()
        error = acceleration - state.accel
        worst = np.maximum(worst, [
            np.linalg.norm(error[:3]) / (np.linalg.norm(state.accel[:3]) + g),
            np.linalg.norm(error[3:]) / (np.linalg.norm(state.accel[3:])
                                         + g / model.platform_radius),
            violation])
    return worst


@pytest.mark.parametrize('which', ['paper', 'other'])
def test_twin_accelerates_as_the_core_says(which):
    model = default_model() if which == 'paper' else other_model()
    count = STATES if which == 'paper' else STATES // 4
    for states in (paper_states(count), random_states(count, model)):
        linear, angular, violation = fidelity(model, states)
        assert violation <= 1e-9
        assert linear <= FIDELITY, linear
        assert angular <= FIDELITY, angular


def test_mjcf_joint4_carries_the_leg_friction():
    """F_v as damping, F_c as frictionloss on each leg's joint 4, added to the drive's."""
    data = yaml.safe_load((CONFIG / 'example_drive_6rrrprr.yaml').read_text(encoding='utf-8'))
    viscous, coulomb = [20.0, 35.0, 50.0, 10.0, 0.0, 80.0], [1.0, 0.0, 2.0, 3.0, 4.0, 5.0]
    data['actuator'].update(leg_viscous_friction=viscous, leg_coulomb_friction=coulomb)
    model = model_from_dict(data, 'friction')
    k = model.drive.ratio
    for drive in (False, True):
        mj = mujoco.MjModel.from_xml_string(describe.mjcf(model, drive=drive))
        for leg in range(1, 7):
            joint = mj.joint(describe.joint_name(leg, 4))
            own = (model.drive.viscous_friction * k * k, model.drive.coulomb_friction * k)
            base = own if drive else (0.0, 0.0)
            assert joint.damping[0] == pytest.approx(viscous[leg - 1] + base[0], rel=1e-12)
            assert joint.frictionloss[0] == pytest.approx(coulomb[leg - 1] + base[1],
                                                          rel=1e-12)
    assert 'frictionloss' not in describe.mjcf(default_model())      # none: none written


def test_twin_with_the_drive_accelerates_as_the_drive_law_says():
    """The drive's rotor inertia and viscous friction on joint 4: k·τ_m moves the twin."""
    data = yaml.safe_load((CONFIG / 'example_drive_6rrrprr.yaml').read_text(encoding='utf-8'))
    data['actuator']['drive'].update(efficiency=1.0, coulomb_friction=0.0)  # no MJCF twin
    model = model_from_dict(data, 'lossless drive')
    plant = Plant(model, drive=True)
    dynamics = InverseDynamics(model)
    k = model.drive.ratio
    g = np.linalg.norm(model.gravity)
    reflected = []
    for state, wrench in random_states(50, model, seed=11):
        result = dynamics.solve(state.position, state.rotation, state.twist, state.accel,
                                wrench=wrench)
        plant.assemble(result.motion.q, result.motion.qd, state.position, state.rotation,
                       state.twist)
        plant.apply(k * result.motor_torques, wrench)
        plant.forward()
        error = plant.acceleration() - state.accel
        assert np.linalg.norm(error[:3]) <= FIDELITY * (np.linalg.norm(state.accel[:3]) + g)
        assert np.linalg.norm(error[3:]) <= FIDELITY * (np.linalg.norm(state.accel[3:])
                                                        + g / model.platform_radius)
        reflected.append(np.abs(k * result.motor_torques - result.actuator_forces).max())
    assert max(reflected) > 1.0          # the drive's terms matter: without them it would fail


def test_twin_tells_a_wrong_force():
    """One leg 1 % off: the twin's acceleration leaves the fidelity target."""
    model = default_model()
    plant = Plant(model)
    state = paper_state(1.0)
    result = InverseDynamics(model).solve(state.position, state.rotation, state.twist,
                                          state.accel)
    plant.assemble(result.motion.q, result.motion.qd, state.position, state.rotation,
                   state.twist)
    plant.apply(result.actuator_forces * [1.01, 1, 1, 1, 1, 1])
    plant.forward()
    error = plant.acceleration() - state.accel
    assert np.linalg.norm(error[:3]) > FIDELITY * (np.linalg.norm(state.accel[:3]) + 9.8)


def test_a_model_mujoco_cannot_take_is_refused_naming_it():
    data = default_model_dict()
    data['links']['L3']['inertia'] = [8.8e-4, 8.8e-4, 0.0]      # a slender part: the core's ok
    model = model_from_dict(data, 'slender.yaml')
    with pytest.raises(PlantError, match=r'slender\.yaml.*leg1_L3'):
        Plant(model)


# ----- the command line --------------------------------------------------------------------
def run(*args):
    return subprocess.run([installed.script('rrrp-dynamics'), *map(str, args)],
                          capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize('path', BUNDLED_MODELS, ids=lambda p: p.name)
def test_describe_every_bundled_model(tmp_path, path):
    model = load_model(path)
    for fmt in describe.FORMATS:
        out = tmp_path / f'machine.{fmt}'
        done = run('describe', '--format', fmt, '--model', path, '--output', out)
        assert done.returncode == 0, done.stderr
        assert out.read_text(encoding='utf-8') == describe.describe(model, fmt)
    loaded = mujoco.MjModel.from_xml_path(str(tmp_path / 'machine.mjcf'))
    assert (loaded.nu, loaded.neq, loaded.nq) == (6, 6, 43)
    robot = yourdfpy.URDF.load(str(tmp_path / 'machine.urdf'), load_meshes=False,
                               build_collision_scene_graph=False)
    assert len(robot.actuated_joint_names) == 36


def test_describe_to_stdout_and_bad_model(tmp_path):
    done = run('describe', '--format', 'urdf')
    assert done.returncode == 0 and done.stdout == describe.urdf(default_model())
    bad = tmp_path / 'bad.yaml'
    bad.write_text('geometry: 1\n', encoding='utf-8')
    done = run('describe', '--format', 'mjcf', '--model', bad)
    assert done.returncode == 2 and 'bad.yaml' in done.stderr
    done = run('describe', '--format', 'mjcf', '--drive')
    assert done.returncode == 2 and 'no actuator.drive' in done.stderr
    drive_model = CONFIG / 'example_drive_6rrrprr.yaml'
    done = run('describe', '--format', 'urdf', '--drive', '--model', drive_model)
    assert done.returncode == 2 and 'only the MJCF' in done.stderr
    done = run('describe', '--format', 'mjcf', '--drive', '--model', drive_model)
    model = load_model(drive_model)
    assert done.returncode == 0 and done.stdout == describe.mjcf(model, drive=True)
    joint = mujoco.MjModel.from_xml_string(done.stdout).joint('leg3_joint4')
    k = model.drive.ratio
    assert joint.armature[0] == pytest.approx(model.drive.rotor_inertia * k * k, rel=1e-12)
    assert joint.damping[0] == pytest.approx(model.drive.viscous_friction * k * k, rel=1e-12)


# ----- the plant, stepped --------------------------------------------------------------------
def test_plant_holds_the_platform_with_the_cores_forces_and_drops_it_without():
    model = default_model()
    plant = Plant(model)
    hold = InverseDynamics(model).solve(model.home_position, np.eye(3), np.zeros(6),
                                        np.zeros(6)).actuator_forces
    heights = {}
    for name, forces in (('hold', hold), ('none', np.zeros(6)), ('double', 2 * hold)):
        plant.reset()
        plant.apply(forces)
        plant.step(100)                                      # 50 ms
        heights[name] = plant.pose()[0][2] - model.home_height
        # Held: the welds pass steady forces (nm). Falling or thrown up at ~g, the
        # first-order integrator lets them drift by a few 1e-7 m (doc/twin.md).
        assert plant.weld_violation() <= (1e-8 if name == 'hold' else 1e-6)
        assert plant.time == pytest.approx(0.05, rel=1e-12)
    assert abs(heights['hold']) <= 1e-7
    assert heights['none'] < -1e-3 and heights['double'] > 1e-3     # the force's sign
    assert np.all(np.isfinite(plant.leg_positions()))


def test_plant_sensors_read_the_state_of_the_core():
    model = default_model()
    plant = Plant(model)
    state = paper_state(1.3)
    motion = InverseDynamics(model).solve(state.position, state.rotation, state.twist,
                                          state.accel).motion
    plant.assemble(motion.q, motion.qd, state.position, state.rotation, state.twist)
    q4, q4_rate = plant.sensed_legs()
    assert np.abs(q4 - motion.q[:, 3]).max() <= 1e-15
    assert np.abs(q4_rate - motion.qd[:, 3]).max() <= 1e-15
    assert np.array_equal(q4, plant.leg_positions())
    assert np.array_equal(q4_rate, plant.leg_rates())
    sensor = plant.data.sensor
    assert np.abs(sensor('platform_pos').data - state.position).max() <= 1e-15
    assert np.abs(sensor('platform_quat').data
                  - describe.mjcf_quaternion(state.rotation)).max() <= 1e-12
    assert np.abs(sensor('platform_linvel').data - state.twist[:3]).max() <= 1e-12
    assert np.abs(sensor('platform_angvel').data - state.twist[3:]).max() <= 1e-12
    assert np.abs(plant.twist() - state.twist).max() <= 1e-12
    position, rotation = plant.pose()
    assert np.abs(rotation - state.rotation).max() <= 1e-12
    assert np.array_equal(position, state.position)


@pytest.mark.parametrize('forces', [np.zeros(5), [1, 2, 3, 4, 5, np.nan]])
def test_plant_refuses_bad_forces(forces):
    plant = Plant(default_model())
    plant.apply(np.full(6, 17.0))
    with pytest.raises(PlantError, match='6 finite numbers'):
        plant.apply(forces)
    assert np.array_equal(plant.data.ctrl, np.full(6, 17.0))     # the force stays what it was


# ----- the closed loop ------------------------------------------------------------------------
@pytest.fixture(scope='module')
def fast_paper():
    """Condition 3 at four times the paper's rates, 1 kHz: its setpoints and their solution."""
    model = default_model()
    setpoints = simulate.paper_setpoints(3, 1000.0, 4.0)
    return model, setpoints, simulate.reference(InverseDynamics(model), setpoints)


def test_feedforward_pays_tenfold_and_a_late_one_less(fast_paper):
    model, setpoints, ref = fast_paper
    plant = Plant(model)
    gains = simulate.leg_gains(model)
    runs = {(c, d): simulate.run_controller(plant, setpoints, ref, c, gains, d).summary()
            for c, d in (('pd', 0), ('pd+ff', 0), ('pd+ff', 2), ('ff', 0))}
    pd, pd_ff = runs['pd', 0]['rms_position_mm'], runs['pd+ff', 0]['rms_position_mm']
    assert pd_ff <= pd / 10
    assert runs['pd+ff', 2]['rms_position_mm'] > 2 * pd_ff      # two periods late: worse
    assert runs['pd+ff', 2]['rms_position_mm'] <= pd / 10
    assert runs['ff', 0]['max_position_mm'] > 10 * runs['pd+ff', 0]['max_position_mm']
    # pd alone: gravity and the load sag the legs by about (17 N + …)/k_p.
    sag_um = 17.0 / gains[0] * 1e6
    assert 0.3 * sag_um < runs['pd', 0]['rms_leg_um'] < 3 * sag_um


def test_the_run_starts_on_the_trajectory_or_at_rest(fast_paper):
    model, setpoints, ref = fast_paper
    plant = Plant(model)
    gains = simulate.leg_gains(model)
    on = simulate.run_controller(plant, setpoints, ref, 'pd+ff', gains)
    assert np.abs(on.position_error[0]).max() <= 1e-12 and on.orientation_error[0] <= 1e-9
    assert np.abs(on.leg_error[0]).max() <= 1e-12
    rest = simulate.run_controller(plant, setpoints, ref, 'pd+ff', gains, start='rest')
    assert rest.summary()['max_position_mm'] > 3 * on.summary()['max_position_mm']


def write_setpoints(path, rows):
    header = ','.join(INPUT_COLUMNS)
    np.savetxt(path, np.array(rows), delimiter=',', header=header, comments='', fmt='%.17g')
    return path


def home_rows(model, count, step):
    return [[k * step, *model.home_position, 0, 0, 0, 1, *np.zeros(18)] for k in range(count)]


def test_a_csv_must_step_by_the_control_period(tmp_path):
    model = default_model()
    rows = home_rows(model, 6, 0.001)
    rows[4][0] += 0.0005
    path = write_setpoints(tmp_path / 'uneven.csv', rows)
    with pytest.raises(simulate.SimulationError, match=r'uneven\.csv:6: t steps by 0\.0015'):
        simulate.csv_setpoints(path, 1000.0)
    rows[4][0] -= 0.0005
    assert len(simulate.csv_setpoints(write_setpoints(path, rows), 1000.0).t) == 6


def test_a_trajectory_outside_the_stroke_names_the_time(tmp_path):
    model = default_model()
    rows = home_rows(model, 8, 0.001)
    rows[5][3] += 0.06                                  # 6 cm up: beyond the stroke
    setpoints = simulate.csv_setpoints(write_setpoints(tmp_path / 'far.csv', rows), 1000.0)
    with pytest.raises(simulate.SimulationError, match=r'at t = 0\.005 s.*stroke'):
        simulate.run_simulation(model, setpoints, ('pd',))


def test_simulate_command(tmp_path):
    out = tmp_path / 'sim'
    done = run('simulate', '--speed', '4', '--controller', 'pd,pd+ff', '--out', out,
               '--json', tmp_path / 'errors.json')
    assert done.returncode == 0, done.stderr
    errors = json.loads((tmp_path / 'errors.json').read_text(encoding='utf-8'))
    assert sorted(errors) == ['pd', 'pd+ff']
    assert sorted(errors['pd']) == sorted(simulate.SUMMARY_KEYS)
    assert errors['pd+ff']['rms_position_mm'] <= errors['pd']['rms_position_mm'] / 10
    assert 'real time' in done.stdout
    table = np.loadtxt(out / 'simulate.csv', delimiter=',', skiprows=1)
    assert table.shape == (751, 4 + 2 * 16)
    assert (out / 'tracking_errors.png').read_bytes().startswith(b'\x89PNG')
    picture = out / 'twin.png'
    assert picture.exists() or 'picture skipped' in done.stdout
    bad = run('simulate', '--controller', 'pd,fast', '--out', out)
    assert bad.returncode == 2 and 'fast' in bad.stderr
    bad = run('simulate', '--speed', '0', '--out', out)
    assert bad.returncode == 2 and '--speed' in bad.stderr


def test_simulate_command_on_a_csv(tmp_path):
    model = default_model()
    rows = home_rows(model, 40, 0.002)
    path = write_setpoints(tmp_path / 'still.csv', rows)
    done = run('simulate', '--trajectory', path, '--rate', '500', '--controller', 'pd+ff',
               '--out', tmp_path / 'out', '--json', tmp_path / 'errors.json')
    assert done.returncode == 0, done.stderr
    errors = json.loads((tmp_path / 'errors.json').read_text(encoding='utf-8'))
    assert errors['pd+ff']['max_position_mm'] <= 1e-4       # holding still, with gravity
    rows[5][3] += 0.06
    done = run('simulate', '--trajectory', write_setpoints(tmp_path / 'far.csv', rows),
               '--rate', '500', '--out', tmp_path / 'out')
    assert done.returncode == 1 and 'at t = 0.01 s' in done.stderr, done.stderr
    done = run('simulate', '--trajectory', path, '--out', tmp_path / 'out')   # 1 kHz: no
    assert done.returncode == 1 and 'still.csv:3: t steps by 0.002' in done.stderr


# ----- what the package installs ---------------------------------------------------------------
REPO = Path(__file__).resolve().parent.parent


def test_the_installed_urdf_is_what_describe_writes():
    installed_urdf = REPO / 'urdf' / 'rrrp_hexapod.urdf'
    assert installed_urdf.read_text(encoding='utf-8') == describe.urdf(default_model())


def test_display_launch_file():
    source = (REPO / 'launch' / 'display.launch.py').read_text(encoding='utf-8')
    compile(source, 'display.launch.py', 'exec')
    pytest.importorskip('launch_ros', reason='launch_ros is a ROS package (a ROS machine)')
    import importlib.util
    spec = importlib.util.spec_from_file_location('display_launch',
                                                  REPO / 'launch' / 'display.launch.py')
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert module.generate_launch_description().entities
