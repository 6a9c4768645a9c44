"""
The installed package driven with the real ROS 2 tools, as a ROS user does it (issue #13).

``ros2 run rrrp_dynamics inverse_dynamics_node``, ``ros2 param get/set`` (a refused value
with its reason), ``ros2 topic pub`` of a home setpoint (twist, accel and pose, at 10 Hz) and
``ros2 topic echo --once`` of ``actuator_efforts`` (+16.99994 N), ``ros2 launch`` with a
``model_file`` inside the params file (that model's forces, not the paper's), and a clean exit
on one Ctrl-C and on two (SIGINT to the process group, as a terminal sends it).

Needs ``ros2`` on PATH and the package in the ament index (``colcon build`` and
``source install/setup.bash``; here ``make ros-test``).  Without them the tests skip, saying
why; with RRRP_REQUIRE_ROS_TOOLS=1 (set by .ci/run) they fail instead.
"""
from __future__ import annotations

import os
from pathlib import Path
import shutil
import signal
import subprocess
import time

import pytest

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
rclpy = pytest.importorskip('rclpy')

from rclpy.node import Node  # noqa: E402
import ros_helpers as rh  # noqa: E402
from rrrp_dynamics.dynamics import InverseDynamics  # noqa: E402
from rrrp_dynamics.model import default_model_dict, load_model  # noqa: E402
import yaml  # noqa: E402

DOMAIN_ID = rh.module_domain(53)
HOME_FORCE = 16.99994
TIMEOUT = 60.0
REQUIRED = os.environ.get('RRRP_REQUIRE_ROS_TOOLS') == '1'


def _unavailable(reason):
    if REQUIRED:
        pytest.fail(f'{reason} (and RRRP_REQUIRE_ROS_TOOLS=1)')
    pytest.skip(reason)


@pytest.fixture(scope='module', autouse=True)
def ros_tools():
    """Skip (or fail, in CI) unless ros2 and the installed package are there."""
    if shutil.which('ros2') is None:
        _unavailable('no ros2 on PATH: the ROS 2 CLI is not installed (make ros-test)')
    done = _ros2('pkg', 'executables', 'rrrp_dynamics', check=False)
    if 'inverse_dynamics_node' not in done.stdout:
        _unavailable('ros2 does not know rrrp_dynamics: colcon build it and source '
                     f'install/setup.bash ({done.stdout.strip() or done.stderr.strip()})')


@pytest.fixture(scope='module')
def graph():
    """Make a node of the test's own, to wait for subscriptions to match."""
    with rh.ros_context(DOMAIN_ID) as ctx:
        node = Node('ros_tools_test', context=ctx)
        yield node
        node.destroy_node()


def _env():
    return rh.subprocess_env(DOMAIN_ID)


def _ros2(*args, check=True, timeout=TIMEOUT):
    done = subprocess.run(['ros2', *args], capture_output=True, text=True, env=_env(),
                          timeout=timeout)
    if check:
        assert done.returncode == 0, (args, done.stdout, done.stderr)
    return done


def _ros2_param(*args):
    """
    Run ``ros2 param VERB --no-daemon ...``, retried until it finds the node.

    ros2 param VERB --no-daemon ...: retried while its own node has not discovered the
    target yet (``Node not found`` after its spin time, on a loaded machine).
    """
    deadline = time.monotonic() + TIMEOUT
    while True:
        done = _ros2('param', args[0], '--no-daemon', '--spin-time', '1', *args[1:], check=False)
        if 'Node not found' not in done.stderr or time.monotonic() > deadline:
            assert done.returncode == 0, (args, done.stdout, done.stderr)
            return done


class Background:
    """A command in its own process group (Ctrl-C is SIGINT to the group), output to a file."""

    def __init__(self, args, log: Path):
        self.log = log
        with open(log, 'wb') as stream:
            self.proc = subprocess.Popen(args, stdout=stream, stderr=subprocess.STDOUT,
                                         env=_env(), start_new_session=True)

    def output(self) -> str:
        return self.log.read_text(errors='replace')

    def wait_for(self, needle, what):
        rh.wait_until(lambda: needle in self.output() or self.proc.poll() is not None, what,
                      timeout=rh.READY_TIMEOUT, interval=0.05)
        assert needle in self.output(), self.output()

    def ctrl_c(self, times=1, gap=0.005):
        for k in range(times):
            if k:
                time.sleep(gap)
            if self.proc.poll() is None:
                os.killpg(self.proc.pid, signal.SIGINT)
        try:
            return self.proc.wait(timeout=TIMEOUT)
        except subprocess.TimeoutExpired:
            os.killpg(self.proc.pid, signal.SIGKILL)
            raise AssertionError(f'did not stop on Ctrl-C: {self.output()}')

    def kill(self):
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait()


def _home_setpoint(graph, namespace, stamp_sec):
    """
    Publish a home setpoint's three messages at 10 Hz with ros2 topic pub; the efforts echoed.

    Not ``--once``: its one sample is lost when the node has not yet discovered the
    publisher by the time it is sent (``-w`` waits for the publisher's side of the match
    only) and the process ends 0.1 s later, before DDS can send it again.  Publishing the
    same setpoint until the answer is echoed cannot be lost that way; a pose that comes
    before its twist is rejected (``missing_motion``), never answered, and every answer is
    the same home setpoint's.
    """
    topic = f'{namespace}/actuator_efforts'
    echo = subprocess.Popen(['ros2', 'topic', 'echo', '--once', topic,
                             'sensor_msgs/msg/JointState'], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=_env())
    header = f'header: {{stamp: {{sec: {stamp_sec}}}, frame_id: base}}'
    zero = '{x: 0.0, y: 0.0, z: 0.0}'
    messages = (
        ('twist_setpoint', 'geometry_msgs/msg/TwistStamped',
         f'{{{header}, twist: {{linear: {zero}, angular: {zero}}}}}'),
        ('accel_setpoint', 'geometry_msgs/msg/AccelStamped',
         f'{{{header}, accel: {{linear: {zero}, angular: {zero}}}}}'),
        ('pose_setpoint', 'geometry_msgs/msg/PoseStamped',
         f'{{{header}, pose: {{position: {{x: 0.0, y: 0.0, z: 0.295}}, '
         'orientation: {x: 0.0, y: 0.0, z: 0.0, w: 1.0}}}'))
    publishers = []
    try:
        rh.wait_until(lambda: graph.count_subscribers(topic) >= 1 or echo.poll() is not None,
                      'ros2 topic echo to subscribe', timeout=TIMEOUT, interval=0.05)
        for topic_name, kind, body in messages:
            publishers.append(subprocess.Popen(
                ['ros2', 'topic', 'pub', '-r', '10', f'{namespace}/{topic_name}', kind, body],
                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=_env()))
        out, err = echo.communicate(timeout=TIMEOUT)
    finally:
        for proc in [echo, *publishers]:
            if proc.poll() is None:
                proc.kill()
            proc.communicate()
    assert echo.returncode == 0, (out, err)
    message = yaml.safe_load(out.split('\n---')[0])
    assert message['header']['stamp']['sec'] == stamp_sec, message
    assert message['name'] == [f'leg{j}_actuator' for j in range(1, 7)], message
    return message['effort']


def _clean_exit(code, output):
    assert code == 0, output
    for bad in ('Traceback', 'KeyboardInterrupt', 'process has died'):
        assert bad not in output, (bad, output)


def test_ros2_run_param_and_topic(graph, tmp_path):
    node = Background(['ros2', 'run', 'rrrp_dynamics', 'inverse_dynamics_node',
                       '--ros-args', '-r', '__ns:=/rt_run'], tmp_path / 'run.log')
    try:
        node.wait_for('ready', 'the node to start')
        name = '/rt_run/inverse_dynamics_node'
        rh.wait_until(lambda: ('inverse_dynamics_node', '/rt_run')
                      in graph.get_node_names_and_namespaces(), 'the node in the graph',
                      timeout=TIMEOUT, interval=0.05)
        assert 'Double value is: 0.1' in _ros2_param('get', name, 'input_timeout').stdout
        refused = _ros2_param('set', name, 'input_timeout', '0.0')
        assert refused.stderr.strip() == ('Setting parameter failed: parameter input_timeout: '
                                          'must be > 0 s, got 0.0'), refused
        read_only = _ros2_param('set', name, 'solver', 'direct')
        assert 'Setting parameter failed' in read_only.stderr, read_only
        assert 'read-only' in read_only.stderr, read_only
        applied = _ros2_param('set', name, 'input_timeout', '0.5')
        assert 'Set parameter successful' in applied.stdout, applied
        assert 'Double value is: 0.5' in _ros2_param('get', name, 'input_timeout').stdout
        efforts = _home_setpoint(graph, '/rt_run', 7)
        assert all(abs(f - HOME_FORCE) <= 1e-5 for f in efforts), efforts
        code = node.ctrl_c(times=1)
    finally:
        node.kill()
    _clean_exit(code, node.output())


def _heavy_platform_model(tmp_path):
    data = default_model_dict()
    data['links']['MP']['mass'] = 2.0 * data['links']['MP']['mass']     # the moving platform
    path = tmp_path / 'heavy_platform.yaml'
    path.write_text(yaml.safe_dump(data))
    return path


def test_ros2_launch_uses_the_model_file_of_the_params_file(graph, tmp_path):
    model = _heavy_platform_model(tmp_path)
    expected = InverseDynamics(load_model(str(model))).solve(
        [0.0, 0.0, 0.295], [0.0, 0.0, 0.0, 1.0], [0.0] * 6, [0.0] * 6).actuator_forces
    assert min(abs(f - HOME_FORCE) for f in expected) > 1.0       # not the paper's forces
    params = tmp_path / 'params.yaml'
    params.write_text('/**/inverse_dynamics_node:\n  ros__parameters:\n'
                      f'    model_file: {model}\n    missing_motion: reject\n')
    launch = Background(['ros2', 'launch', 'rrrp_dynamics', 'inverse_dynamics.launch.py',
                         'namespace:=hexapod', f'params_file:={params}'],
                        tmp_path / 'launch.log')
    try:
        launch.wait_for('ready', 'the launched node to start')
        assert f'model {model}' in launch.output(), launch.output()
        efforts = _home_setpoint(graph, '/hexapod', 9)
        assert max(abs(f - e) for f, e in zip(efforts, expected)) <= 1e-6, (efforts, expected)
        code = launch.ctrl_c(times=2)                 # a second Ctrl-C during the shutdown
    finally:
        launch.kill()
    _clean_exit(code, launch.output())


def test_ros2_launch_defaults_and_one_ctrl_c(tmp_path):
    launch = Background(['ros2', 'launch', 'rrrp_dynamics', 'inverse_dynamics.launch.py',
                         'namespace:=rt_default'], tmp_path / 'launch.log')
    try:
        launch.wait_for('ready: model <default model>', 'the launched node to start')
        code = launch.ctrl_c(times=1)
    finally:
        launch.kill()
    _clean_exit(code, launch.output())
