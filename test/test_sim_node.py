"""
The closed loop over ROS (issue 21 item 4): hexapod_sim_node, the controller, the player.

Real rclpy and real MuJoCo, no mocks.  The truth of the lock-step loop is the offline loop
(``simulate.run_controller``, in this process): the four nodes as processes (what ``make
sim`` starts) must give its errors to 1e-9 m.  The sim node's input checks run in this
process (its counters read directly): a command of the wrong length or with NaN refused and
counted with the force unchanged, a stale command zero force (real time).  Skipped, saying
why, without mujoco (the ``sim`` extra) or rclpy.
"""
from __future__ import annotations

import ast
import importlib.util
import os
from pathlib import Path
import subprocess
import sys
import threading

import installed
import numpy as np
import pytest

SIM_MISSING = "the twin's tests need mujoco: pip install -e '.[sim]'"
mujoco = pytest.importorskip('mujoco', reason=SIM_MISSING)
rclpy = pytest.importorskip('rclpy')

from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
import ros_helpers as rh  # noqa: E402
from rrrp_dynamics import contract, leg_control, sim_controller, sim_run, simulate  # noqa: E402
from rrrp_dynamics.dynamics import InverseDynamics  # noqa: E402
from rrrp_dynamics.model import default_model, default_model_dict  # noqa: E402
from rrrp_dynamics.plant import Plant  # noqa: E402
from rrrp_dynamics.rotation import matrix_to_quaternion, quaternion_to_matrix  # noqa: E402
from rrrp_dynamics.sim_node import HexapodSimNode  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402
import yaml  # noqa: E402

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
DOMAIN_ID = rh.module_domain(56)
REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope='module')
def context():
    with rh.ros_context(DOMAIN_ID) as ctx:
        yield ctx


class Spun:
    """Nodes spun by rclpy's executor in a thread (what the console scripts run)."""

    def __init__(self, ctx, *nodes):
        self.executor = SingleThreadedExecutor(context=ctx)
        self.nodes = nodes
        for node in nodes:
            self.executor.add_node(node)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()

    def close(self):
        self.executor.shutdown(timeout_sec=10.0)
        self.thread.join(timeout=10.0)
        for node in self.nodes:
            node.destroy_node()


class Controller:
    """The test's side of the sim: commands out, joint_states and platform_pose in."""

    def __init__(self, ctx, namespace):
        self.node = Node('test_controller', namespace=namespace, context=ctx)
        self.commands = self.node.create_publisher(Float64MultiArray, 'commands', 10)
        self.wrench = self.node.create_publisher(rh.WrenchStamped, 'external_wrench', 10)
        self.states, self.poses = [], []
        self.node.create_subscription(JointState, 'joint_states', self.states.append, 100)
        self.node.create_subscription(rh.PoseStamped, 'platform_pose', self.poses.append, 100)

    def send(self, values):
        self.commands.publish(Float64MultiArray(data=[float(v) for v in values]))


def sim_node(ctx, namespace, **params):
    return HexapodSimNode(context=ctx, namespace=namespace, parameter_overrides=[
        Parameter(k, value=v) for k, v in params.items()])


def efforts(states_msg):
    names = list(states_msg.name)
    return np.array([states_msg.effort[names.index(n)] for n in contract.ACTUATED_JOINT_NAMES])


# ----- the loop, against the offline loop ------------------------------------------------------
def test_lock_step_loop_gives_the_offline_loops_errors(tmp_path):
    """The four nodes as processes (make sim's), condition 3 at speed 4, the first 40 ms."""
    model = default_model()
    setpoints = simulate.trajectory_setpoints(model, 'paper', 3, 1000.0, 4.0, 0.04)
    ref = simulate.reference(InverseDynamics(model), setpoints)
    gains = leg_control.leg_gains(model)
    offline = simulate.run_controller(Plant(model), setpoints, ref, 'pd+ff', gains)
    with rh.environment(DOMAIN_ID):
        loop = sim_run.run_controller_over_ros(setpoints, ref, 'pd+ff', 'loop', tmp_path,
                                               mode='lock_step', speed=4.0, duration=0.04)
    run = loop.run
    assert loop.missing == 0 and len(run.orientation_error) == len(setpoints.t) == 41
    assert np.abs(run.position_error - offline.position_error).max() <= 1e-9
    assert np.abs(run.leg_error - offline.leg_error).max() <= 1e-9
    assert np.abs(run.orientation_error - offline.orientation_error).max() <= 1e-9
    # the loop tracked (not a loop that stood still): the offline run moved the legs
    assert np.abs(ref.q[-1, :, 3] - ref.q[0, :, 3]).max() > 1e-4
    assert np.abs(run.forces[:-1] - offline.forces[:-1]).max() <= 1e-6
    counts = loop.counts
    assert counts['steps'] == counts['commands'] == '40', counts
    assert counts['stale'] == counts['refused.wrong_length'] == counts['refused.non_finite'] \
        == '0'


def test_the_controller_runs_the_offline_loops_law():
    """One implementation of the PD law: the controller node's is simulate's."""
    assert sim_controller.leg_command is leg_control.leg_command is simulate.leg_command
    gains = (2.0, 0.5)
    force = leg_control.leg_command(gains, np.ones(6), np.zeros(6), np.zeros(6), np.ones(6),
                                    np.full(6, 3.0))
    assert np.allclose(force, 2.0 - 0.5 + 3.0)
    assert np.allclose(leg_control.leg_command(gains, np.ones(6), np.zeros(6), np.zeros(6),
                                               np.ones(6), np.full(6, 3.0), False), 3.0)


# ----- the sim node's inputs ---------------------------------------------------------------------
def test_bad_commands_are_refused_counted_and_the_force_stays(context):
    model = default_model()
    state = simulate.paper_setpoints(3, 1000.0)
    pose = [*state.position[0], *matrix_to_quaternion(state.rotation[0])]
    node = sim_node(context, '/bad', start_pose=pose)
    probe = Controller(context, '/bad')
    spun = Spun(context, node, probe.node)
    try:
        rh.wait_until(lambda: probe.poses and probe.states, 'the first state')
        # the state published: the twin assembled at the start pose, the node's names
        msg = probe.states[0]
        assert tuple(msg.name) == contract.JOINT_STATE_NAMES
        q = InverseDynamics(model).solve(state.position[0], state.rotation[0], np.zeros(6),
                                         np.zeros(6)).motion.q
        assert np.abs(np.array(msg.position) - q.ravel()).max() <= 1e-12
        assert np.abs(np.array(msg.velocity)).max() <= 1e-12 and not np.any(msg.effort)
        p = probe.poses[0].pose
        assert probe.poses[0].header.frame_id == contract.BASE_FRAME
        assert np.abs(np.array([p.position.x, p.position.y, p.position.z])
                      - state.position[0]).max() <= 1e-12
        rotation = quaternion_to_matrix([p.orientation.x, p.orientation.y, p.orientation.z,
                                         p.orientation.w])
        assert np.abs(rotation - state.rotation[0]).max() <= 1e-12
        good = np.arange(1.0, 7.0) * 3
        probe.send(good)                                # steps once: period 1 published
        rh.wait_until(lambda: len(probe.states) >= 2, 'the state after the first command')
        assert np.array_equal(efforts(probe.states[1]), good)
        assert probe.states[1].header.stamp.nanosec == 1_000_000
        for bad in ([1.0] * 5, [1.0] * 7, [1.0, 2, 3, 4, 5, float('nan')],
                    [1.0, 2, 3, float('inf'), 5, 6]):
            probe.send(bad)
        rh.wait_until(lambda: sum(node.counters()[f'refused.{r}']
                                  for r in contract.COMMAND_REASONS) == 4, 'four refusals')
        counts = node.counters()
        assert counts['refused.wrong_length'] == 2 and counts['refused.non_finite'] == 2
        assert counts['commands'] == 1 and counts['steps'] == 1     # refused: no step
        assert np.array_equal(node.held_force, good)                # the force stays
        assert {m.header.stamp.nanosec for m in probe.states} == {0, 1_000_000}
    finally:
        spun.close()


def test_a_stale_command_is_zero_force_and_counted(context):
    """Real time: one command (it starts the clock), then none: zero force after the timeout."""
    node = sim_node(context, '/stale', mode='real_time', rate=200.0, command_timeout=0.05,
                    duration=0.5)
    probe = Controller(context, '/stale')
    spun = Spun(context, node, probe.node)
    try:
        rh.wait_until(lambda: probe.states, 'period 0 (waiting for the first command)')
        assert node.counters()['steps'] == 0
        push = np.full(6, 5.0)
        probe.send(push)
        rh.wait_until(lambda: any(np.array_equal(efforts(m), push) for m in probe.states),
                      'the command applied')
        rh.wait_until(lambda: node.counters()['period'] >= 100, 'the end (0.5 s)')
        counts = node.counters()
        assert counts['commands'] == 1 and counts['steps'] == 100
        # at 200 Hz, 50 ms of timeout: about 10 periods pushed, the rest stale (a slow
        # machine starts periods late: fewer pushed)
        assert 0 < counts['stale'] < 100 and counts['stale'] + counts['held'] == 99
        applied = [efforts(m) for m in probe.states]
        first = next(i for i, f in enumerate(applied) if np.array_equal(f, push))
        assert not np.any(applied[-1])                  # stale: zero force
        assert any(not np.any(f) for f in applied[first:])
    finally:
        spun.close()


def test_a_model_mujoco_cannot_take_exits_2(tmp_path):
    data = default_model_dict()
    data['links']['L3']['inertia'] = [8.8e-4, 8.8e-4, 0.0]      # a slender part: the core's ok
    path = tmp_path / 'slender.yaml'
    path.write_text(yaml.safe_dump(data), encoding='utf-8')
    script = installed.find_script(contract.SIM_NODE_NAME)
    argv = [script] if script else [sys.executable, '-m', 'rrrp_dynamics.sim_node']
    done = subprocess.run([*argv, '--ros-args', '-p', f'model_file:={path}'],
                          capture_output=True, text=True, timeout=120,
                          env=rh.subprocess_env(DOMAIN_ID))
    assert done.returncode == 2, done.stderr
    line = done.stderr.strip().splitlines()[-1]
    assert line.startswith(f'{contract.SIM_NODE_NAME}: error: ') and 'slender.yaml' in line
    assert 'leg1_L3' in line and 'Traceback' not in done.stderr
    done = subprocess.run([*argv, '--ros-args', '-p', 'mode:=fast'], capture_output=True,
                          text=True, timeout=120, env=rh.subprocess_env(DOMAIN_ID))
    assert done.returncode == 2 and 'parameter mode' in done.stderr, done.stderr


# ----- what the package installs -----------------------------------------------------------------
def _named_files(path: Path) -> list:
    """Return the share files a launch file names: PathJoinSubstitution([share, a, b])."""
    named = []
    for node in ast.walk(ast.parse(path.read_text(encoding='utf-8'))):
        if (isinstance(node, ast.Call) and getattr(node.func, 'id', '') ==
                'PathJoinSubstitution' and isinstance(node.args[0], ast.List)):
            parts = node.args[0].elts[1:]
            if all(isinstance(p, ast.Constant) for p in parts):
                named.append(Path(*[p.value for p in parts]))
    return named


def test_the_launch_files_parse_and_name_files_that_exist():
    setup = (REPO / 'setup.py').read_text(encoding='utf-8')
    package = (REPO / 'package.xml').read_text(encoding='utf-8')
    for dependency in ('robot_state_publisher', 'rviz2', 'rosgraph_msgs'):
        assert f'<exec_depend>{dependency}</exec_depend>' in package
    named = {}
    for name in ('sim.launch.py', 'display.launch.py'):
        path = REPO / 'launch' / name
        compile(path.read_text(encoding='utf-8'), name, 'exec')
        named[name] = _named_files(path)
        for relative in named[name]:
            if relative.parts[0] != 'launch':
                assert (REPO / relative).is_file(), (name, relative)
                assert f"glob('{relative.parts[0]}/*{relative.suffix}')" in setup, relative
    assert Path('rviz/hexapod.rviz') in named['display.launch.py']
    rviz = yaml.safe_load((REPO / 'rviz' / 'hexapod.rviz').read_text(encoding='utf-8'))
    manager = rviz['Visualization Manager']
    assert manager['Global Options']['Fixed Frame'] == contract.BASE_FRAME
    topics = {d.get('Topic', {}).get('Value') for d in manager['Displays']}
    assert contract.PLATFORM_POSE.name in topics
    for node, (_, script) in sim_run.LOOP_NODES.items():
        assert f"'{script} = rrrp_dynamics." in setup, script
    try:
        import launch_ros  # noqa: F401
    except ImportError:
        if os.environ.get('RRRP_REQUIRE_ROS_TOOLS') == '1':
            pytest.fail('no launch_ros, and RRRP_REQUIRE_ROS_TOOLS=1 (the ROS run needs it)')
        pytest.skip('no launch_ros here (not a ROS machine): the descriptions are not made')
    from launch import LaunchContext
    spec = importlib.util.spec_from_file_location('sim_launch', REPO / 'launch' /
                                                  'sim.launch.py')
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    description = module.generate_launch_description()
    context = LaunchContext()
    for entity in description.entities:
        if hasattr(entity, 'default_value'):
            context.launch_configurations[entity.name] = entity.default_value[0].text
    nodes = module._nodes(context)
    assert sorted(n.node_executable for n in nodes) == sorted(
        script for _, script in sim_run.LOOP_NODES.values())
