"""
The one wire path: CDR bytes of the node's messages decoded, and the templates re-exported.

The node subscribes its inputs raw (``raw=True``: the serialised bytes, no rclpy message),
and the offline replay reads the same bytes from a bag; both decode them with ``decode``.
The fast decoders here take plain CDR (XCDR1) little endian, as rmw_fastrtps writes it:

- a 4-byte encapsulation header: 0x00 0x01 (CDR_LE) and two option bytes;
- the fields in declaration order, each primitive aligned to its size (float64 to 8)
  relative to the first byte after the header;
- a string: uint32 length (counting its NUL), the bytes, the NUL;
- a sequence: uint32 count, then the elements (no alignment when it is empty).

Decoding reads a string the way rclpy does (a final NUL dropped, the text cut at the first
NUL, UTF-8 with replacement characters), so a decoded message equals rclpy's deserialisation
of it; a buffer that is not a well-formed message (truncated, a count beyond its end)
raises ``CdrError``.  Trailing bytes are ignored, as rclpy does.  Any other encapsulation
(big endian, XCDR2, parameter lists) goes to the caller's ``fallback``
(``cdr_fallback.Fallback``: the public deserialiser, then the message read by attribute);
without one, or an encapsulation id that is none of CDR's, it is a CdrError.

Outputs are written from the templates of ``cdr_templates`` (re-exported here): the bytes
rclpy publishes for the same message (test/test_cdr.py takes them off the wire), except
that the alignment padding is zero here: rclpy leaves whatever was in its buffer there.
(``serialize_message`` can differ from the wire: for a JointState with an empty ``effort``
it returns 4 bytes more, the alignment of the empty float64[].)

Core (no ROS): imports ``contract`` and ``cdr_templates``.
"""
from __future__ import annotations

from dataclasses import dataclass
import struct

import numpy as np

from .cdr_templates import (ENCAPSULATION, float64_multi_array,  # noqa: F401 — the templates
                            joint_state, JointTrajectoryMessage, one_point_setpoint, stamped,
                            WrenchStampedMessages)
from .contract import NS

_U32 = struct.Struct('<I')
_STAMP = struct.Struct('<iI')
_HEADER = struct.Struct('<iII')          # header.stamp.sec, .nanosec, frame_id length
_SIX = struct.Struct('<6d')
_SEVEN = struct.Struct('<7d')
#: A MultiDOFJointTrajectoryPoint with one transform, velocity and acceleration, starting at
#: an offset ≡ 0 (mod 8): counts, padding to the float64 values, time_from_start.
_REGULAR_POINT = np.dtype([('transforms', '<u4'), ('pad0', 'V4'), ('transform', '<f8', 7),
                           ('velocities', '<u4'), ('pad1', 'V4'), ('velocity', '<f8', 6),
                           ('accelerations', '<u4'), ('pad2', 'V4'), ('acceleration', '<f8', 6),
                           ('sec', '<i4'), ('nanosec', '<u4')])


def _one_point_struct(offset: int) -> struct.Struct:
    """
    Return the struct of a regular point (one transform, velocity, acceleration).

    A point with one transform, velocity and acceleration at ``offset`` (≡ 0 or 4 mod 8
    after the header): three counts with their values, time_from_start, as one struct.
    """
    layout, at = '<', offset
    for values in (7, 6, 6):
        layout += 'I'
        at += 4
        if (at - 4) % 8:
            layout += '4x'
            at += 4
        layout += f'{values}d'
        at += 8 * values
    return struct.Struct(layout + 'iI')


#: _one_point_struct by the alignment of the point's start (0 or 4 mod 8).
_ONE_POINT = {parity: _one_point_struct(4 + parity) for parity in (0, 4)}


_ONE_COUNTS = np.ones((1, 3), np.int64)
_ONE_COUNTS.flags.writeable = False


@dataclass(frozen=True)
class Input:
    """One stamped input message as plain values."""

    stamp: int            # header.stamp (ns)
    frame_id: str
    values: tuple         # pose: (px, py, pz, qx, qy, qz, qw); twist/accel/wrench: 6 numbers


@dataclass(frozen=True, eq=False)
class MultiDOFInput:
    """A trajectory_msgs/MultiDOFJointTrajectory as arrays (the points' lists concatenated)."""

    stamp: int                 # header.stamp (ns)
    frame_id: str
    joint_names: tuple
    counts: np.ndarray         # (N, 3) int: transforms, velocities, accelerations of each point
    transforms: np.ndarray     # (Σ, 7) translation x, y, z, rotation x, y, z, w
    velocities: np.ndarray     # (Σ, 6) linear, angular
    accelerations: np.ndarray  # (Σ, 6) linear, angular
    times: np.ndarray          # (N, 2) int: time_from_start sec, nanosec


class CdrError(ValueError):
    """A buffer that is not a well-formed message of the expected type."""

    reason = 'malformed_message'


#: Encapsulation ids (RTPS 2.5 §10.5) that are CDR but not this module's CDR_LE (0x0001):
#: CDR_BE, PL_CDR_BE/LE, CDR2_BE/LE, D_CDR2_BE/LE, PL_CDR2_BE/LE.  They go to the fallback.
_CDR_LE = b'\x00\x01'
OTHER_ENCAPSULATIONS = {0x00: 'CDR_BE', 0x02: 'PL_CDR_BE', 0x03: 'PL_CDR_LE',
                        0x06: 'CDR2_BE', 0x07: 'CDR2_LE', 0x08: 'D_CDR2_BE',
                        0x09: 'D_CDR2_LE', 0x0a: 'PL_CDR2_BE', 0x0b: 'PL_CDR2_LE'}


def decode(kind: str, buf, fallback=None):
    """
    Decode the raw input message of ``kind`` (a key of contract.INPUTS): Input/MultiDOFInput.

    The one choice between the fast decoders and the public path, for the node and the
    offline replay alike.  Plain little-endian CDR is decoded here (a malformed buffer is a
    CdrError).  Another CDR encapsulation goes to ``fallback(kind, buf)`` (a
    ``cdr_fallback.Fallback``: the public deserialiser, warning once); whatever it cannot
    read is a CdrError too, as is a buffer that is not CDR at all.
    """
    if buf[:2] == _CDR_LE:
        return DECODERS[kind](buf)
    if len(buf) >= 4 and buf[0] == 0:
        name = OTHER_ENCAPSULATIONS.get(buf[1])
        if name is not None and fallback is not None:
            try:
                return fallback(kind, buf, name)
            except Exception as err:   # noqa: BLE001 — whatever the deserialiser raises
                raise CdrError(f'{name} message not readable: {err}') from None
    raise CdrError(f'not little-endian plain CDR (encapsulation {bytes(buf[:4]).hex()}, '
                   'expected 0001....)' + ('' if fallback is None else ', nor another CDR'))


def _align(offset: int, size: int) -> int:
    """Offset aligned to ``size`` relative to the end of the encapsulation header."""
    return offset + (4 - offset) % size


def _need(buf, end: int, what: str):
    if end > len(buf):
        raise CdrError(f'{len(buf)}-byte message ends inside {what} (needs {end} bytes)')


def _begin(buf):
    """Check the encapsulation; (stamp ns, frame_id, offset after the header)."""
    if len(buf) < 4 or buf[0] != 0 or buf[1] != 1:
        raise CdrError(f'not little-endian plain CDR (encapsulation {bytes(buf[:4]).hex()}, '
                       'expected 0001....)')
    _need(buf, 16, 'header')
    sec, nanosec, _ = _HEADER.unpack_from(buf, 4)
    frame_id, offset = _string(buf, 12, 'header.frame_id')
    return sec * NS + nanosec, frame_id, offset


def _string(buf, offset: int, what: str):
    """(text, offset after) of the string at ``offset`` (rclpy's reading: see the module)."""
    offset = _align(offset, 4)
    _need(buf, offset + 4, what)
    (length,) = _U32.unpack_from(buf, offset)
    end = offset + 4 + length
    _need(buf, end, what)
    raw = bytes(buf[offset + 4:end])
    cut = raw.find(0)
    return (raw if cut < 0 else raw[:cut]).decode('utf-8', 'replace'), end


def _stamped(buf, values: struct.Struct, what: str) -> Input:
    stamp, frame_id, offset = _begin(buf)
    offset = _align(offset, 8)
    _need(buf, offset + values.size, what)
    return Input(stamp, frame_id, values.unpack_from(buf, offset))


def pose_stamped(buf) -> Input:
    """geometry_msgs/PoseStamped → Input (px, py, pz, qx, qy, qz, qw)."""
    return _stamped(buf, _SEVEN, 'pose')


def twist_stamped(buf) -> Input:
    """geometry_msgs/TwistStamped → Input (linear, angular)."""
    return _stamped(buf, _SIX, 'twist')


def accel_stamped(buf) -> Input:
    """geometry_msgs/AccelStamped → Input (linear, angular)."""
    return _stamped(buf, _SIX, 'accel')


def wrench_stamped(buf) -> Input:
    """geometry_msgs/WrenchStamped → Input (force, torque)."""
    return _stamped(buf, _SIX, 'wrench')


def multi_dof_joint_trajectory(buf) -> MultiDOFInput:
    """trajectory_msgs/MultiDOFJointTrajectory → MultiDOFInput (every point, as arrays)."""
    stamp, frame_id, offset = _begin(buf)
    count, offset = _count(buf, offset, 4, 'joint_names')
    names = []
    for _ in range(count):
        name, offset = _string(buf, offset, 'joint_names')
        names.append(name)
    points, offset = _count(buf, offset, 20, 'points')
    if points == 1:                            # the usual setpoint: one unpack
        one = _ONE_POINT[(offset - 4) % 8]
        if offset + one.size <= len(buf):
            v = one.unpack_from(buf, offset)
            if v[0] == v[8] == v[15] == 1:
                return MultiDOFInput(stamp, frame_id, tuple(names), _ONE_COUNTS,
                                     np.array([v[1:8]]), np.array([v[9:15]]),
                                     np.array([v[16:22]]), np.array([v[22:]], np.int64))
    counts = np.empty((points, 3), np.int64)
    times = np.empty((points, 2), np.int64)
    parts = ([], [], [])                       # transforms, velocities, accelerations
    k = 0
    while k < points:
        if (offset - 4) % 8 == 0:              # a run of regular points: one array view
            run = _regular_run(buf, offset, points - k)
            if run is not None and len(run):
                end = k + len(run)
                counts[k:end] = 1
                times[k:end, 0], times[k:end, 1] = run['sec'], run['nanosec']
                for part, field in zip(parts, ('transform', 'velocity', 'acceleration')):
                    part.append(run[field])
                k, offset = end, offset + len(run) * _REGULAR_POINT.itemsize
                continue
        for j, (values, what) in enumerate(((_SEVEN, 'transforms'), (_SIX, 'velocities'),
                                            (_SIX, 'accelerations'))):
            n, offset = _count(buf, offset, values.size, f'points[{k}].{what}')
            counts[k, j] = n
            if n:
                offset = _align(offset, 8)
                _need(buf, offset + values.size * n, f'points[{k}].{what}')
                for _ in range(n):
                    parts[j].append(values.unpack_from(buf, offset))
                    offset += values.size
        offset = _align(offset, 4)
        _need(buf, offset + 8, f'points[{k}].time_from_start')
        times[k] = _STAMP.unpack_from(buf, offset)
        offset += 8
        k += 1
    arrays = [_rows(part, width) for part, width in zip(parts, (7, 6, 6))]
    return MultiDOFInput(stamp, frame_id, tuple(names), counts, *arrays, times)


def _rows(part: list, width: int) -> np.ndarray:
    """(Σ, width) float64 of decoded tuples and views of regular runs, in order."""
    if not part:
        return np.empty((0, width))
    if len(part) == 1:
        return np.array(part, float).reshape(-1, width)
    return np.concatenate([np.array(p, float).reshape(-1, width) for p in part])


def _count(buf, offset: int, element_size: int, what: str):
    """(count, offset after) of a sequence whose elements take ≥ element_size bytes."""
    offset = _align(offset, 4)
    _need(buf, offset + 4, what)
    (count,) = _U32.unpack_from(buf, offset)
    if count * element_size > len(buf) - offset - 4:
        raise CdrError(f'{what}: {count} elements cannot fit in the {len(buf)}-byte message')
    return count, offset + 4


def _regular_run(buf, offset: int, most: int):
    """Return the longest run (≤ most) of regular points at ``offset``, or None."""
    fit = min(most, (len(buf) - offset) // _REGULAR_POINT.itemsize)
    if fit <= 0:
        return None
    view = np.frombuffer(buf, _REGULAR_POINT, fit, offset)
    regular = (view['transforms'] == 1) & (view['velocities'] == 1) & (view['accelerations'] == 1)
    return view[:fit if regular.all() else int(np.argmin(regular))]


#: The fast decoder of each input kind (contract.INPUTS).
DECODERS = {'pose': pose_stamped, 'twist': twist_stamped, 'accel': accel_stamped,
            'wrench': wrench_stamped, 'setpoint': multi_dof_joint_trajectory}
