"""Rosbag tools on the ``rosbags`` library: make, replay (offline or live) and compare bags.

    rrrp-dynamics make-bag (--condition {1,2,3} [--rate HZ] | --input TRAJ.csv) --out DIR
                           [--storage sqlite3|mcap]
    rrrp-dynamics replay IN_BAG --out OUT_BAG [--offline | --live] [--rate-scale S] ...
    rrrp-dynamics compare BAG_A BAG_B [--tol N]

Bags are rosbag2 directories (metadata version 9, as ROS 2 Jazzy writes them), sqlite3 by
default or mcap, CDR-serialised with the Jazzy message definitions: ``ros2 bag info`` and
``ros2 bag play`` open them.  Nothing here needs ROS except ``replay --live``, which imports
rclpy when it runs.

Stamps: trajectory time t is header.stamp = STAMP_EPOCH_NS + round(t·1e9) ns (integers
throughout, so t = 0.1 is exactly 1_700_000_000.100000000 s).  Every message of a bag
written here is stored at bag time = its setpoint's stamp; ``actuator_forces``
(Float64MultiArray, no header) is matched by that bag time.

Gravity is not a message: a bag of a paper condition records the gravity the condition
means in its metadata (custom_data ``rrrp_dynamics.gravity``; 0 0 0 for condition 1), which
``replay --offline`` uses unless --gravity is given.  A live node uses its own ``gravity``
parameter: replaying condition 1 live needs ``-p gravity:=[0.0,0.0,0.0]``.
"""
from __future__ import annotations

import os
import shutil
import sys
import tempfile
import threading
import time
from collections import Counter, defaultdict, deque
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path

import numpy as np

# cli imports this module (for add_commands); its names are looked up at call time.
from . import cli, setpoints
from .dynamics import JOINT_NUMBERS
from .model import N_LEGS, default_model, load_model
from .rotation import matrix_to_quaternion
from .trajectory import PAPER_TIMES, paper_condition

#: rosbag2 metadata version of ROS 2 Jazzy.
BAG_VERSION = 9
#: header.stamp of trajectory time t = 0 (ns); a fixed date (2023-11-14 22:13:20 UTC).
STAMP_EPOCH_NS = 1_700_000_000 * 10**9
STORAGES = ('sqlite3', 'mcap')
BASE_FRAME, PLATFORM_FRAME = 'base', 'platform'

POSE_TOPIC, TWIST_TOPIC = '/pose_setpoint', '/twist_setpoint'
ACCEL_TOPIC, WRENCH_TOPIC = '/accel_setpoint', '/external_wrench'
#: The node's input topics, in the order the messages of one stamp are written and sent
#: (the pose last: with the node's default sync policy it triggers the computation).
INPUT_TOPICS = {
    TWIST_TOPIC: 'geometry_msgs/msg/TwistStamped',
    ACCEL_TOPIC: 'geometry_msgs/msg/AccelStamped',
    WRENCH_TOPIC: 'geometry_msgs/msg/WrenchStamped',
    POSE_TOPIC: 'geometry_msgs/msg/PoseStamped',
}
FORCES_TOPIC, EFFORTS_TOPIC, JOINT_STATES_TOPIC = ('/actuator_forces', '/actuator_efforts',
                                                   '/joint_states')


def joint_wrench_topic(leg: int, joint: int) -> str:
    """Topic of the wrench of joint ``joint`` (1, 2, 4, 5, 6) of leg ``leg`` (1..6)."""
    return f'/joint_wrenches/leg{leg}/joint{joint}'


JOINT_WRENCH_TOPICS = tuple(joint_wrench_topic(leg, joint) for leg in range(1, N_LEGS + 1)
                            for joint in JOINT_NUMBERS)
#: The node's output topics (bag names) and their types.
OUTPUT_TOPICS = {
    FORCES_TOPIC: 'std_msgs/msg/Float64MultiArray',
    EFFORTS_TOPIC: 'sensor_msgs/msg/JointState',
    JOINT_STATES_TOPIC: 'sensor_msgs/msg/JointState',
    **{topic: 'geometry_msgs/msg/WrenchStamped' for topic in JOINT_WRENCH_TOPICS},
}
CUSTOM_CONDITION, CUSTOM_GRAVITY, CUSTOM_SOURCE = ('rrrp_dynamics.condition',
                                                   'rrrp_dynamics.gravity',
                                                   'rrrp_dynamics.source')


ROSBAGS_MISSING = ("the bag tools need the rosbags library, which is not installed: pip "
                   "install 'rosbags>=0.11,<0.12'")


class BagError(Exception):
    """A bag that cannot be read or written, or inconsistent options: a one-line message."""


# ----- stamps and messages -------------------------------------------------------------
def stamp_of_time(t: float) -> int:
    """header.stamp (ns) of trajectory time t (s)."""
    stamp = STAMP_EPOCH_NS + round(t * 1e9)
    if not 0 <= stamp < 2**31 * 10**9:
        raise ValueError(f't = {t!r} s is outside the range of a ROS stamp')
    return stamp


def time_of_stamp(stamp: int) -> float:
    """Trajectory time t (s) of a stamp (ns)."""
    return (stamp - STAMP_EPOCH_NS) / 1e9


def stamp_of_header(header) -> int:
    return setpoints.stamp_ns(header.stamp)


def _rosbag2():
    """The rosbags.rosbag2 module; BagError naming the package when it is missing."""
    try:
        from rosbags import rosbag2
    except ImportError:
        raise BagError(ROSBAGS_MISSING) from None
    return rosbag2


@cache
def typestore():
    """The rosbags type store of the ROS 2 Jazzy message definitions."""
    try:
        from rosbags.typesys import Stores, get_typestore
    except ImportError:
        raise BagError(ROSBAGS_MISSING) from None
    return get_typestore(Stores.ROS2_JAZZY)


def message(msgtype: str, **fields):
    """A rosbags message of type ``msgtype`` (e.g. 'geometry_msgs/msg/Vector3')."""
    return typestore().types[msgtype](**fields)


def header(stamp: int, frame_id: str):
    time_msg = message('builtin_interfaces/msg/Time', sec=stamp // 10**9,
                       nanosec=stamp % 10**9)
    return message('std_msgs/msg/Header', stamp=time_msg, frame_id=frame_id)


def vector3(values):
    x, y, z = (float(v) for v in values)
    return message('geometry_msgs/msg/Vector3', x=x, y=y, z=z)


def serialize(msg) -> bytes:
    return bytes(typestore().serialize_cdr(msg, msg.__msgtype__))


def deserialize(raw, msgtype: str):
    return typestore().deserialize_cdr(raw, msgtype)


@dataclass(frozen=True)
class Setpoint:
    """One setpoint of the node: all vectors in the base frame."""

    stamp: int                # header.stamp (ns)
    position: np.ndarray      # O_P (m)
    orientation: np.ndarray   # quaternion (x, y, z, w)
    twist: np.ndarray         # (v of O_P, ω)
    accel: np.ndarray         # (a of O_P, α)
    wrench: np.ndarray        # (force at O_P, moment about O_P) applied ON the platform

    def messages(self, frame_id: str = BASE_FRAME):
        """The node's input messages of this setpoint: [(topic, message)] in INPUT_TOPICS
        order."""
        head = header(self.stamp, frame_id)
        x, y, z = (float(v) for v in self.position)
        qx, qy, qz, qw = (float(v) for v in self.orientation)
        pose = message('geometry_msgs/msg/Pose',
                       position=message('geometry_msgs/msg/Point', x=x, y=y, z=z),
                       orientation=message('geometry_msgs/msg/Quaternion', x=qx, y=qy, z=qz,
                                           w=qw))
        return [
            (TWIST_TOPIC, message(INPUT_TOPICS[TWIST_TOPIC], header=head, twist=message(
                'geometry_msgs/msg/Twist', linear=vector3(self.twist[:3]),
                angular=vector3(self.twist[3:])))),
            (ACCEL_TOPIC, message(INPUT_TOPICS[ACCEL_TOPIC], header=head, accel=message(
                'geometry_msgs/msg/Accel', linear=vector3(self.accel[:3]),
                angular=vector3(self.accel[3:])))),
            (WRENCH_TOPIC, message(INPUT_TOPICS[WRENCH_TOPIC], header=head, wrench=message(
                'geometry_msgs/msg/Wrench', force=vector3(self.wrench[:3]),
                torque=vector3(self.wrench[3:])))),
            (POSE_TOPIC, message(INPUT_TOPICS[POSE_TOPIC], header=head, pose=pose)),
        ]


def paper_setpoints(condition: int, rate: float | None = None, model=None):
    """The paper's trajectory (spec §6) for one condition: (setpoints, gravity).

    rate None: the paper's 31 samples (0 … 3 s at 10 Hz); otherwise resampled at ``rate``
    Hz over the same 3 s, with exact derivatives.
    """
    model = model or default_model()
    if rate is None:
        times = PAPER_TIMES
    else:
        if not (np.isfinite(rate) and rate > 0):
            raise BagError(f'--rate must be a positive number of Hz, got {rate!r}')
        times = np.arange(int(np.floor(PAPER_TIMES[-1] * rate + 1e-9)) + 1) / rate
    setpoints, gravity = [], None
    for t, state, gravity, wrench in paper_condition(condition, times, model.home_height,
                                                     model.gravity):
        setpoints.append(Setpoint(stamp_of_time(t), state.position,
                                  matrix_to_quaternion(state.rotation), state.twist,
                                  state.accel, wrench))
    return setpoints, gravity


def paper_custom_data(condition: int, gravity) -> dict[str, str]:
    """The metadata (custom_data) of a bag of a paper condition: its condition and gravity."""
    return {CUSTOM_SOURCE: f'paper condition {condition}', CUSTOM_CONDITION: str(condition),
            CUSTOM_GRAVITY: ' '.join(repr(float(g)) for g in gravity)}


def csv_setpoints(path: Path) -> list[Setpoint]:
    """The setpoints of a CSV in the ``solve`` format; t must increase strictly."""
    setpoints, previous = [], -np.inf
    for line, values in cli.read_setpoints(path):
        t = values[0]
        if not t > previous:
            raise cli.InputFileError(f'{path}:{line}: t = {t:.9g} does not increase (previous '
                                     f'{previous:.9g}): a bag needs one stamp per setpoint')
        try:
            stamp = stamp_of_time(t)
        except ValueError as err:
            raise cli.InputFileError(f'{path}:{line}: {err}') from None
        previous = t
        setpoints.append(Setpoint(stamp, values[1:4], values[4:8], values[8:14],
                                  values[14:20], values[20:26]))
    return setpoints


# ----- writing and reading bags ---------------------------------------------------------
class BagWriter:
    """A rosbag2 writer that creates the bag atomically: it is written into a temporary
    directory next to ``path`` and moved there on success (nothing is left on failure).

    Topics are added on their first message, so the bag holds only topics with messages.
    Use as a context manager; ``write`` may be called from one thread at a time (the one
    that opened it: sqlite3 objects are bound to their thread).
    """

    def __init__(self, path: Path, types: dict[str, str], storage: str = 'sqlite3',
                 custom_data: dict[str, str] | None = None):
        if storage not in STORAGES:
            raise BagError(f'storage must be one of {STORAGES}, got {storage!r}')
        self.path, self.types, self.storage = Path(path), types, storage
        self.custom_data = dict(custom_data or {})
        if self.path.exists():
            raise BagError(f'{self.path} exists already (not overwriting)')
        self._parent = self.path.parent if str(self.path.parent) else Path('.')
        if not self._parent.is_dir():
            raise BagError(f'{self._parent} is not a directory')
        self._connections = {}
        self.counts = Counter()

    def __enter__(self):
        rosbag2 = _rosbag2()
        self._staging = Path(tempfile.mkdtemp(prefix=f'.{self.path.name}.', dir=self._parent))
        try:
            plugin = (rosbag2.StoragePlugin.MCAP if self.storage == 'mcap'
                      else rosbag2.StoragePlugin.SQLITE3)
            self._writer = rosbag2.Writer(self._staging / self.path.name, version=BAG_VERSION,
                                          storage_plugin=plugin)
            for key, value in self.custom_data.items():
                self._writer.set_custom_data(key, value)
            self._writer.open()
        except BaseException:
            shutil.rmtree(self._staging, ignore_errors=True)
            raise
        return self

    def write(self, topic: str, timestamp: int, raw: bytes):
        """Store one serialised message at bag time ``timestamp`` (ns)."""
        connection = self._connections.get(topic)
        if connection is None:
            connection = self._connections[topic] = self._writer.add_connection(
                topic, self.types[topic], typestore=typestore())
        self._writer.write(connection, timestamp, raw)
        self.counts[topic] += 1

    def write_message(self, topic: str, timestamp: int, msg):
        self.write(topic, timestamp, serialize(msg))

    def __exit__(self, exc_type, exc, traceback):
        try:
            if exc_type is None:
                self._writer.close()
                os.replace(self._staging / self.path.name, self.path)
            else:
                self._writer.abort()
        finally:
            shutil.rmtree(self._staging, ignore_errors=True)
        return False


def open_bag(path: Path):
    """A rosbags Reader of ``path`` (a bag directory, or one .db3/.mcap file), opened."""
    rosbag2 = _rosbag2()
    path = Path(path)
    if not path.exists():
        raise BagError(f'{path}: no such bag')
    try:
        reader = rosbag2.Reader(path)
        reader.open()
    except (rosbag2.ReaderError, OSError, KeyError, ValueError) as err:
        raise BagError(f'{path}: not a readable rosbag2 bag ({err})') from None
    return reader


def bag_custom_data(path: Path) -> dict[str, str]:
    """The custom_data of a bag's metadata.yaml ({} when none)."""
    import yaml
    metadata = Path(path) / 'metadata.yaml'
    if not metadata.is_file():
        return {}
    info = yaml.safe_load(metadata.read_text(encoding='utf-8')) or {}
    return info.get('rosbag2_bagfile_information', {}).get('custom_data') or {}


def recorded_gravity(path: Path) -> list[float] | None:
    """The gravity a bag of a paper condition records in its metadata (None: none)."""
    text = bag_custom_data(path).get(CUSTOM_GRAVITY)
    if text is None:
        return None
    try:
        gravity = [float(g) for g in text.split()]
    except ValueError:
        gravity = []
    if len(gravity) != 3:
        raise BagError(f'{path}: custom_data {CUSTOM_GRAVITY} is not 3 numbers: {text!r}')
    return gravity


def read_bag(path: Path, topics=None):
    """Yield (topic, bag time (ns), raw CDR bytes) of a bag in bag-time order; only the
    topics given (all when None)."""
    reader = open_bag(path)
    try:
        connections = [c for c in reader.connections if topics is None or c.topic in topics]
        if connections:
            for connection, timestamp, raw in reader.messages(connections=connections):
                yield connection.topic, timestamp, bytes(raw)
    except _rosbag2().ReaderError as err:
        raise BagError(f'{path}: {err}') from None
    finally:
        reader.close()


def bag_topics(path: Path) -> dict[str, str]:
    """{topic: message type} of a bag."""
    reader = open_bag(path)
    try:
        return {c.topic: c.msgtype for c in reader.connections}
    finally:
        reader.close()


def input_groups(path: Path):
    """The input messages of a bag grouped by bag time: yield (bag time, [(topic, raw)]),
    each group in INPUT_TOPICS order (the pose last), as the node is sent them."""
    types = bag_topics(path)
    for topic, msgtype in types.items():
        if topic in INPUT_TOPICS and msgtype != INPUT_TOPICS[topic]:
            raise BagError(f'{path}: topic {topic} has type {msgtype}, expected '
                           f'{INPUT_TOPICS[topic]}')
    if POSE_TOPIC not in types:
        raise BagError(f'{path}: no {POSE_TOPIC} messages (topics: '
                       f'{", ".join(sorted(types)) or "none"})')
    rank = {topic: i for i, topic in enumerate(INPUT_TOPICS)}
    group, group_time = [], None
    for topic, timestamp, raw in read_bag(path, INPUT_TOPICS):
        if group and timestamp != group_time:
            yield group_time, sorted(group, key=lambda item: rank[item[0]])
            group = []
        group_time = timestamp
        group.append((topic, raw))
    if group:
        yield group_time, sorted(group, key=lambda item: rank[item[0]])


def make_bag(path: Path, setpoints, storage: str = 'sqlite3', custom_data=None) -> int:
    """Write the setpoints' input messages (bag time = stamp); the number of messages."""
    with BagWriter(path, INPUT_TOPICS, storage, custom_data) as writer:
        for setpoint in setpoints:
            for topic, msg in setpoint.messages():
                writer.write_message(topic, setpoint.stamp, msg)
    return sum(writer.counts.values())


# ----- the node's semantics, without ROS (rrrp_dynamics.setpoints) ----------------------------
DEFAULT_INPUT_TIMEOUT = setpoints.DEFAULT_INPUT_TIMEOUT
_FEED = {POSE_TOPIC: ('pose', setpoints.pose_input), TWIST_TOPIC: ('twist', setpoints.twist_input),
         ACCEL_TOPIC: ('accel', setpoints.accel_input),
         WRENCH_TOPIC: ('wrench', setpoints.wrench_input)}


def feed(stream: setpoints.SetpointStream, topic: str, msg) -> list:
    """Give one input message (rosbags or rclpy) to a SetpointStream: its outcomes."""
    method, convert = _FEED[topic]
    return getattr(stream, method)(convert(msg))


def output_messages(stamp: int, result, joint_states: bool = True,
                    joint_wrenches: bool = True) -> list:
    """The node's output messages of one computed setpoint: [(topic, message)]."""
    forces = result.actuator_forces
    q, qd = result.motion.q, result.motion.qd
    messages = [
        (FORCES_TOPIC, message(OUTPUT_TOPICS[FORCES_TOPIC], layout=message(
            'std_msgs/msg/MultiArrayLayout', dim=[message(
                'std_msgs/msg/MultiArrayDimension', label='leg', size=N_LEGS, stride=N_LEGS)],
            data_offset=0), data=np.array(forces, dtype=np.float64))),
        (EFFORTS_TOPIC, message(OUTPUT_TOPICS[EFFORTS_TOPIC], header=header(stamp, ''),
                                name=list(setpoints.ACTUATOR_NAMES), position=q[:, 3].copy(),
                                velocity=qd[:, 3].copy(), effort=np.array(forces)))]
    if joint_states:
        messages.append((JOINT_STATES_TOPIC, message(
            OUTPUT_TOPICS[JOINT_STATES_TOPIC], header=header(stamp, ''),
            name=list(setpoints.JOINT_STATE_NAMES), position=q.ravel().copy(),
            velocity=qd.ravel().copy(), effort=np.empty(0))))
    if joint_wrenches:
        rows = result.joint_wrenches.reshape(-1, 6)
        for topic, row in zip(JOINT_WRENCH_TOPICS, rows):
            frame = topic.removeprefix('/joint_wrenches/').replace('/', '_')
            messages.append((topic, message(
                OUTPUT_TOPICS[topic], header=header(stamp, frame), wrench=message(
                    'geometry_msgs/msg/Wrench', force=vector3(row[:3]),
                    torque=vector3(row[3:])))))
    return messages


# ----- replay ----------------------------------------------------------------------------
@dataclass
class ReplaySummary:
    """What a replay did: inputs are pose messages (each should give one output)."""

    inputs: int = 0
    outputs: int = 0
    reject_reasons: Counter = field(default_factory=Counter)
    latencies: list = field(default_factory=list)      # s, live only
    messages_written: int = 0

    @property
    def rejects(self) -> int:
        return self.inputs - self.outputs

    def lines(self) -> list[str]:
        reasons = [f'{r}: {n}' for r, n in sorted(self.reject_reasons.items())]
        unexplained = self.rejects - sum(self.reject_reasons.values())
        if unexplained > 0:
            reasons.append(f'no reason reported (dropped or never complete): {unexplained}')
        text = [f'{self.inputs} inputs, {self.outputs} outputs, {self.rejects} rejects'
                + (f' ({", ".join(reasons)})' if reasons else '')]
        if self.latencies:
            ms = np.array(self.latencies) * 1e3
            p50, p99 = np.percentile(ms, [50, 99])
            text.append(f'latency p50 {p50:.2f} ms, p99 {p99:.2f} ms, max {ms.max():.2f} ms')
        if self.reject_reasons.get('stamp_regression'):
            text.append('stamp_regression: the node has computed newer stamps (restart it to '
                        'replay a bag again)')
        return text


def replay_offline(in_bag: Path, out_bag: Path, dynamics, sync_policy: str = 'latest',
                   storage: str = 'sqlite3',
                   input_timeout: float = DEFAULT_INPUT_TIMEOUT) -> ReplaySummary:
    """Run the core on the inputs of ``in_bag`` as the node does (the same SetpointStream)
    and write the node's output topics to ``out_bag``."""
    stream = setpoints.SetpointStream(dynamics, sync_policy, input_timeout=input_timeout,
                                      base_frame=BASE_FRAME, platform_frame=PLATFORM_FRAME)
    summary = ReplaySummary()
    with BagWriter(out_bag, OUTPUT_TOPICS, storage) as writer:
        for _, group in input_groups(in_bag):
            for topic, raw in group:
                summary.inputs += topic == POSE_TOPIC
                for outcome in feed(stream, topic, deserialize(raw, INPUT_TOPICS[topic])):
                    if isinstance(outcome, setpoints.Computed):
                        summary.outputs += 1
                        for out_topic, msg in output_messages(outcome.stamp, outcome.result):
                            writer.write_message(out_topic, outcome.stamp, msg)
        summary.messages_written = sum(writer.counts.values())
    summary.reject_reasons = Counter(stream.counters.rejected)
    return summary


# ----- compare ---------------------------------------------------------------------------
@dataclass
class Outputs:
    """The outputs of a bag by stamp (ns)."""

    forces: dict                   # stamp -> (6,) actuator forces (N)
    joint_wrenches: dict           # topic -> {stamp -> (6,) (force N, moment N·m)}


def read_forces(path: Path) -> dict:
    """{stamp: (6,) actuator forces} of an output bag (stamp = bag time)."""
    return {timestamp: np.array(deserialize(raw, OUTPUT_TOPICS[FORCES_TOPIC]).data)
            for _, timestamp, raw in read_bag(path, {FORCES_TOPIC})}


def read_outputs(path: Path) -> Outputs:
    forces, wrenches = {}, defaultdict(dict)
    for topic, timestamp, raw in read_bag(path, {FORCES_TOPIC, *JOINT_WRENCH_TOPICS}):
        msg = deserialize(raw, OUTPUT_TOPICS[topic])
        if topic == FORCES_TOPIC:
            forces[timestamp] = np.array(msg.data, dtype=float)
        else:
            w = msg.wrench
            wrenches[topic][stamp_of_header(msg.header)] = np.array(
                [w.force.x, w.force.y, w.force.z, w.torque.x, w.torque.y, w.torque.z])
    return Outputs(forces, dict(wrenches))


@dataclass
class Difference:
    """The largest absolute difference of one quantity and where it is."""

    name: str
    unit: str
    compared: int = 0              # messages compared
    largest: float = 0.0
    where: str = ''

    def update(self, stamp: int, a: np.ndarray, b: np.ndarray, describe):
        self.compared += 1
        delta = np.abs(a - b)
        delta = np.where(np.isnan(delta), np.inf, delta)      # NaN never passes
        index = int(np.argmax(delta))
        if delta[index] > self.largest or not self.where:
            self.largest = float(delta[index])
            self.where = f'{describe(index)}, t = {time_of_stamp(stamp):.9g} s'


def compare_outputs(a: Outputs, b: Outputs):
    """(differences [forces, joint forces, joint moments], problems [str])."""
    problems = []
    forces = Difference('actuator forces', 'N')
    only_a, only_b = sorted(a.forces.keys() - b.forces), sorted(b.forces.keys() - a.forces)
    if not a.forces and not b.forces:
        problems.append(f'no {FORCES_TOPIC} messages in either bag')
    if only_a or only_b:
        problems.append(f'{FORCES_TOPIC}: {len(only_a)} stamps only in A, {len(only_b)} '
                        'only in B')
    for stamp in sorted(a.forces.keys() & b.forces.keys()):
        forces.update(stamp, a.forces[stamp], b.forces[stamp], lambda i: f'leg {i + 1}')
    joint_forces = Difference('joint forces', 'N')
    joint_moments = Difference('joint moments', 'N·m')
    in_one = sorted(a.joint_wrenches.keys() ^ b.joint_wrenches.keys())
    if in_one:
        problems.append(f'{len(in_one)} joint wrench topics in one bag only (e.g. {in_one[0]})')
    for topic in sorted(a.joint_wrenches.keys() & b.joint_wrenches.keys()):
        mine, theirs = a.joint_wrenches[topic], b.joint_wrenches[topic]
        if mine.keys() != theirs.keys():
            problems.append(f'{topic}: {len(mine.keys() - theirs)} stamps only in A, '
                            f'{len(theirs.keys() - mine)} only in B')
        name = topic.removeprefix('/joint_wrenches/').replace('/', ' ')
        for stamp in sorted(mine.keys() & theirs.keys()):
            joint_forces.update(stamp, mine[stamp][:3], theirs[stamp][:3],
                                lambda i: f'{name} {"xyz"[i]}')
            joint_moments.update(stamp, mine[stamp][3:], theirs[stamp][3:],
                                 lambda i: f'{name} {"xyz"[i]}')
    return [forces, joint_forces, joint_moments], problems


def run_compare(args) -> int:
    differences, problems = compare_outputs(read_outputs(args.bag_a), read_outputs(args.bag_b))
    print(f'A = {args.bag_a}\nB = {args.bag_b}')
    failed = bool(problems)
    for difference in differences:
        if not difference.compared:
            continue
        above = difference.largest > args.tol
        failed |= above
        print(f'{difference.name:>16}: {difference.compared} messages, largest |A − B| = '
              f'{difference.largest:.3g} {difference.unit} ({difference.where})'
              + ('  ABOVE TOLERANCE' if above else ''))
    for problem in problems:
        print(f'problem: {problem}')
    print(f'{"DIFFERENT" if failed else "SAME"} (tolerance {args.tol:g})')
    return 1 if failed else 0


# ----- live replay (rclpy) ----------------------------------------------------------------
#: After the node's topics are matched, wait until the set of matched topics has not
#: changed for this long (s) before sending (discovery finishes in bursts).
DISCOVERY_SETTLE = 0.5
#: How long (s) to wait for the node's first /diagnostics report (its counters).
DIAGNOSTICS_WAIT = 2.0
DIAGNOSTICS_TOPIC = '/diagnostics'
#: Lockstep: once the node has handled a pose, its outputs arrive within this (s), or it
#: gave none (a reject; late outputs are still recorded and counted).
OUTPUT_GRACE = 0.5
#: The largest ROS_DOMAIN_ID that DDS maps to valid ports.
MAX_DOMAIN_ID = 232


class LiveLink:
    """An rclpy node in a context of its own that publishes the node's inputs (the bag's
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

    def __init__(self, namespace: str = ''):
        import importlib

        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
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
                           for topic, msgtype in INPUT_TOPICS.items()}
        self.subscriptions = {
            topic: self.node.create_subscription(
                ros_type(msgtype), topic.lstrip('/'),
                lambda raw, topic=topic: self._on_output(topic, raw), qos, raw=True)
            for topic, msgtype in OUTPUT_TOPICS.items()}
        self.node.create_subscription(DiagnosticArray, DIAGNOSTICS_TOPIC,
                                      self._on_diagnostics, qos)
        self.expected = set()                       # output topics every stamp must have
        self.received = defaultdict(set)            # stamp -> output topics received
        self.first_output = {}                      # stamp -> receive time (perf_counter)
        self.diagnostics = None                     # the node's newest {key: value}
        self.diagnostics_count = 0                  # reports received
        self.failure = None                         # an exception of a callback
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
        """BagError when the node exited or a callback failed."""
        if self.failure is not None:
            raise BagError(f'receiving the node\'s outputs failed: {self.failure!r}')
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
        """Wait until the node subscribes to ``inputs`` and publishes its forces, discovery
        has settled and (briefly) for its first diagnostics; sets ``expected``."""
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
        """A get_parameters client of the node that subscribes to the poses (None when it
        has no parameter services: then there is no barrier)."""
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
        if not done.wait(timeout):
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
        """Return when the node has handled every message published so far (see the class);
        False at once when the node has no parameter services (no barrier)."""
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
    """BagError unless ROS_DOMAIN_ID is unset or 0…232 (DDS aborts the process on others)."""
    text = os.environ.get('ROS_DOMAIN_ID', '').strip()
    if text and not (text.isdigit() and int(text) <= MAX_DOMAIN_ID):
        raise BagError(f'ROS_DOMAIN_ID must be an integer 0…{MAX_DOMAIN_ID}, got {text!r}')


def replay_live(in_bag: Path, out_bag: Path, *, rate_scale: float | None = None,
                storage: str = 'sqlite3', namespace: str = '', timeout: float = 5.0,
                discovery_timeout: float = 60.0, node_alive=None) -> ReplaySummary:
    """Send the bag's inputs to a running node and record its outputs into ``out_bag``.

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
    inputs = [t for t in bag_topics(in_bag) if t in INPUT_TOPICS]
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    check_domain_id()
    summary, sent = ReplaySummary(), {}              # sent: pose stamp -> publish time
    with BagWriter(out_bag, OUTPUT_TOPICS, storage) as writer:
        link = LiveLink(namespace)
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
                poses = [raw for topic, raw in group if topic == POSE_TOPIC]
                for topic, raw in group:
                    if topic != POSE_TOPIC:
                        link.publish(topic, raw)
                if poses and len(group) > len(poses):
                    link.barrier(timeout)
                stamps = []
                for raw in poses:
                    stamps.append(stamp_of_header(deserialize(raw, INPUT_TOPICS[POSE_TOPIC])
                                                  .header))
                    sent[stamps[-1]] = time.perf_counter()
                    link.publish(POSE_TOPIC, raw)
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


# ----- the command line ---------------------------------------------------------------------
def reporting_errors(run, exit_code: int = 1):
    """Wrap a command's run(args): a BagError is printed as one line, exit ``exit_code``."""
    def wrapped(args) -> int:
        try:
            return run(args)
        except BagError as err:
            print(f'rrrp-dynamics: error: {err}', file=sys.stderr)
            return exit_code
    return wrapped


def add_commands(sub):
    """Register make-bag, replay, compare, plot and demo on the CLI's subparsers."""
    from . import demo, plot                     # they import this module

    make = sub.add_parser('make-bag', help="a bag of the node's input topics from the paper's "
                                           'trajectory or a setpoint CSV')
    source = make.add_mutually_exclusive_group(required=True)
    source.add_argument('--condition', type=int, choices=(1, 2, 3),
                        help="the paper's trajectory and condition (spec §6)")
    source.add_argument('--input', type=Path, metavar='TRAJ.csv',
                        help='setpoints in the solve format (' + ','.join(cli.INPUT_COLUMNS)
                             + '); stamps from t, wrench in the base frame')
    make.add_argument('--rate', type=float, metavar='HZ',
                      help="with --condition: resample the 3 s at HZ (default: the paper's "
                           '31 samples, 10 Hz)')
    make.add_argument('--out', type=Path, required=True, help='the bag directory to create')
    make.add_argument('--storage', choices=STORAGES, default='sqlite3',
                      help='storage plugin (default sqlite3)')
    make.add_argument('--model', type=Path,
                      help='model YAML (home height and gravity; default: the paper model)')
    make.set_defaults(run=reporting_errors(run_make_bag))

    replay = sub.add_parser('replay', help="the node's outputs for every input of a bag, "
                                           'computed offline or by a running node')
    replay.add_argument('in_bag', type=Path, metavar='IN_BAG')
    replay.add_argument('--out', type=Path, required=True, metavar='OUT_BAG',
                        help='the output bag to create')
    mode = replay.add_mutually_exclusive_group()
    mode.add_argument('--offline', dest='live', action='store_false',
                      help='run the core in this process (default)')
    mode.add_argument('--live', action='store_true',
                      help='send the inputs to a running inverse_dynamics_node and record '
                           'its outputs')
    replay.add_argument('--rate-scale', type=float, metavar='S',
                        help='--live: no faster than the recorded timing, S times as fast '
                             '(default: as fast as the node keeps up); lockstep either way')
    replay.add_argument('--timeout', type=float, default=5.0,
                        help='--live: seconds to wait for the outputs of a setpoint (default 5)')
    replay.add_argument('--namespace', default='',
                        help="--live: the node's namespace (default: the root)")
    replay.add_argument('--sync-policy', choices=setpoints.SYNC_POLICIES,
                        help="--offline: the node's sync_policy to reproduce (default latest)")
    replay.add_argument('--input-timeout', type=float, metavar='S',
                        help="--offline: the node's input_timeout to reproduce (default "
                             f'{DEFAULT_INPUT_TIMEOUT:g} s)')
    add_model_options_for_offline(replay)
    replay.add_argument('--storage', choices=STORAGES, default='sqlite3',
                        help='storage of the output bag (default sqlite3)')
    replay.set_defaults(run=reporting_errors(run_replay), live=False)

    compare = sub.add_parser('compare', help='compare the outputs of two bags by stamp '
                                             '(exit 1 when they differ)')
    compare.add_argument('bag_a', type=Path, metavar='BAG_A')
    compare.add_argument('bag_b', type=Path, metavar='BAG_B')
    compare.add_argument('--tol', type=float, default=1e-6, metavar='N',
                         help='largest allowed difference, N and N·m (default 1e-6)')
    compare.set_defaults(run=reporting_errors(run_compare, exit_code=2))

    plot.add_command(sub)
    demo.add_command(sub)


def add_model_options_for_offline(parser):
    cli.add_model_options(parser)
    parser.add_argument('--gravity', type=float, nargs=3, metavar=('GX', 'GY', 'GZ'),
                        help="--offline: gravity in the base frame (default: the bag's "
                             "recorded condition gravity, else the model's)")


def run_make_bag(args) -> int:
    model = load_model(args.model) if args.model else default_model()
    if args.condition is not None:
        setpoints, gravity = paper_setpoints(args.condition, args.rate, model)
        custom = paper_custom_data(args.condition, gravity)
        what = f'paper condition {args.condition}, gravity {list(map(float, gravity))}'
    else:
        if args.rate is not None:
            raise BagError('--rate applies to --condition only (a CSV has its own times)')
        setpoints = csv_setpoints(args.input)
        custom = {CUSTOM_SOURCE: f'csv {args.input.name}'}
        what = f'{args.input} (the bag carries no gravity)'
    count = make_bag(args.out, setpoints, args.storage, custom)
    print(f'wrote {args.out}: {len(setpoints)} setpoints, {count} messages on '
          f'{len(INPUT_TOPICS)} topics ({args.storage}); {what}')
    return 0


def run_replay(args) -> int:
    if args.live:
        offline_only = [option for option, value in (
            ('--model', args.model), ('--gravity', args.gravity),
            ('--sync-policy', args.sync_policy), ('--input-timeout', args.input_timeout))
            if value is not None]
        if offline_only:
            raise BagError(f'{", ".join(offline_only)}: --offline only (a live node has its '
                           'own parameters)')
        summary = replay_live(args.in_bag, args.out, rate_scale=args.rate_scale,
                              storage=args.storage, namespace=args.namespace,
                              timeout=args.timeout)
        mode = 'live'
    else:
        if args.rate_scale is not None:
            raise BagError('--rate-scale applies to --live only')
        gravity = args.gravity if args.gravity is not None else recorded_gravity(args.in_bag)
        dynamics = cli.make_dynamics(args, gravity)
        summary = replay_offline(
            args.in_bag, args.out, dynamics, args.sync_policy or 'latest', args.storage,
            DEFAULT_INPUT_TIMEOUT if args.input_timeout is None else args.input_timeout)
        mode = f'offline, gravity {dynamics.gravity.tolist()}'
    print(f'replay ({mode}): ' + '; '.join(summary.lines()))
    print(f'wrote {args.out} ({summary.messages_written} messages)')
    return 0 if summary.rejects == 0 else 1
