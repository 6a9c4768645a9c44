"""
Live replay: send a bag's inputs to a running node and record its outputs (rclpy).

The only rclpy user among the tools; rclpy and the ROS message packages are imported when a
replay starts (``LiveLink``), so importing this module needs no ROS.  The bag's raw inputs
are sent as they are (their stamps and point counts read by ``replay.decode``, the node's
decoder) and the node's outputs recorded as they come off the wire.  Imports ``contract``,
``rosbag_io``, ``replay`` (``ReplaySummary``, ``decode``) and ``readiness`` (whose wait for
a started node's ready line it re-exports for the demo, tests and benches).
"""
from __future__ import annotations

from collections import Counter, defaultdict, deque
import os
from pathlib import Path
import sys
import threading
import time

import numpy as np

from .cdr import CdrError
from .contract import DIAGNOSTICS
from .readiness import (exit_status, last_lines, NodeStartError,  # noqa: F401 — re-exported
                        quote_tail, READY_MARK, READY_TIMEOUT, TAIL_LINES, wait_for_ready_line)
from .replay import decode, ReplaySummary
from .rosbag_io import (ALL_INPUT_TOPICS, bag_topics, BagError, BagWriter, deserialize,
                        EFFORTS_TOPIC, FORCES_TOPIC, input_groups, MOTOR_CURRENTS_TOPIC,
                        OUTPUT_TOPICS, POSE_TOPIC, recorded_gravity, SETPOINT_TOPICS,
                        stamp_of_header)

#: Output topics a live replay does not record: motor_currents has no header and, unlike
#: actuator_forces (paired with actuator_efforts by value), nothing to pair it with by value
#: (i_m = τ_m/K_t, K_t unknown here); its motor_efforts are recorded.
UNRECORDED = {MOTOR_CURRENTS_TOPIC}
#: After the node's topics are matched, wait until the set of matched topics has not
#: changed for this long (s) before sending (discovery finishes in bursts).
DISCOVERY_SETTLE = 0.5
#: How long (s) to wait for the node's first /diagnostics report (its counters).
DIAGNOSTICS_WAIT = 2.0
DIAGNOSTICS_TOPIC = DIAGNOSTICS.name
#: Lockstep: once the node has handled a pose, its outputs arrive within this (s), or it
#: gave none (a reject; late outputs are still recorded and counted).
OUTPUT_GRACE = 0.5
#: The largest ROS_DOMAIN_ID that DDS maps to valid ports.
MAX_DOMAIN_ID = 232


class LiveLink:
    """
    The replay's own rclpy node: it sends a bag's inputs and receives the node's outputs.

    An rclpy node in a context of its own that publishes the node's inputs (the bag's
    raw CDR) and receives its outputs (raw) and /diagnostics on an executor thread.

    Outputs are queued with their setpoint stamp and written to the bag by the main thread
    (``drain``).  ``actuator_forces`` has no header: each gets the stamp of the
    ``actuator_efforts`` message with the same forces (the node publishes both from one
    result).

    ``barrier()`` orders the node's handling of messages of different topics (DDS orders
    them per topic only): it calls the node's get_parameters service and waits for the
    answer.  The request reaches the node after the messages sent before it (one
    participant to another over one transport: in order in practice, though DDS does not
    promise it across writers), and the node's single-threaded executor handles ready
    subscriptions before services, so when the answer comes those messages have been
    handled.  (Waiting for the readers' acknowledgements first would make it strict, but
    they come with the DDS heartbeat, every 3 s.)
    """

    def __init__(self, namespace: str = '', node_alive=None):
        import importlib

        from diagnostic_msgs.msg import DiagnosticArray
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
        from rclpy.signals import SignalHandlerOptions

        def ros_type(msgtype):
            package, _, name = msgtype.split('/')
            return getattr(importlib.import_module(f'{package}.msg'), name)

        self.context = rclpy.Context()
        try:
            rclpy.init(args=[], context=self.context,
                       signal_handler_options=SignalHandlerOptions.NO)   # Ctrl-C stays ours
            self.node = rclpy.create_node('rrrp_bag_replay', namespace=namespace or None,
                                          context=self.context, start_parameter_services=False)
        except Exception as err:                    # noqa: BLE001 — RCLError, bad namespace
            self.context.try_shutdown()
            raise BagError(f'cannot start the replay node: {err}') from None
        qos = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE)
        self.publishers = {topic: self.node.create_publisher(ros_type(msgtype),
                                                             topic.lstrip('/'), qos)
                           for topic, msgtype in ALL_INPUT_TOPICS.items()}
        self.subscriptions = {
            topic: self.node.create_subscription(
                ros_type(msgtype), topic.lstrip('/'),
                lambda raw, topic=topic: self._on_output(topic, raw), qos, raw=True)
            for topic, msgtype in OUTPUT_TOPICS.items() if topic not in UNRECORDED}
        self.node.create_subscription(DiagnosticArray, DIAGNOSTICS_TOPIC,
                                      self._on_diagnostics, qos)
        self.expected = set()                       # output topics every stamp must have
        self.received = defaultdict(set)            # stamp -> output topics received
        self.first_output = {}                      # stamp -> receive time (perf_counter)
        self.diagnostics = None                     # the node's newest {key: value}
        self.diagnostics_count = 0                  # reports received
        self.failure = None                         # an exception of a callback
        self.node_alive = node_alive                # polled by check() (None: not known)
        self.node_name = self.sync_policy = None    # of the node subscribing to the poses
        self._barrier_client = None
        self._to_write = deque()                    # (topic, stamp, raw) for the bag
        self._efforts_waiting = defaultdict(deque)  # forces tuple -> stamps (no forces yet)
        self._forces_waiting = defaultdict(deque)   # forces tuple -> raw (no efforts yet)
        self.condition = threading.Condition()
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._spinner = threading.Thread(target=self.executor.spin, daemon=True)
        self._spinner.start()

    def close(self):
        self.executor.shutdown()
        self._spinner.join(timeout=10)
        self.node.destroy_node()
        self.context.try_shutdown()

    # --- executor thread ---
    def _on_output(self, topic: str, raw: bytes):
        now = time.perf_counter()
        with self.condition:
            try:
                msg = deserialize(raw, OUTPUT_TOPICS[topic])
                if topic == FORCES_TOPIC:
                    values = tuple(msg.data)
                    if self._efforts_waiting[values]:
                        self._record(topic, self._efforts_waiting[values].popleft(), raw, now)
                    else:
                        self._forces_waiting[values].append(raw)
                    return
                stamp = stamp_of_header(msg.header)
                if topic == EFFORTS_TOPIC:
                    values = tuple(msg.effort)
                    if self._forces_waiting[values]:
                        self._record(FORCES_TOPIC, stamp,
                                     self._forces_waiting[values].popleft(), now)
                    else:
                        self._efforts_waiting[values].append(stamp)
                self._record(topic, stamp, raw, now)
            except Exception as err:                # noqa: BLE001 — reported by the main thread
                self.failure = self.failure or err
                self.condition.notify_all()

    def _record(self, topic: str, stamp: int, raw: bytes, now: float):
        self._to_write.append((topic, stamp, raw))
        self.received[stamp].add(topic)
        self.first_output.setdefault(stamp, now)
        self.condition.notify_all()

    def _on_diagnostics(self, msg):
        for status in msg.status:
            if status.name.endswith('inverse dynamics'):
                with self.condition:
                    self.diagnostics = {kv.key: kv.value for kv in status.values}
                    self.diagnostics_count += 1
                    self.condition.notify_all()

    # --- main thread ---
    def check(self, node_alive=None):
        """
        Raise BagError when the node exited or a callback failed.

        ``node_alive`` defaults to the link's own (given to the constructor).
        """
        node_alive = self.node_alive if node_alive is None else node_alive
        if self.failure is not None:
            raise BagError(f"receiving the node's outputs failed: {self.failure!r}")
        if not self._spinner.is_alive():
            raise BagError('the replay executor stopped')
        if node_alive is not None and not node_alive():
            raise BagError('the inverse-dynamics node exited')

    def drain(self, writer: BagWriter):
        """Write the outputs received so far into the bag."""
        while self._to_write:
            writer.write(*self._to_write.popleft())

    def matched_outputs(self) -> set:
        return {topic for topic, sub in self.subscriptions.items()
                if sub.get_publisher_count() > 0}

    def wait_ready(self, inputs, timeout: float, node_alive=None):
        """
        Wait until the node subscribes to ``inputs`` and publishes its forces.

        Then until discovery has settled and (briefly) for its first diagnostics; sets
        ``expected``.
        """
        deadline, stable_since, last = time.monotonic() + timeout, None, None
        while True:
            self.check(node_alive)
            now = time.monotonic()
            if (all(self.publishers[t].get_subscription_count() > 0 for t in inputs)
                    and {FORCES_TOPIC, EFFORTS_TOPIC} <= self.matched_outputs()):
                matched = self.matched_outputs()
                if matched != last:
                    stable_since, last = now, matched
                elif now - stable_since >= DISCOVERY_SETTLE:
                    break
            if now > deadline:
                missing = [t for t in inputs if self.publishers[t].get_subscription_count() == 0]
                raise BagError(f'no inverse-dynamics node found within {timeout:g} s (no '
                               f'subscriber of {", ".join(missing) or "-"}; publishers of '
                               f'{", ".join(sorted(self.matched_outputs())) or "none"}); '
                               'is it running, with the same ROS_DOMAIN_ID?')
            time.sleep(0.05)
        self.expected = last
        self._connect_barrier(deadline, node_alive)
        self.wait_for(lambda: self.diagnostics is not None, DIAGNOSTICS_WAIT, node_alive)

    def _connect_barrier(self, deadline: float, node_alive=None):
        """
        Connect a get_parameters client to the node that subscribes to the poses.

        None when it has no parameter services: then there is no barrier.
        """
        from rcl_interfaces.srv import GetParameters
        pose_topic = self.publishers[POSE_TOPIC].topic_name
        nodes = {(i.node_namespace, i.node_name)
                 for i in self.node.get_subscriptions_info_by_topic(pose_topic)}
        if len(nodes) != 1:
            print(f'rrrp-dynamics: warning: {len(nodes)} nodes subscribe to {pose_topic}',
                  file=sys.stderr)
        namespace, name = sorted(nodes)[0]
        self.node_name = f'{namespace.rstrip("/")}/{name}'
        client = self.node.create_client(GetParameters, f'{self.node_name}/get_parameters')
        while not client.service_is_ready():
            self.check(node_alive)
            if time.monotonic() > deadline:
                print(f'rrrp-dynamics: warning: {self.node_name} has no get_parameters '
                      'service: the order of its inputs is not enforced', file=sys.stderr)
                self.node.destroy_client(client)
                return
            time.sleep(0.05)
        self._barrier_client = client
        self.sync_policy = self._get_parameter('sync_policy', 10.0).string_value

    def _get_parameter(self, name: str, timeout: float):
        from rcl_interfaces.srv import GetParameters
        done = threading.Event()
        future = self._barrier_client.call_async(GetParameters.Request(names=[name]))
        future.add_done_callback(lambda _: done.set())
        deadline = time.monotonic() + timeout
        # In slices: a node that died meanwhile is reported at once, not after the timeout.
        while not done.wait(min(0.1, max(0.0, deadline - time.monotonic()))):
            self.check()
            if time.monotonic() >= deadline:
                raise BagError(f'{self.node_name} did not answer get_parameters within '
                               f'{timeout:g} s')
        return future.result().values[0]

    def warn_on_gravity(self, gravity, timeout: float):
        """Warn when the node's gravity parameter is not the bag's recorded gravity."""
        if gravity is None or self._barrier_client is None:
            return
        node_gravity = list(self._get_parameter('gravity', timeout).double_array_value)
        if not np.allclose(node_gravity, gravity, rtol=0, atol=1e-12):
            print(f'rrrp-dynamics: warning: the bag was made for gravity {gravity}, the node '
                  f'uses {node_gravity} (its gravity parameter)', file=sys.stderr)

    def barrier(self, timeout: float) -> bool:
        """
        Return when the node has handled every message published so far (see the class).

        False at once when the node has no parameter services (no barrier).
        """
        if self._barrier_client is None:
            return False
        self._get_parameter('sync_policy', timeout)
        return True

    def publish(self, topic: str, raw: bytes):
        self.publishers[topic].publish(raw)

    def complete(self, stamp: int) -> bool:
        return self.expected <= self.received.get(stamp, set())

    def wait_for(self, predicate, timeout: float, node_alive=None, writer=None) -> bool:
        """Wait until predicate() (called under the lock) holds; False on timeout."""
        deadline = time.monotonic() + timeout
        with self.condition:
            while not predicate():
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return False
                self.condition.wait(min(remaining, 0.1))
                self.check(node_alive)
                if writer is not None:
                    self.drain(writer)
        return True


def check_domain_id():
    """Raise BagError unless ROS_DOMAIN_ID is unset or 0…232 (DDS aborts on others)."""
    text = os.environ.get('ROS_DOMAIN_ID', '').strip()
    if text and not (text.isdigit() and int(text) <= MAX_DOMAIN_ID):
        raise BagError(f'ROS_DOMAIN_ID must be an integer 0…{MAX_DOMAIN_ID}, got {text!r}')


def _setpoint(topic: str, raw):
    """Return the decoded setpoint of a pose or one-point setpoint message; None: not one."""
    try:
        item = decode(topic, raw)
    except CdrError:
        return None               # sent all the same: the node counts it as malformed
    return item if topic == POSE_TOPIC or len(item.counts) == 1 else None


def replay_live(in_bag: Path, out_bag: Path, *, rate_scale: float | None = None,
                storage: str = 'sqlite3', namespace: str = '', timeout: float = 5.0,
                discovery_timeout: float = 60.0, node_alive=None) -> ReplaySummary:
    """
    Send the bag's inputs to a running node and record its outputs into ``out_bag``.

    Lockstep: for each stamp, the twist, accel and wrench are sent and handled by the node
    (barrier), then the pose; the next stamp follows when the node has handled the pose and
    its outputs are in.  Nothing is dropped, and the node sees the inputs in the order of an
    offline replay.  A pose without outputs is a reject.  rate_scale None: as fast as the
    node keeps up; rate_scale S: no faster than the recorded timing divided by S (it
    follows that timing while the node keeps up).  ``node_alive()`` (optional) is polled;
    False aborts with BagError.
    """
    if rate_scale is not None and not (np.isfinite(rate_scale) and rate_scale > 0):
        raise BagError(f'--rate-scale must be > 0, got {rate_scale!r}')
    paced = rate_scale is not None
    inputs = [t for t in bag_topics(in_bag) if t in ALL_INPUT_TOPICS]
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    check_domain_id()
    summary, sent = ReplaySummary(), {}              # sent: pose stamp -> publish time
    with BagWriter(out_bag, OUTPUT_TOPICS, storage) as writer:
        link = LiveLink(namespace, node_alive)
        try:
            link.wait_ready(inputs, discovery_timeout, node_alive)
            before = dict(link.diagnostics or {})
            link.warn_on_gravity(recorded_gravity(in_bag), timeout)
            start = first = None
            for group_time, group in input_groups(in_bag):
                if paced:
                    if first is None:
                        start, first = time.perf_counter(), group_time
                    delay = start + (group_time - first) / 1e9 / rate_scale - time.perf_counter()
                    if delay > 0:
                        time.sleep(delay)
                    link.check(node_alive)
                    link.drain(writer)
                poses = [(topic, raw, _setpoint(topic, raw))
                         for topic, raw in group if topic in SETPOINT_TOPICS]
                poses = [(topic, raw, item) for topic, raw, item in poses if item is not None]
                for topic, raw in group:
                    if all(raw is not pose for _, pose, _ in poses):
                        link.publish(topic, raw)
                if poses and len(group) > len(poses):
                    link.barrier(timeout)
                stamps = []
                for topic, raw, item in poses:
                    stamps.append(item.stamp)
                    sent[stamps[-1]] = time.perf_counter()
                    link.publish(topic, raw)
                summary.inputs += len(stamps)
                if stamps:
                    handled = link.barrier(timeout)
                    link.wait_for(lambda: all(link.complete(s) for s in stamps),
                                  OUTPUT_GRACE if handled else timeout, node_alive, writer)
            link.wait_for(lambda: all(link.complete(s) for s in sent),
                          OUTPUT_GRACE, node_alive, writer)
            with link.condition:
                done = [s for s in sent if link.complete(s)]
                reports = link.diagnostics_count
            if len(done) < len(sent) and link.diagnostics is not None:
                link.wait_for(lambda: link.diagnostics_count > reports, timeout, node_alive,
                              writer)                # the node's final reject counts
        finally:
            link.close()
        link.drain(writer)
        summary.outputs = len(done)
        summary.latencies = [link.first_output[s] - sent[s] for s in done]
        after = link.diagnostics or {}
        summary.reject_reasons = Counter({
            key.removeprefix('rejected.'): int(after[key]) - int(before.get(key, 0))
            for key in after if key.startswith('rejected.')
            and int(after[key]) > int(before.get(key, 0))})
        summary.messages_written = sum(writer.counts.values())
    return summary
