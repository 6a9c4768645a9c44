"""
Rosbag I/O on the ``rosbags`` library: topics, stamps, message templates, reading, writing.

The bottom of the bag tools (``input_bags``, ``replay``, ``live_replay``, ``compare``,
``plot`` and ``demo`` build on it); it imports only the ROS-free core (``contract``,
``cdr_fallback``) and, when a bag is opened, ``rosbags``.  No rclpy.  The topics are the
contract's, by their names in a bag; the messages of a bag are the node's CDR as they are
(``replay`` decodes and writes them with ``cdr`` and ``outputs``, ``make_bag`` writes
them with ``cdr_templates``); ``rosbags`` reads and writes the bag files.

Bags are rosbag2 directories (metadata version 9, as ROS 2 Jazzy writes them), sqlite3 by
default or mcap, CDR-serialised with the Jazzy message definitions: ``ros2 bag info`` and
``ros2 bag play`` open them.

Stamps: trajectory time t is header.stamp = STAMP_EPOCH_NS + round(t·1e9) ns (integers
throughout, so t = 0.1 is exactly 1_700_000_000.100000000 s).  Every message of a bag
written here is stored at bag time = its setpoint's stamp; ``actuator_forces`` and
``motor_currents`` (Float64MultiArray, no header) are matched by that bag time.

Gravity is not a message: a bag of a paper condition records the gravity the condition
means in its metadata (custom_data ``rrrp_dynamics.gravity``; 0 0 0 for condition 1), which
``replay --offline`` uses unless --gravity is given.  A live node uses its own ``gravity``
parameter: replaying condition 1 live needs ``-p gravity:=[0.0,0.0,0.0]``.
"""
from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from functools import cache
import os
from pathlib import Path
import shutil
import tempfile

import numpy as np

from . import contract
from .cdr_fallback import stamp_ns
from .cdr_templates import one_point_setpoint, stamped
from .contract import BASE_FRAME, PLATFORM_FRAME, PLATFORM_JOINT  # noqa: F401 — re-exported

#: rosbag2 metadata version of ROS 2 Jazzy.
BAG_VERSION = 9
#: header.stamp of trajectory time t = 0 (ns); a fixed date (2023-11-14 22:13:20 UTC).
STAMP_EPOCH_NS = 1_700_000_000 * 10**9
STORAGES = ('sqlite3', 'mcap')

# The node's topics by their names in a bag (contract.Topic.bag_name).
_INPUTS = contract.INPUTS
POSE_TOPIC, TWIST_TOPIC = _INPUTS['pose'].bag_name, _INPUTS['twist'].bag_name
ACCEL_TOPIC, WRENCH_TOPIC = _INPUTS['accel'].bag_name, _INPUTS['wrench'].bag_name
SETPOINT_TOPIC = _INPUTS['setpoint'].bag_name
#: The four-topic form: in the order the messages of one stamp are written and sent (the
#: pose last: with the node's default sync policy it triggers the computation).
INPUT_TOPICS = {_INPUTS[k].bag_name: _INPUTS[k].msgtype for k in contract.FOUR_TOPIC_INPUTS}
#: The one-message form (make-bag --format setpoint): the wrench, then the setpoint message
#: (trajectory_msgs/MultiDOFJointTrajectory of one point: pose, twist and acceleration).
SETPOINT_INPUT_TOPICS = {_INPUTS[k].bag_name: _INPUTS[k].msgtype
                         for k in contract.SETPOINT_INPUTS}
#: Every input topic a bag may hold, in the order of one stamp (as the node subscribes them).
ALL_INPUT_TOPICS = {topic.bag_name: topic.msgtype for topic in _INPUTS.values()}
#: The input kind (contract.INPUTS, cdr.decode) of each input topic.
INPUT_KINDS = {topic.bag_name: kind for kind, topic in _INPUTS.items()}
#: The topics a setpoint (one output) comes from: a pose, or a setpoint message.
SETPOINT_TOPICS = (POSE_TOPIC, SETPOINT_TOPIC)
#: make-bag --format: the input topics of each form.
BAG_FORMATS = {'four': INPUT_TOPICS, 'setpoint': SETPOINT_INPUT_TOPICS}
FORCES_TOPIC, EFFORTS_TOPIC = contract.FORCES.bag_name, contract.EFFORTS.bag_name
JOINT_STATES_TOPIC = contract.JOINT_STATES.bag_name
#: With a drive in the model: θ_m, ω_m, τ_m as JointState; i_m (no header).
MOTOR_EFFORTS_TOPIC = contract.MOTOR_EFFORTS.bag_name
MOTOR_CURRENTS_TOPIC = contract.MOTOR_CURRENTS.bag_name
MOTOR_TOPICS = (MOTOR_EFFORTS_TOPIC, MOTOR_CURRENTS_TOPIC)


def joint_wrench_topic(leg: int, joint: int) -> str:
    """Topic of the wrench of joint ``joint`` (1, 2, 4, 5, 6) of leg ``leg`` (1..6)."""
    return contract.joint_wrench_topic(leg, joint).bag_name


JOINT_WRENCH_TOPICS = tuple(topic.bag_name for topic in contract.JOINT_WRENCHES)
#: The node's output topics of a setpoint (bag names) and their types.
OUTPUT_TOPICS = {topic.bag_name: topic.msgtype for topic in contract.SETPOINT_OUTPUTS}
CUSTOM_CONDITION, CUSTOM_GRAVITY, CUSTOM_SOURCE = ('rrrp_dynamics.condition',
                                                   'rrrp_dynamics.gravity',
                                                   'rrrp_dynamics.source')


ROSBAGS_MISSING = ('the bag tools need the rosbags library, which is not installed: pip '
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
    return stamp_ns(header.stamp)


def _rosbag2():
    """Return the rosbags.rosbag2 module; BagError naming the package when it is missing."""
    try:
        from rosbags import rosbag2
    except ImportError:
        raise BagError(ROSBAGS_MISSING) from None
    return rosbag2


@cache
def typestore():
    """Return the rosbags type store of the ROS 2 Jazzy message definitions."""
    try:
        from rosbags.typesys import get_typestore, Stores
    except ImportError:
        raise BagError(ROSBAGS_MISSING) from None
    return get_typestore(Stores.ROS2_JAZZY)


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

    def messages(self, frame_id: str = BASE_FRAME, form: str = 'four') -> list:
        """
        Return the node's input messages of this setpoint: [(topic, CDR bytes)].

        In INPUT_TOPICS order (form 'four'), or the wrench and the one-point setpoint
        message (form 'setpoint'); written with the package's templates (``cdr_templates``).
        """
        wrench = _stamped_bytes(frame_id, self.stamp, self.wrench)
        if form == 'setpoint':
            template = one_point_setpoint(frame_id, [PLATFORM_JOINT])
            fields = template.arrays
            fields['pose'][:3], fields['pose'][3:] = self.position, self.orientation
            fields['twist'][:], fields['accel'][:] = self.twist, self.accel
            return [(WRENCH_TOPIC, wrench), (SETPOINT_TOPIC, template.serialized(self.stamp))]
        return [(TWIST_TOPIC, _stamped_bytes(frame_id, self.stamp, self.twist)),
                (ACCEL_TOPIC, _stamped_bytes(frame_id, self.stamp, self.accel)),
                (WRENCH_TOPIC, wrench),
                (POSE_TOPIC, _stamped_bytes(frame_id, self.stamp,
                                            np.concatenate([self.position, self.orientation])))]


def _stamped_bytes(frame_id: str, stamp: int, values) -> bytes:
    """Return a PoseStamped (7 values) or Twist/Accel/WrenchStamped (6) as CDR bytes."""
    template = stamped(frame_id, len(values))
    template.arrays['values'][:] = values
    return template.serialized(stamp)


# ----- writing and reading bags ---------------------------------------------------------
class BagWriter:
    """
    A rosbag2 writer that creates the bag atomically.

    The bag is written into a temporary directory next to ``path`` and moved there on
    success (nothing is left on failure).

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
    """Open a rosbags Reader of ``path`` (a bag directory, or one .db3/.mcap file)."""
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
    """Return the custom_data of a bag's metadata.yaml ({} when none)."""
    import yaml
    metadata = Path(path) / 'metadata.yaml'
    if not metadata.is_file():
        return {}
    info = yaml.safe_load(metadata.read_text(encoding='utf-8')) or {}
    return info.get('rosbag2_bagfile_information', {}).get('custom_data') or {}


def recorded_gravity(path: Path) -> list[float] | None:
    """Return the gravity a bag of a paper condition records in its metadata (None: none)."""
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
    """
    Yield (topic, bag time (ns), raw CDR bytes) of a bag in bag-time order.

    Only the topics given (all when None).
    """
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
    """
    Yield the input messages of a bag grouped by bag time: (bag time, [(topic, raw)]).

    Each group is in ALL_INPUT_TOPICS order (the pose last), as the node is sent them.
    """
    types = bag_topics(path)
    for topic, msgtype in types.items():
        if topic in ALL_INPUT_TOPICS and msgtype != ALL_INPUT_TOPICS[topic]:
            raise BagError(f'{path}: topic {topic} has type {msgtype}, expected '
                           f'{ALL_INPUT_TOPICS[topic]}')
    if not set(SETPOINT_TOPICS) & types.keys():
        raise BagError(f'{path}: no {POSE_TOPIC} or {SETPOINT_TOPIC} messages (topics: '
                       f'{", ".join(sorted(types)) or "none"})')
    rank = {topic: i for i, topic in enumerate(ALL_INPUT_TOPICS)}
    group, group_time = [], None
    for topic, timestamp, raw in read_bag(path, ALL_INPUT_TOPICS):
        if group and timestamp != group_time:
            yield group_time, sorted(group, key=lambda item: rank[item[0]])
            group = []
        group_time = timestamp
        group.append((topic, raw))
    if group:
        yield group_time, sorted(group, key=lambda item: rank[item[0]])


def make_bag(path: Path, setpoints, storage: str = 'sqlite3', custom_data=None,
             form: str = 'four') -> int:
    """
    Write the setpoints' input messages (bag time = stamp); the number of messages.

    form 'four': the four topics; 'setpoint': the wrench and the one-message setpoint.
    """
    if form not in BAG_FORMATS:
        raise BagError(f'format must be one of {", ".join(BAG_FORMATS)}, got {form!r}')
    with BagWriter(path, BAG_FORMATS[form], storage, custom_data) as writer:
        for setpoint in setpoints:
            for topic, raw in setpoint.messages(form=form):
                writer.write(topic, setpoint.stamp, raw)
    return sum(writer.counts.values())


def read_forces(path: Path) -> dict:
    """{stamp: (6,) actuator forces} of an output bag (stamp = bag time)."""
    return {timestamp: np.array(deserialize(raw, OUTPUT_TOPICS[FORCES_TOPIC]).data)
            for _, timestamp, raw in read_bag(path, {FORCES_TOPIC})}


def read_motor_torques(path: Path) -> dict:
    """{stamp: (6,) motor torques τ_m} of an output bag ({} without motor_efforts)."""
    torques = {}
    for _, _, raw in read_bag(path, {MOTOR_EFFORTS_TOPIC}):
        msg = deserialize(raw, OUTPUT_TOPICS[MOTOR_EFFORTS_TOPIC])
        torques[stamp_of_header(msg.header)] = np.array(msg.effort, dtype=float)
    return torques
