"""
The node's topic contract without ROS.

The node's topic contract without ROS: input messages → setpoints → the core, and the
names of its outputs.

``SetpointStream`` is what ``inverse_dynamics_node`` does with its four input topics, and
what an offline bag replay does with the same messages, so that both give the same outputs:

- every pose is one setpoint: it is computed, or rejected under exactly one reason;
- ``sync_policy latest``: a pose is computed with the newest twist, acceleration and wrench;
  ``exact``: only when a pose, a twist and an acceleration of the same stamp have arrived
  (the wrench is the newest one, as in ``latest``);
- a twist/acceleration missing or more than ``input_timeout`` away from the pose's stamp
  rejects the setpoint (``missing_motion``, ``stale_motion``), or is taken as zero with
  ``missing_motion zero`` (``latest`` only); a stale wrench is dropped (no load);
- a pose stamp older than the last computed one is rejected (``stamp_regression``); in
  ``exact`` a repeated stamp too (``duplicate_stamp``).

Checks run in a fixed order, the first failure names the reason: the pose's frame,
finiteness and quaternion; its stamp; then, when the setpoint is computed, the twist's and
the acceleration's presence, age, frame and finiteness, the wrench's frame and finiteness,
and the core's own reasons.  Messages are read by attribute (``header.stamp.sec``,
``pose.position.x``, …), so rclpy messages and rosbags messages both work.

The one-message form (``setpoint``, trajectory_msgs/MultiDOFJointTrajectory, read by
``multi_dof_input``): a message of one point is one setpoint, checked like a pose with the
twist and acceleration of the same point (``SetpointStream.setpoint``): header.frame_id
(``wrong_frame``), ``joint_names`` = [platform joint] (``wrong_joint``), one transform and
zero or one velocity and acceleration (``mismatched_lengths``), then as a pose; missing
velocities/accelerations are ``missing_motion`` (zero with ``missing_motion zero``).  A
message of N ≠ 1 points is a planned trajectory (``SetpointStream.trajectory``): every point
is checked the same way, stamped header.stamp + time_from_start, with the newest wrench (its
age taken at header.stamp) for every point, and the whole trajectory is computed in one batch
or rejected under one reason naming the first bad point (``TRAJECTORY_REASONS`` beyond the
setpoint's); it leaves the stream's warm starts and stamps alone.

Core (no ROS): imports ``errors``, ``model``, ``rotation``, ``dynamics``; used by
``node`` and by the bag tools (``rosbag_io``, ``replay``).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .dynamics import JOINT_NUMBERS
from .model import N_LEGS

SYNC_POLICIES = ('latest', 'exact')
MISSING_MOTION_POLICIES = ('reject', 'zero')
#: sync_policy exact: at most this many stamps are buffered per input.
EXACT_BUFFER_LIMIT = 64
#: The node's default input_timeout (s).
DEFAULT_INPUT_TIMEOUT = 0.1
#: Reasons the stream itself rejects a setpoint for (the core adds its own).
STREAM_REASONS = ('wrong_frame', 'non_finite', 'bad_quaternion', 'stamp_regression',
                  'duplicate_stamp', 'missing_motion', 'stale_motion', 'wrench_frame',
                  'wrong_joint', 'mismatched_lengths', 'malformed_message')
#: Reasons a whole trajectory is rejected for, beyond those of a bad point.
TRAJECTORY_REASONS = ('empty_trajectory', 'too_many_points', 'unordered_time')
#: The node's default max_trajectory_points and platform_joint_name.
DEFAULT_MAX_TRAJECTORY_POINTS = 10_000
DEFAULT_PLATFORM_JOINT = 'platform'
NS = 1_000_000_000

#: Output names: actuator_efforts, joint_states, and the (leg, joint) of the 30 joint-wrench
#: topics in the order of DynamicsResult.joint_wrenches.
ACTUATOR_NAMES = tuple(f'leg{j}_actuator' for j in range(1, N_LEGS + 1))
#: Output names of motor_efforts (with a drive in the model, issue 12).
MOTOR_NAMES = tuple(f'leg{j}_motor' for j in range(1, N_LEGS + 1))
JOINT_STATE_NAMES = tuple(f'leg{j}_joint{i}' for j in range(1, N_LEGS + 1) for i in range(1, 7))
WRENCH_JOINTS = tuple((j, i) for j in range(1, N_LEGS + 1) for i in JOINT_NUMBERS)


@dataclass(frozen=True)
class Input:
    """One input message as plain values."""

    stamp: int            # header.stamp (ns)
    frame_id: str
    values: tuple         # pose: (px, py, pz, qx, qy, qz, qw); twist/accel/wrench: 6 numbers


def stamp_ns(stamp) -> int:
    return stamp.sec * NS + stamp.nanosec


def pose_input(msg) -> Input:
    p, o = msg.pose.position, msg.pose.orientation
    return Input(stamp_ns(msg.header.stamp), msg.header.frame_id,
                 (p.x, p.y, p.z, o.x, o.y, o.z, o.w))


def twist_input(msg) -> Input:
    lin, ang = msg.twist.linear, msg.twist.angular
    return Input(stamp_ns(msg.header.stamp), msg.header.frame_id,
                 (lin.x, lin.y, lin.z, ang.x, ang.y, ang.z))


def accel_input(msg) -> Input:
    lin, ang = msg.accel.linear, msg.accel.angular
    return Input(stamp_ns(msg.header.stamp), msg.header.frame_id,
                 (lin.x, lin.y, lin.z, ang.x, ang.y, ang.z))


def wrench_input(msg) -> Input:
    f, m = msg.wrench.force, msg.wrench.torque
    return Input(stamp_ns(msg.header.stamp), msg.header.frame_id,
                 (f.x, f.y, f.z, m.x, m.y, m.z))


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


def multi_dof_input(msg) -> MultiDOFInput:
    """Read a MultiDOFJointTrajectory message (rclpy or rosbags) as a MultiDOFInput."""
    counts, times, rows = [], [], ([], [], [])
    for point in msg.points:
        counts.append((len(point.transforms), len(point.velocities), len(point.accelerations)))
        for t in point.transforms:
            p, o = t.translation, t.rotation
            rows[0].append((p.x, p.y, p.z, o.x, o.y, o.z, o.w))
        for kind, twists in ((1, point.velocities), (2, point.accelerations)):
            for v in twists:
                rows[kind].append((v.linear.x, v.linear.y, v.linear.z,
                                   v.angular.x, v.angular.y, v.angular.z))
        times.append((point.time_from_start.sec, point.time_from_start.nanosec))
    arrays = [np.array(r, float).reshape(-1, width) for r, width in zip(rows, (7, 6, 6))]
    return MultiDOFInput(stamp_ns(msg.header.stamp), msg.header.frame_id,
                         tuple(msg.joint_names), np.array(counts, np.int64).reshape(-1, 3),
                         *arrays, np.array(times, np.int64).reshape(-1, 2))


# ----- the stream: its modules, re-exported --------------------------------------------------
#: Names of the stream's modules (which import this one) that importers take from here.
_STREAM_NAMES = {'SetpointStream': 'stream', 'StreamCounters': 'counters',
                 'Computed': 'outcomes', 'Rejected': 'outcomes',
                 'TrajectoryComputed': 'outcomes', 'TrajectoryRequest': 'stream_trajectory'}


def __getattr__(name):
    """Return a name of the stream's modules, imported on first use (they import this one)."""
    if name not in _STREAM_NAMES:
        raise AttributeError(f'module {__name__!r} has no attribute {name!r}')
    from . import counters, outcomes, stream, stream_trajectory
    modules = {'stream': stream, 'counters': counters, 'outcomes': outcomes,
               'stream_trajectory': stream_trajectory}
    return getattr(modules[_STREAM_NAMES[name]], name)
