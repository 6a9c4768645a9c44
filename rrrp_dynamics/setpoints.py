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
and the core's own reasons.  Messages come decoded (``cdr.decode``: ``Input``,
``MultiDOFInput``), by the node from the wire and by the offline replay from a bag.

The one-message form (``setpoint``, trajectory_msgs/MultiDOFJointTrajectory): a message
of one point is one setpoint, checked like a pose with the twist and acceleration of the
same point (``SetpointStream.setpoint``): header.frame_id (``wrong_frame``),
``joint_names`` = [platform joint] (``wrong_joint``), one transform and zero or one
velocity and acceleration (``mismatched_lengths``), then as a pose; missing
velocities/accelerations are ``missing_motion`` (zero with ``missing_motion zero``).  A
message of N ≠ 1 points is a planned trajectory (``SetpointStream.trajectory``): every point
is checked the same way, stamped header.stamp + time_from_start, with the newest wrench (its
age taken at header.stamp) for every point, and the whole trajectory is computed in one batch
or rejected under one reason naming the first bad point (``TRAJECTORY_REASONS`` beyond the
setpoint's); it leaves the stream's warm starts and stamps alone.

Core (no ROS): imports ``contract``, ``cdr``, ``errors``, ``rotation``, ``dynamics``; used
by ``node`` and by the offline replay (``replay``).
"""
from __future__ import annotations

# Input, MultiDOFInput, the names and the reasons are the contract's (``cdr``, ``contract``);
# they are imported here under their old names too.
from .cdr import Input, MultiDOFInput  # noqa: F401
from .cdr_fallback import (accel_input, multi_dof_input, pose_input,  # noqa: F401
                           stamp_ns, twist_input, wrench_input)
from .contract import (ACTUATOR_NAMES, DEFAULT_INPUT_TIMEOUT,  # noqa: F401
                       DEFAULT_MAX_TRAJECTORY_POINTS, JOINT_STATE_NAMES,
                       MISSING_MOTION_POLICIES, MOTOR_NAMES, NS, STREAM_REASONS,
                       SYNC_POLICIES, TRAJECTORY_REASONS, WRENCH_JOINTS)
from .contract import PLATFORM_JOINT as DEFAULT_PLATFORM_JOINT  # noqa: F401

#: sync_policy exact: at most this many stamps are buffered per input.
EXACT_BUFFER_LIMIT = 64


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
