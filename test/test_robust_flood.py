"""
Flood the node for 30 s (issue 6).

A 30 s flood of the node (issue 6): the installed ``inverse_dynamics_node`` in a
subprocess (the shipped parameter and model files, joint wrenches on), one publisher thread
here publishing setpoints — good and malformed — as fast as it can.

Asserts: the node stays alive; its memory stays bounded (VmRSS before, every 0.5 s during
and after: bounded growth, and no growth in proportion to the messages); everything it
published during the flood is finite and within the force bound, its stamps never go back;
its counters add up; afterwards it answers a good setpoint normally and stops cleanly.
The counts are printed (pytest -s) and written to /tmp/rrrp_robustness/flood.json.
DDS domain 46, LOCALHOST.
"""
from __future__ import annotations

import json
import math
import os
from pathlib import Path
import signal
import subprocess
import threading
import time

import numpy as np
import pytest

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
rclpy = pytest.importorskip('rclpy')

from fuzz_setpoints import NEVER_REASONS, SEC, SetpointStream  # noqa: E402, I100 (after the skip)
from rclpy.node import Node  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
import ros_helpers as rh  # noqa: E402
from rrrp_dynamics.dynamics import InverseDynamics  # noqa: E402
from rrrp_dynamics.model import load_model  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402

DOMAIN_ID = rh.module_domain(46)
REPO = Path(__file__).resolve().parents[1]
NODE_CONFIG = REPO / 'config' / 'inverse_dynamics_node.yaml'
MODEL_FILE = REPO / 'config' / 'paper_6rrrprr.yaml'
FLOOD_S = 30.0
WARMUP_S = 3.0
MIB = 1024
#: Bounds on the node's resident memory (KiB): total growth over the flood, and growth over
#: its last two thirds (a leak of even 20 bytes per message received would exceed it).
MAX_GROWTH_KIB = 50 * MIB
MAX_LATE_GROWTH_KIB = 12 * MIB

pytestmark = pytest.mark.filterwarnings('ignore::RuntimeWarning')


@pytest.fixture(scope='module')
def context():
    with rh.ros_context(DOMAIN_ID) as ctx:
        yield ctx


class OutputWatch:
    """Counts the node's outputs without keeping them, and checks each one."""

    def __init__(self, node, namespace, bound):
        qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        self.bound = bound
        self.lock = threading.Lock()
        self.efforts = self.forces = 0
        self.problems = []
        self.last_stamp = None
        self.kept = []                   # efforts kept once keep is set (after the flood)
        self.keep = False
        self.subs = [node.create_subscription(JointState, f'{namespace}/actuator_efforts',
                                              self._on_efforts, qos),
                     node.create_subscription(Float64MultiArray, f'{namespace}/actuator_forces',
                                              self._on_forces, qos)]

    def _check(self, values, what):
        if not all(math.isfinite(v) for v in values):
            self.problems.append(f'non-finite {what}: {list(values)}')
        elif any(abs(v) > self.bound for v in values[-6:]):
            self.problems.append(f'{what} beyond ±{self.bound} N: {list(values)}')

    def _on_efforts(self, msg):
        stamp = rh.stamp_ns(msg.header.stamp)
        with self.lock:
            self.efforts += 1
            self._check([*msg.position, *msg.velocity, *msg.effort], 'efforts')
            if self.last_stamp is not None and stamp < self.last_stamp:
                self.problems.append(f'stamp went back: {stamp} < {self.last_stamp}')
            self.last_stamp = stamp
            if self.keep:
                self.kept.append(msg)

    def _on_forces(self, msg):
        with self.lock:
            self.forces += 1
            self._check(list(msg.data), 'actuator_forces')


class Flooder:
    """
    Publish pre-built messages as fast as possible from one thread.

    One thread publishing pre-built messages as fast as it can, restamped in order
    (1 µs apart, so that stamps never go back): twist, accel, sometimes a wrench, pose.
    """

    def __init__(self, ctx, namespace, start_stamp):
        self.node = Node('flooder', namespace=namespace.rstrip('/') + '_flooder', context=ctx)
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.pubs = {key: self.node.create_publisher(kind, f'{namespace}/{topic}', qos)
                     for key, (kind, topic) in rh.INPUT_TOPICS.items()}
        stream = SetpointStream(seed=99, model=load_model(MODEL_FILE), long_stroke=False)
        build = {'twist': rh.twist_msg, 'accel': rh.accel_msg, 'wrench': rh.wrench_msg}
        self.cycle = []
        for sp in stream.take(400):
            msgs = [(name, build[name](0, frame, values))
                    for name, values, _, frame in sp.inputs()]
            msgs.append(('pose', rh.pose_msg(0, sp.pose_frame, sp.position, sp.quat)))
            self.cycle.append(msgs)
        self.stamp = start_stamp
        self.sent = dict.fromkeys(self.pubs, 0)
        self.stop_event = threading.Event()
        self.thread = None

    def wait_matched(self):
        rh.wait_until(lambda: all(p.get_subscription_count() > 0 for p in self.pubs.values()),
                      'the node to match the flood publishers', interval=0.01)

    def _run(self, seconds):
        deadline = time.monotonic() + seconds
        pubs, sent, cycle = self.pubs, self.sent, self.cycle
        k = 0
        while not self.stop_event.is_set():
            for name, msg in cycle[k % len(cycle)]:
                self.stamp += 1000
                sec, nanosec = divmod(self.stamp, SEC)
                msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
                pubs[name].publish(msg)
                sent[name] += 1
            k += 1
            if k % 64 == 0 and time.monotonic() > deadline:
                break

    def flood(self, seconds):
        self.stop_event.clear()
        self.thread = threading.Thread(target=self._run, args=(seconds,), daemon=True)
        self.thread.start()

    def join(self):
        self.thread.join(timeout=FLOOD_S + 60)
        assert not self.thread.is_alive()

    def close(self):
        self.stop_event.set()
        if self.thread is not None:
            self.thread.join(timeout=30)
        self.node.destroy_node()


def cpu_seconds(pid):
    """User + system CPU time of a process (s)."""
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


class RssSampler:
    """Samples the RSS of a process every `period` seconds in a thread."""

    def __init__(self, pid, period=0.5):
        self.pid, self.period = pid, period
        self.samples = []                 # (t, KiB)
        self.stop_event = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.t0 = time.monotonic()
        self.thread.start()

    def _run(self):
        while not self.stop_event.is_set():
            try:
                self.samples.append((time.monotonic() - self.t0, rh.rss_kib(self.pid)))
            except (OSError, AssertionError):
                return
            self.stop_event.wait(self.period)

    def stop(self):
        self.stop_event.set()
        self.thread.join(timeout=10)
        return self.samples


def _diag(probe, predicate, what):
    return probe.wait_diagnostics(lambda lv, msg, vals: predicate(vals), what)


def _idle(probe, timeout=rh.TIMEOUT):
    """
    Wait until the node is idle; return the last report's values.

    Wait until two consecutive reports agree on every received.* count and every pose
    received has been decided; returns the last report's values.
    """
    deadline = time.monotonic() + timeout
    keys = ('received.pose', 'received.twist', 'received.accel', 'received.wrench')
    while True:
        count = len(probe.diagnostics)
        probe.wait(lambda: len(probe.diagnostics) >= count + 2, 'two more reports')
        a, b = probe.diagnostics[-2][2], probe.diagnostics[-1][2]
        if (all(a[k] == b[k] for k in keys)
                and int(b['computed']) + int(b['rejected']) == int(b['received.pose'])):
            return b
        assert time.monotonic() < deadline, 'the node did not become idle'


def _good_setpoint(probe, watch, stamp):
    """Send a home setpoint (twist and accel first, then the pose); return its efforts."""
    zero = (0.0,) * 6
    with watch.lock:
        watch.keep = True
        watch.kept.clear()
    deadline = time.monotonic() + rh.TIMEOUT
    while True:
        probe.publish('twist', rh.twist_msg(stamp, 'base', zero))
        probe.publish('accel', rh.accel_msg(stamp, 'base', zero))
        time.sleep(0.2)         # let both arrive before the pose (one re-send if not)
        probe.publish('pose', rh.pose_msg(stamp, 'base', (0.0, 0.0, 0.295), (0, 0, 0, 1.0)))
        try:
            rh.wait_until(lambda: any(rh.stamp_ns(m.header.stamp) == stamp
                                      for m in watch.kept), 'the answer', timeout=5.0)
            break
        except AssertionError:
            assert time.monotonic() < deadline, 'the node did not answer a good setpoint'
            stamp += 1
    return next(m for m in watch.kept if rh.stamp_ns(m.header.stamp) == stamp)


def test_flood_30_s_memory_bounded_and_the_node_answers_afterwards(context, tmp_path):
    namespace = f'/flood{os.getpid()}'
    log = tmp_path / 'node.log'
    with open(log, 'w') as stream:
        proc = subprocess.Popen(
            [rh.node_script(), '--ros-args', '-r', f'__ns:={namespace}', '--params-file',
             str(NODE_CONFIG), '-p', f'model_file:={MODEL_FILE}', '-p',
             'diagnostics_period:=0.5'],
            stdout=stream, stderr=subprocess.STDOUT, env=rh.subprocess_env(DOMAIN_ID))
    probe = flooder = sampler = None
    try:
        rh.wait_ready(proc, log)
        probe = rh.Probe(context, namespace, outputs=False, diagnostics=True)
        watch = OutputWatch(probe.node, namespace, load_model(MODEL_FILE).max_actuator_force)
        flooder = Flooder(context, namespace, start_stamp=10_000 * SEC)
        rh.wait_until(lambda: proc.poll() is not None or (
            probe.connected(outputs=False) and all(s.get_publisher_count() for s in watch.subs)
            and probe.subs[0].get_publisher_count()), 'the node to start', interval=0.05)
        assert proc.poll() is None, log.read_text()
        flooder.wait_matched()
        expected = InverseDynamics(load_model(MODEL_FILE)).solve(
            np.array([0.0, 0.0, 0.295]), np.array([0, 0, 0, 1.0]), np.zeros(6),
            np.zeros(6)).actuator_forces
        first = _good_setpoint(probe, watch, 5_000 * SEC)
        np.testing.assert_allclose(first.effort, expected, atol=1e-6)

        # Warm-up (lazy allocations, DDS buffers), then the baseline.
        flooder.flood(WARMUP_S)
        flooder.join()
        received_before = _idle(probe)
        rss_before = rh.rss_kib(proc.pid)
        sent_before = dict(flooder.sent)

        sampler = RssSampler(proc.pid)
        cpu_before = cpu_seconds(proc.pid)
        started = time.monotonic()
        flooder.flood(FLOOD_S)
        flooder.join()
        flood_time = time.monotonic() - started
        node_cpu = cpu_seconds(proc.pid) - cpu_before
        assert proc.poll() is None, 'the node died during the flood:\n' + log.read_text()[-3000:]
        report = _idle(probe)
        samples = sampler.stop()
        rss_after = rh.rss_kib(proc.pid)

        # It answers normally afterwards.
        stamp = flooder.stamp + 10 * SEC
        after = _good_setpoint(probe, watch, stamp)
        np.testing.assert_allclose(after.effort, expected, atol=1e-6)
        assert proc.poll() is None
    finally:
        for part in (sampler, flooder, probe):
            if part is not None:
                part.stop() if part is sampler else part.close()
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout=rh.TIMEOUT)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
    output = log.read_text()
    assert proc.returncode == 0, output[-3000:]
    assert 'Traceback' not in output, output[-3000:]

    sent = {k: flooder.sent[k] - sent_before[k] for k in flooder.sent}
    received = {k: int(report[f'received.{k}']) - int(received_before[f'received.{k}'])
                for k in sent}
    rejected = {k[len('rejected.'):]: int(v) - int(received_before[k])
                for k, v in report.items() if k.startswith('rejected.') and k != 'rejected'}
    computed = int(report['computed']) - int(received_before['computed'])
    assert sum(int(v) for k, v in report.items() if k.startswith('rejected.')) \
        == int(report['rejected'])
    for reason in NEVER_REASONS:
        assert report[f'rejected.{reason}'] == '0', report['last_error']
    assert watch.problems == [], watch.problems[:5]
    peak = max(kib for _, kib in samples)
    third = [kib for t, kib in samples if t >= flood_time / 3]
    late_growth = third[-1] - third[0] if third else 0
    summary = {
        'flood_s': round(flood_time, 1),
        'sent': sum(sent.values()), 'sent_by_topic': sent,
        'publish_rate_per_s': round(sum(sent.values()) / flood_time),
        'received_by_node': received,
        'computed': computed, 'rejected': sum(rejected.values()),
        'rejected_by_reason': {k: v for k, v in sorted(rejected.items()) if v},
        'node_cpu_s_during_flood': round(node_cpu, 1),
        'outputs_seen': {'actuator_efforts': watch.efforts, 'actuator_forces': watch.forces},
        'rss_kib': {'before': rss_before, 'peak': peak, 'after': rss_after,
                    'growth': rss_after - rss_before, 'late_growth': late_growth},
        'crashes': 0,
    }
    Path('/tmp/rrrp_robustness').mkdir(exist_ok=True)
    Path('/tmp/rrrp_robustness/flood.json').write_text(json.dumps(summary, indent=1))
    print(f'\n[flood] {json.dumps(summary)}')
    assert computed > 0 and summary['rejected'] > 0
    assert rss_after - rss_before < MAX_GROWTH_KIB, summary['rss_kib']
    assert peak - rss_before < 2 * MAX_GROWTH_KIB, summary['rss_kib']
    assert late_growth < MAX_LATE_GROWTH_KIB, summary['rss_kib']
