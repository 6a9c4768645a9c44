"""
Pre-serialised messages: CDR templates whose float64 fields are written in place.

Every message the package sends (the node's outputs, a replay's outputs, the bench's inputs)
is built here once and then rewritten in place: plain CDR (XCDR1) little endian, as
rmw_fastrtps writes it, with zero alignment padding (see ``cdr``).  ``LAYOUTS`` in
``contract`` says which arrays each output carries.

Core (no ROS): imports ``contract`` (NS).
"""
from __future__ import annotations

import struct

import numpy as np

from .contract import NS

#: CDR_LE, no options.
ENCAPSULATION = b'\x00\x01\x00\x00'
_U32 = struct.Struct('<I')
_STAMP = struct.Struct('<iI')


def _align(offset: int, size: int) -> int:
    """Offset aligned to ``size`` relative to the end of the encapsulation header."""
    return offset + (4 - offset) % size


class _Writer:
    """Builds one message's bytes (zero padding) and notes where its fields are."""

    def __init__(self):
        self.data = bytearray(ENCAPSULATION)
        self.fields = {}

    def _align(self, size):
        self.data += bytes(_align(len(self.data), size) - len(self.data))

    def u32(self, value):
        self._align(4)
        self.data += _U32.pack(value)

    def string(self, text):
        raw = text.encode() + b'\0'
        self.u32(len(raw))
        self.data += raw

    def header(self, frame_id):
        self._align(4)
        self.fields['stamp'] = len(self.data)
        self.data += bytes(8)
        self.string(frame_id)

    def strings(self, texts):
        self.u32(len(texts))
        for text in texts:
            self.string(text)

    def fixed_doubles(self, name, count):
        """``count`` float64 fields (zeros), noted as ``name``."""
        self._align(8)
        self.fields[name] = (len(self.data), count)
        self.data += bytes(8 * count)

    def doubles(self, name, count):
        """Add a float64[] of ``count`` zeros, noted as ``name``."""
        self.u32(count)
        if count:
            self._align(8)
        self.fields[name] = (len(self.data), count)
        self.data += bytes(8 * count)


class _Template:
    """Pre-serialised message: float64 fields written in place, then ``serialized()``."""

    def __init__(self, writer: _Writer):
        self._data = writer.data
        self._stamp = writer.fields.get('stamp')
        self.arrays = {name: np.frombuffer(self._data, '<f8', field[1], field[0])
                       for name, field in writer.fields.items() if name != 'stamp'}

    def serialized(self, stamp_ns: int | None = None) -> bytes:
        if stamp_ns is not None:
            _STAMP.pack_into(self._data, self._stamp, *divmod(stamp_ns, NS))
        return bytes(self._data)


def stamped(frame_id: str, count: int) -> _Template:
    """
    Return a geometry_msgs/*Stamped of ``count`` float64 after its header: field ``values``.

    PoseStamped: 7 (position x, y, z, orientation x, y, z, w); TwistStamped, AccelStamped:
    6 (linear, angular); WrenchStamped: 6 (force, torque).
    """
    writer = _Writer()
    writer.header(frame_id)
    writer.fixed_doubles('values', count)
    return _Template(writer)


def one_point_setpoint(frame_id: str, joint_names) -> _Template:
    """
    Return a trajectory_msgs/MultiDOFJointTrajectory of one point: fields pose, twist, accel.

    The point has one transform (``pose``: translation, rotation x, y, z, w), one velocity
    (``twist``) and one acceleration (``accel``), time_from_start 0.
    """
    writer = _Writer()
    writer.header(frame_id)
    writer.strings(joint_names)
    writer.u32(1)                                # points
    for name, count in (('pose', 7), ('twist', 6), ('accel', 6)):
        writer.u32(1)
        writer.fixed_doubles(name, count)
    writer._align(4)
    writer.data += bytes(8)                      # time_from_start
    return _Template(writer)


def float64_multi_array(label: str, size: int) -> _Template:
    """std_msgs/Float64MultiArray: one dimension (label, size, stride = size), ``data``."""
    writer = _Writer()
    writer.u32(1)                                # layout.dim
    writer.string(label)
    writer.u32(size)
    writer.u32(size)
    writer.u32(0)                                # layout.data_offset
    writer.doubles('data', size)
    return _Template(writer)


def joint_state(names, effort: bool = True) -> _Template:
    """sensor_msgs/JointState, frame_id '': ``position``, ``velocity`` (and ``effort``)."""
    writer = _Writer()
    writer.header('')
    writer.strings(names)
    writer.doubles('position', len(names))
    writer.doubles('velocity', len(names))
    writer.doubles('effort', len(names) if effort else 0)
    return _Template(writer)


class WrenchStampedMessages:
    """
    The node's joint wrenches: WrenchStamped of several frames, one stamp.

    geometry_msgs/WrenchStamped of several frames (frame ids of one length), one stamp:
    the node's 30 joint wrenches, written as one array of rows (one copy for all 30).
    """

    def __init__(self, frame_ids):
        heads = []
        for frame in frame_ids:
            writer = _Writer()
            writer.header(frame)
            writer.fixed_doubles('wrench', 6)
            heads.append(bytes(writer.data[:writer.fields['wrench'][0]]))
        if len({len(head) for head in heads}) != 1:
            raise ValueError('WrenchStampedMessages needs frame ids of one length')
        layout = np.dtype([('encapsulation', 'V4'), ('sec', '<i4'), ('nanosec', '<u4'),
                           ('frame_id', f'V{len(heads[0]) - 12}'), ('wrench', '<f8', (6,))])
        self._rows = np.frombuffer(b''.join(head + bytes(48) for head in heads), layout).copy()

    def serialized(self, stamp_ns: int, wrenches) -> list:
        """
        Return one message per frame.

        One message per frame: header.stamp = stamp_ns, wrench = row k of ``wrenches``
        (n, 6): force x, y, z, torque x, y, z.
        """
        rows = self._rows
        rows['sec'], rows['nanosec'] = divmod(stamp_ns, NS)
        rows['wrench'] = wrenches
        data, size = rows.tobytes(), rows.itemsize
        return [data[k:k + size] for k in range(0, len(data), size)]


_TRAJECTORY_POINT = np.dtype([
    ('positions_count', '<u4'), ('pad0', 'V4'), ('positions', '<f8', 6),
    ('velocities_count', '<u4'), ('pad1', 'V4'), ('velocities', '<f8', 6),
    ('accelerations_count', '<u4'), ('pad2', 'V4'), ('accelerations', '<f8', 6),
    ('effort_count', '<u4'), ('pad3', 'V4'), ('effort', '<f8', 6),
    ('sec', '<i4'), ('nanosec', '<u4')])


class JointTrajectoryMessage:
    """
    A trajectory_msgs/JointTrajectory of six joints, written from arrays.

    trajectory_msgs/JointTrajectory of six joints, frame_id '': every point has positions,
    velocities, accelerations and effort of the six, and time_from_start.
    """

    def __init__(self, joint_names):
        if len(joint_names) != 6:
            raise ValueError('JointTrajectoryMessage is laid out for six joints')
        writer = _Writer()
        writer.header('')
        writer.strings(joint_names)
        writer._align(4)
        self._head = writer.data
        self._stamp = writer.fields['stamp']
        if (len(self._head) + 4 - 4) % 8:       # the points must start 8-aligned
            raise ValueError('joint names that misalign the points')
        # The message is written into one buffer kept between calls, its padding and counts
        # written once: a fresh buffer of a long trajectory costs its page faults each time,
        # and the bytes are made while the GIL is held.
        self._buffer = bytearray()
        self._points = np.zeros(0, _TRAJECTORY_POINT)
        self._room(64)

    def _room(self, count: int):
        if count <= len(self._points):
            return
        start = len(self._head) + _U32.size
        self._points = None                     # releases the old buffer's export
        self._buffer = bytearray(start + count * _TRAJECTORY_POINT.itemsize)
        self._points = np.frombuffer(self._buffer, _TRAJECTORY_POINT, offset=start)
        for name in ('positions', 'velocities', 'accelerations', 'effort'):
            self._points[name + '_count'] = 6

    def serialized(self, stamp_ns: int, positions, velocities, accelerations, effort,
                   times) -> bytes:
        """Points k = 0…N−1 from rows k of the (N, 6) arrays, times (N, 2): sec, nanosec."""
        count = len(times)
        self._room(count)
        head = self._head
        _STAMP.pack_into(head, self._stamp, *divmod(stamp_ns, NS))
        buffer, start = self._buffer, len(head)
        buffer[:start] = head
        _U32.pack_into(buffer, start, count)
        points = self._points[:count]
        for name, values in (('positions', positions), ('velocities', velocities),
                             ('accelerations', accelerations), ('effort', effort)):
            points[name] = values
        points['sec'], points['nanosec'] = times[:, 0], times[:, 1]
        end = start + _U32.size + count * _TRAJECTORY_POINT.itemsize
        return memoryview(buffer)[:end].tobytes()
