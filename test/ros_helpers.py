"""
Plumbing shared by the tests of the ROS node: real rclpy, no mocks.

Plumbing shared by the tests of the ROS node (test_node, test_fuzz_node, test_robust_*):
real rclpy, no mocks.

Every test module that talks ROS uses its own domain id and keeps DDS on this machine
(ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST); ``ros_context`` gives it an rclpy Context of its
own for that domain.  Nothing here sleeps for a fixed time to make a test pass: waits are
wait-for-condition loops with generous timeouts (a slow, shared machine).  A node started as
a process is waited for in two steps: its own ready line (``wait_ready``, READY_TIMEOUT: a
first start after an install compiles the core kernels), then DDS (TIMEOUT).
"""
from __future__ import annotations

import contextlib
import math
import os
from pathlib import Path
import signal
import subprocess
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray
from domains import module_domain  # noqa: F401  (re-exported for the test modules)
from geometry_msgs.msg import (AccelStamped, PoseStamped, Transform, Twist, TwistStamped,
                               WrenchStamped)
import installed
import rclpy
from rclpy.context import Context
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rrrp_dynamics import live_replay
from rrrp_dynamics.executor import make_executor
from rrrp_dynamics.setpoints import stamp_ns  # noqa: F401  (the package's, re-exported)
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

SEC = 1_000_000_000
TIMEOUT = 60.0                  # s, for any single wait (DDS: discovery, messages, services)
READY_TIMEOUT = live_replay.READY_TIMEOUT   # s, for a started node's ready line (compiles)
NODE_NAME = 'inverse_dynamics_node'


def ros_env(domain_id: int) -> dict:
    return {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST', 'ROS_DOMAIN_ID': str(domain_id)}


def subprocess_env(domain_id: int) -> dict:
    env = dict(os.environ)
    env.update(ros_env(domain_id))
    env['PYTHONUNBUFFERED'] = '1'
    return env


@contextlib.contextmanager
def environment(domain_id: int):
    """Set ``domain_id`` and LOCALHOST discovery in os.environ for the duration (restored)."""
    env = ros_env(domain_id)
    saved = {key: os.environ.get(key) for key in env}
    os.environ.update(env)
    try:
        yield
    finally:
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value


@contextlib.contextmanager
def running_node(domain_id: int, log: Path, *ros_args):
    """
    Run the console script in a subprocess in ``domain_id``; its output goes to ``log``.

    Given when it has logged its ready line (DDS discovery is the test's to wait for);
    stopped with SIGINT at the end; it must exit with 0.
    """
    with open(log, 'wb') as stream:
        process = subprocess.Popen([node_script(), '--ros-args', *ros_args], stdout=stream,
                                   stderr=subprocess.STDOUT, env=subprocess_env(domain_id))
    try:
        wait_ready(process, log)
        yield process
    finally:
        process.send_signal(signal.SIGINT)
        try:
            code = process.wait(timeout=TIMEOUT)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()
            code = 'none: killed'
    assert code == 0, f'the node exited with {code}: {log.read_text()}'


@contextlib.contextmanager
def ros_context(domain_id: int):
    """
    Give an initialised rclpy Context in ``domain_id`` (LOCALHOST).

    An initialised rclpy Context in ``domain_id`` (LOCALHOST), the environment set for
    the duration (and restored).
    """
    with environment(domain_id):
        ctx = Context()
        rclpy.init(context=ctx, domain_id=domain_id,
                   signal_handler_options=SignalHandlerOptions.NO)
        try:
            yield ctx
        finally:
            ctx.try_shutdown()


def wait_until(predicate, what, timeout=TIMEOUT, interval=0.0002):
    """predicate() until truthy (returned); AssertionError naming ``what`` after timeout."""
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f'timed out after {timeout:g} s waiting for {what}')
        time.sleep(interval)


def wait_ready(process, output, timeout=READY_TIMEOUT) -> float:
    """
    Wait until a node started as ``process`` logs its ready line; the seconds waited.

    ``output``: its log file (a path) or the pipe its log goes to (not read from before:
    what follows the ready line stays in it).  AssertionError at once when the node exits
    first (its exit code, the end of its log), or after ``timeout`` (what was waited for).
    """
    try:
        return live_replay.wait_for_ready_line(output, process, timeout)
    except live_replay.NodeStartError as err:
        raise AssertionError(str(err)) from None


def node_script() -> str:
    """Return the installed console script inverse_dynamics_node (installed.script)."""
    return installed.script(NODE_NAME)


def rss_kib(pid: int) -> int:
    """Resident set size of a process (VmRSS, KiB)."""
    for line in Path(f'/proc/{pid}/status').read_text().splitlines():
        if line.startswith('VmRSS:'):
            return int(line.split()[1])
    raise AssertionError(f'no VmRSS for pid {pid}')


class Spinner:
    """
    The node's executor spinning nodes in a daemon thread.

    The executor the node's main() makes (``make_executor``: SetpointExecutor, or rclpy's
    with RRRP_EXECUTOR=rclpy); ``stop()`` reports a callback that raised (which would have
    killed a node's executor).
    """

    def __init__(self, ctx, *nodes):
        self.executor = make_executor(context=ctx)
        for node in nodes:
            self.executor.add_node(node)
        self.error = None
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self):
        try:
            self.executor.spin()
        except ExternalShutdownException:
            pass
        except BaseException as err:   # noqa: BLE001 — reported by stop() / alive()
            self.error = err

    def alive(self) -> bool:
        return self.thread.is_alive() and self.error is None

    def stop(self):
        self.executor.shutdown(timeout_sec=10.0)
        self.thread.join(timeout=10.0)
        assert not self.thread.is_alive(), 'executor thread did not stop'
        assert self.error is None, f'a callback raised: {self.error!r}'


# ----- messages -----------------------------------------------------------------------------
def set_stamp(msg, ns: int):
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(ns), SEC)


def pose_msg(stamp, frame, position, quat):
    msg = PoseStamped()
    set_stamp(msg, stamp)
    msg.header.frame_id = frame
    p, o = msg.pose.position, msg.pose.orientation
    p.x, p.y, p.z = map(float, position)
    o.x, o.y, o.z, o.w = map(float, quat)
    return msg


#: Stamped message type -> (field, its two 3-vectors).
_SIX_FIELDS = {TwistStamped: ('twist', 'linear', 'angular'),
               AccelStamped: ('accel', 'linear', 'angular'),
               WrenchStamped: ('wrench', 'force', 'torque')}


def _six_msg(msg_type, stamp, frame, values):
    """Return a stamped twist/accel/wrench message of six numbers."""
    msg = msg_type()
    set_stamp(msg, stamp)
    msg.header.frame_id = frame
    field, first, second = _SIX_FIELDS[msg_type]
    body = getattr(msg, field)
    lin, ang = getattr(body, first), getattr(body, second)
    lin.x, lin.y, lin.z, ang.x, ang.y, ang.z = map(float, values)
    return msg


def twist_msg(stamp, frame, values):
    return _six_msg(TwistStamped, stamp, frame, values)


def accel_msg(stamp, frame, values):
    return _six_msg(AccelStamped, stamp, frame, values)


def wrench_msg(stamp, frame, values):
    return _six_msg(WrenchStamped, stamp, frame, values)


def setpoint_msg(stamp, frame, points, joint='platform'):
    """
    Return a trajectory_msgs/MultiDOFJointTrajectory (the node's ``setpoint``).

    A trajectory_msgs/MultiDOFJointTrajectory (the node's ``setpoint`` input): points are
    (position, quat, twist or None, accel or None, time_from_start ns) of the platform.
    """
    msg = MultiDOFJointTrajectory()
    set_stamp(msg, stamp)
    msg.header.frame_id = frame
    msg.joint_names = [joint]
    for position, quat, twist, accel, after in points:
        point = MultiDOFJointTrajectoryPoint()
        transform = Transform()
        p, o = transform.translation, transform.rotation
        p.x, p.y, p.z = map(float, position)
        o.x, o.y, o.z, o.w = map(float, quat)
        point.transforms = [transform]
        for values, field in ((twist, 'velocities'), (accel, 'accelerations')):
            if values is not None:
                motion = Twist()
                lin, ang = motion.linear, motion.angular
                lin.x, lin.y, lin.z, ang.x, ang.y, ang.z = map(float, values)
                setattr(point, field, [motion])
        point.time_from_start.sec, point.time_from_start.nanosec = divmod(int(after), SEC)
        msg.points.append(point)
    return msg


INPUT_TOPICS = {'pose': (PoseStamped, 'pose_setpoint'),
                'twist': (TwistStamped, 'twist_setpoint'),
                'accel': (AccelStamped, 'accel_setpoint'),
                'wrench': (WrenchStamped, 'external_wrench')}
JOINT_NUMBERS = (1, 2, 4, 5, 6)


def diagnostics_values(msg, namespace):
    """(level, message, {key: value}) of the node's status in a DiagnosticArray (or None)."""
    prefix = namespace.strip('/') + '/'
    for status in msg.status:
        if status.name.startswith(prefix):
            return status.level, status.message, {kv.key: kv.value for kv in status.values}
    return None


class Probe:
    """
    The test side of a node in ``namespace``.

    The test side of a node in ``namespace``: publishers for its four inputs, recorders of
    its outputs (optionally the 30 joint-wrench topics) and of its /diagnostics reports.

    ``outputs`` / ``diagnostics`` may be disabled (e.g. for a flood publisher, which must not
    spend its time receiving).  Recorded lists only grow; ``changed`` is notified on every
    message, so waits need no polling interval.
    """

    def __init__(self, ctx, namespace, name='probe', outputs=True, joint_wrenches=False,
                 diagnostics=True, depth=100):
        self.namespace = namespace
        self.node = Node(name, namespace=namespace.rstrip('/') + '_' + name, context=ctx)
        qos = QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE)
        self.pubs = {key: self.node.create_publisher(kind, f'{namespace}/{topic}', qos)
                     for key, (kind, topic) in INPUT_TOPICS.items()}
        self.changed = threading.Condition()
        self.forces, self.efforts, self.states, self.diagnostics = [], [], [], []
        self.wrenches = {}
        self.subs = []
        if outputs:
            self.subs += [
                self.node.create_subscription(Float64MultiArray, f'{namespace}/actuator_forces',
                                              self._recorder(self.forces), qos),
                self.node.create_subscription(JointState, f'{namespace}/actuator_efforts',
                                              self._recorder(self.efforts), qos),
                self.node.create_subscription(JointState, f'{namespace}/joint_states',
                                              self._recorder(self.states), qos)]
        if joint_wrenches:
            for j in range(1, 7):
                for i in JOINT_NUMBERS:
                    store = self.wrenches[j, i] = []
                    self.subs.append(self.node.create_subscription(
                        WrenchStamped, f'{namespace}/joint_wrenches/leg{j}/joint{i}',
                        self._recorder(store), qos))
        if diagnostics:
            self.subs.append(self.node.create_subscription(DiagnosticArray, '/diagnostics',
                                                           self._on_diagnostics, qos))
        self.spinner = Spinner(ctx, self.node)

    def _recorder(self, store):
        def record(msg):
            with self.changed:
                store.append(msg)
                self.changed.notify_all()
        return record

    def _on_diagnostics(self, msg):
        report = diagnostics_values(msg, self.namespace)
        if report is not None:
            with self.changed:
                self.diagnostics.append(report)
                self.changed.notify_all()

    def wait(self, predicate, what, timeout=TIMEOUT):
        """Wait (notified by every message received) until predicate() is truthy."""
        deadline = time.monotonic() + timeout
        with self.changed:
            while True:
                value = predicate()
                if value:
                    return value
                left = deadline - time.monotonic()
                if left <= 0:
                    raise AssertionError(f'timed out after {timeout:g} s waiting for {what}')
                self.changed.wait(min(left, 0.5))

    def connected(self, outputs=True):
        return (all(p.get_subscription_count() > 0 for p in self.pubs.values())
                and (not outputs or all(s.get_publisher_count() > 0 for s in self.subs)))

    def wait_connected(self, timeout=TIMEOUT, alive=None, outputs=True):
        wait_until(lambda: (alive is not None and not alive()) or self.connected(outputs),
                   f'the node in {self.namespace} to be connected', timeout, interval=0.01)

    def publish(self, key, msg):
        self.pubs[key].publish(msg)

    def wait_diagnostics(self, predicate, what, timeout=TIMEOUT):
        """Return the newest report (level, message, values) that satisfies predicate."""
        def find():
            for report in reversed(self.diagnostics[-5:]):
                if predicate(*report):
                    return report
            return None
        return self.wait(find, what, timeout)

    def close(self):
        self.spinner.stop()
        self.node.destroy_node()


def numeric_values_are_finite(values: dict) -> list:
    """Keys of diagnostics values that parse as numbers but are not finite."""
    bad = []
    for key, text in values.items():
        try:
            number = float(text)
        except ValueError:
            continue
        if not math.isfinite(number):
            bad.append(key)
    return bad
