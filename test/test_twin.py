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

from pathlib import Path
import subprocess

import installed
import numpy as np
import pytest
from rrrp_dynamics import describe
from rrrp_dynamics.dynamics import InverseDynamics
from rrrp_dynamics.model import default_model, default_model_dict, load_model, model_from_dict
from rrrp_dynamics.plant import Plant, PlantError
from rrrp_dynamics.trajectory import paper_state, paper_wrench_on_platform, SinusoidalMotion

SIM_MISSING = "the twin's tests need mujoco and yourdfpy: pip install -e '.[sim]'"
mujoco = pytest.importorskip('mujoco', reason=SIM_MISSING)
yourdfpy = pytest.importorskip('yourdfpy', reason=SIM_MISSING)

CONFIG = Path(__file__).resolve().parent.parent / 'config'
BUNDLED_MODELS = sorted(p for p in CONFIG.glob('*_6rrrprr.yaml'))
#: The issue's fidelity target: ‖Δa‖ ≤ 1e-3·(‖a‖ + g), ‖Δα‖ ≤ 1e-3·(‖α‖ + g/r_p).
FIDELITY = 1e-3
STATES = 200


def other_model():
    """Return a heavier platform on other geometry (a model file of another machine)."""
    data = default_model_dict()
    data['geometry'].update(platform_radius=0.1, base_radius=0.18, base_pair_angle=80.0,
                            platform_pair_angle=30.0, home_height=0.31)
    data['joints']['stroke'] = [0.2, 0.32]
    data['links']['MP'] = {'mass': 9.0, 'com': [0.004, -0.003, -0.02],
                           'inertia': [6e-2, 7e-2, 1.1e-1]}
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
    assert sorted(robot.actuated_joint_names) == sorted(
        describe.joint_name(leg, i) for leg in range(1, 7) for i in range(1, 7))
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
            assert np.array_equal(inertial.inertia, np.diag(link.inertia))
        assert robot.link_map[describe.link_name(leg, 6)].inertial is None
        limit = robot.joint_map[describe.joint_name(leg, 4)].limit
        assert (limit.lower, limit.upper) == model.stroke
        assert robot.joint_map[describe.joint_name(leg, 4)].type == 'prismatic'
    inertial = robot.link_map['platform'].inertial
    assert inertial.mass == 9.0 and np.array_equal(inertial.origin[:3, 3], model.link('MP').com)
    assert np.array_equal(inertial.inertia, np.diag(model.link('MP').inertia))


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
            assert mj.body_mass[body] == pytest.approx(model.link(name).mass, rel=1e-12)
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
    wanted = np.diag(link.inertia) + link.mass * (c @ c * np.eye(3) - np.outer(c, c))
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
