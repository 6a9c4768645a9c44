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

from collections import Counter, OrderedDict
from dataclasses import dataclass, field
import math

import numpy as np

# Input, MultiDOFInput, the names and the reasons are the contract's (``cdr``, ``contract``);
# they are imported here under their old names too.
from .cdr import Input, MultiDOFInput
from .cdr_fallback import (accel_input, multi_dof_input, pose_input,  # noqa: F401
                           stamp_ns, twist_input, wrench_input)
from .contract import (ACTUATOR_NAMES, DEFAULT_INPUT_TIMEOUT,  # noqa: F401
                       DEFAULT_MAX_TRAJECTORY_POINTS, JOINT_STATE_NAMES,
                       MISSING_MOTION_POLICIES, MOTOR_NAMES, NS, STREAM_REASONS,
                       SYNC_POLICIES, TRAJECTORY_REASONS, WRENCH_JOINTS)
from .contract import PLATFORM_JOINT as DEFAULT_PLATFORM_JOINT
from .dynamics import BatchResult, DynamicsResult, InverseDynamics
from .errors import SetpointError
from .rotation import QUATERNION_NORM_TOLERANCE, quaternion_to_matrix

#: sync_policy exact: at most this many stamps are buffered per input.
EXACT_BUFFER_LIMIT = 64


@dataclass(frozen=True)
class Computed:
    stamp: int
    result: DynamicsResult
    ages: dict            # 'twist'/'accel'/'wrench' → pose stamp − input stamp (ns) or None


@dataclass(frozen=True)
class Rejected:
    stamp: int
    reason: str
    message: str


@dataclass(frozen=True)
class TrajectoryComputed:
    stamp: int
    result: BatchResult        # per point: forces, q, q̇, q̈
    times: np.ndarray          # (N, 2) time_from_start sec, nanosec, as received
    wrench_age: int | None     # header.stamp − wrench stamp (ns), None: no load


@dataclass
class StreamCounters:
    computed: int = 0
    rejected: Counter = field(default_factory=Counter)   # by reason
    received: Counter = field(default_factory=Counter)   # by input: pose, twist, accel, wrench
    motion_zeroed: int = 0       # computed setpoints (trajectory points) whose twist and/or
    #                              accel was taken as zero (missing_motion zero): once each
    wrench_dropped: int = 0      # stale wrenches dropped
    ignored_inputs: int = 0      # exact: twists/accels for stamps already past or overflowing
    trajectories: int = 0        # trajectories computed
    malformed: Counter = field(default_factory=Counter)  # undecodable messages, by input
    trajectory_rejected: Counter = field(default_factory=Counter)   # by reason


class SetpointStream:
    """One stream of setpoints through one InverseDynamics (whose warm starts it keeps)."""

    def __init__(self, dynamics: InverseDynamics, sync_policy: str = 'latest',
                 missing_motion: str = 'reject', input_timeout: float = DEFAULT_INPUT_TIMEOUT,
                 base_frame: str = 'base', platform_frame: str = 'platform',
                 platform_joint: str = DEFAULT_PLATFORM_JOINT,
                 max_trajectory_points: int = DEFAULT_MAX_TRAJECTORY_POINTS):
        self.dynamics = dynamics
        self.base_frame, self.platform_frame = base_frame, platform_frame
        self.platform_joint = platform_joint
        self.max_trajectory_points = max_trajectory_points
        #: Trajectories get a core of their own: the stream's warm starts stay undisturbed.
        self.trajectory_dynamics = None
        self.counters = StreamCounters()
        self.last_stamp = None                    # stamp of the last computed setpoint
        self._newest = {'twist': None, 'accel': None, 'wrench': None}
        self._pending = {'pose': OrderedDict(), 'twist': OrderedDict(), 'accel': OrderedDict()}
        self._exact_newest = None
        self.configure(sync_policy, missing_motion, input_timeout)

    # ----- configuration -------------------------------------------------------------
    def configure(self, sync_policy: str, missing_motion: str, input_timeout: float) -> list:
        """Change the policies; leaving ``exact`` rejects the poses still waiting."""
        if sync_policy not in SYNC_POLICIES:
            raise ValueError(f'sync_policy must be one of {SYNC_POLICIES}, got {sync_policy!r}')
        if missing_motion not in MISSING_MOTION_POLICIES:
            raise ValueError(f'missing_motion must be one of {MISSING_MOTION_POLICIES}, '
                             f'got {missing_motion!r}')
        if not (math.isfinite(input_timeout) and input_timeout > 0):
            raise ValueError(f'input_timeout must be > 0 s, got {input_timeout!r}')
        outcomes = []
        if getattr(self, 'sync_policy', sync_policy) != sync_policy:
            outcomes = self._flush_exact(f'sync_policy changed to {sync_policy}')
        self.sync_policy, self.missing_motion = sync_policy, missing_motion
        self.timeout = round(input_timeout * NS)
        return outcomes

    @property
    def exact(self) -> bool:
        return self.sync_policy == 'exact'

    @property
    def pending_setpoints(self) -> int:
        """exact: poses waiting for their twist/accel."""
        return len(self._pending['pose'])

    # ----- inputs --------------------------------------------------------------------------
    def twist(self, item: Input) -> list:
        return self._motion_input('twist', item)

    def accel(self, item: Input) -> list:
        return self._motion_input('accel', item)

    def wrench(self, item: Input) -> list:
        self.counters.received['wrench'] += 1
        self._newest['wrench'] = item
        return []

    def pose(self, item: Input) -> list:
        """
        Take one pose: one setpoint.

        One setpoint: the outcomes it completes (in exact mode maybe none yet, or some
        older ones it makes impossible).
        """
        self.counters.received['pose'] += 1
        try:
            position, orientation = self._pose_arrays(item)
            self._check_stamp(item.stamp)
        except SetpointError as err:
            return [self._reject(item.stamp, err.reason, str(err))]
        if not self.exact:
            return [self._compute(item.stamp, position, orientation, self._newest['twist'],
                                  self._newest['accel'])]
        outcomes = []
        poses = self._pending['pose']
        _insert_sorted(poses, item.stamp, (position, orientation))
        if len(poses) > EXACT_BUFFER_LIMIT:
            oldest, _ = poses.popitem(last=False)
            outcomes.append(self._reject(oldest, 'missing_motion',
                                         f'more than {EXACT_BUFFER_LIMIT} setpoints waiting '
                                         'for their twist/accel'))
        return outcomes + self._exact_progress(item.stamp)

    def malformed(self, kind: str, message: str) -> list:
        """
        Count a message that could not be decoded.

        A message of input ``kind`` that could not be decoded: counted; a pose or setpoint
        message is a rejected setpoint (``malformed_message``), a twist, acceleration or
        wrench is ignored (the newest one stays).
        """
        self.counters.received[kind] += 1
        self.counters.malformed[kind] += 1
        if kind in ('pose', 'setpoint'):
            return [self._reject(None, 'malformed_message', f'{kind}: {message}')]
        return []

    def setpoint(self, item: MultiDOFInput) -> list:
        """
        Take a ``setpoint`` message of one point: one setpoint.

        A ``setpoint`` message of one point: one setpoint, checked and computed like a pose
        with the point's own twist and acceleration (the newest wrench).
        """
        self.counters.received['setpoint'] += 1
        stamp, what = item.stamp, 'setpoint'
        try:
            self._check_message(item, what)
            position, orientation = self._pose_values(tuple(item.transforms[0].tolist()), what)
            self._check_stamp(stamp, what)
        except SetpointError as err:
            return [self._reject(stamp, err.reason, str(err))]
        velocities, accelerations = item.counts[0, 1:].tolist()
        twist = (Input(stamp, item.frame_id, tuple(item.velocities[0].tolist()))
                 if velocities else None)
        accel = (Input(stamp, item.frame_id, tuple(item.accelerations[0].tolist()))
                 if accelerations else None)
        # exact: pending four-topic poses older than this stamp can no longer be published.
        outcomes = self._evict(stamp, 'a newer setpoint message was computed') if self.exact \
            else []
        outcomes.append(self._compute(stamp, position, orientation, twist, accel,
                                      missing='setpoint has no {}'))
        return outcomes

    def trajectory(self, item: MultiDOFInput):
        """
        Take a ``setpoint`` message of N ≠ 1 points: a trajectory.

        A ``setpoint`` message of N ≠ 1 points: a TrajectoryComputed, or a Rejected whose
        message names the first bad point.  Counted in counters.trajectories /
        trajectory_rejected, not as setpoints.
        """
        self.counters.received['trajectory'] += 1
        try:
            outcome = self._trajectory(item)
        except SetpointError as err:
            self.counters.trajectory_rejected[err.reason] += 1
            return Rejected(item.stamp, err.reason, str(err))
        self.counters.trajectories += 1
        return outcome

    def _trajectory(self, item: MultiDOFInput) -> TrajectoryComputed:
        count, what = len(item.counts), 'setpoint trajectory'
        if count == 0:
            raise SetpointError(f'{what} has no points', 'empty_trajectory')
        if count > self.max_trajectory_points:
            raise SetpointError(f'{what} has {count} points, more than max_trajectory_points '
                                f'{self.max_trajectory_points}', 'too_many_points')
        self._check_message(item, what)
        times = item.times[:, 0] * NS + item.times[:, 1]
        unordered = np.diff(times) <= 0
        if unordered.any():
            k = int(np.argmax(unordered)) + 1
            raise SetpointError(f'{_point(item, k)}time_from_start {times[k] / NS:.9f} s is not '
                                f'after that of point {k - 1} ({times[k - 1] / NS:.9f} s)',
                                'unordered_time')
        poses = item.transforms
        twists = self._trajectory_motion(item, 1, item.velocities)
        accels = self._trajectory_motion(item, 2, item.accelerations)
        bad = [_non_finite_rows(poses), _bad_norms(poses)]
        bad += [_non_finite_rows(twists), _non_finite_rows(accels)]
        if not self._zero_missing():
            bad += [np.flatnonzero(item.counts[:, 1:].min(axis=1) == 0)]
        first = min((int(rows[0]) for rows in bad if len(rows)), default=None)
        if first is not None:                      # raises: the first bad point's reason
            self._check_point(item, first, twists[first], accels[first])
        rotations = quaternion_to_matrix(poses[:, 3:])
        wrench, age = self._wrench_vector(item.stamp, rotations, drop=False)
        if wrench is not None and wrench.ndim == 1:
            wrench = np.broadcast_to(wrench, (count, 6))
        dynamics = self._trajectory_core()
        try:
            result = dynamics.solve_batch(poses[:, :3], rotations, twists, accels, wrench)
        except SetpointError as err:               # the core names the first bad row
            row = getattr(err, 'row', None)
            prefix = 'setpoint trajectory: ' if row is None else _point(item, row)
            raise SetpointError(f'{prefix}{err}', err.reason) from None
        arrays = (result.actuator_forces, result.q, result.qd, result.qdd)
        if not all(np.isfinite(a).all() for a in arrays):
            raise SetpointError('setpoint trajectory: the core returned a non-finite value',
                                'non_finite_result')
        if self._zero_missing():
            self.counters.motion_zeroed += int(np.count_nonzero(
                (item.counts[:, 1:] == 0).any(axis=1)))
        return TrajectoryComputed(item.stamp, result, item.times, age)

    def _trajectory_motion(self, item, column, values):
        """(N, 6) twists or accelerations of every point, zero where a point has none."""
        present = item.counts[:, column] == 1
        if present.all():
            return values
        full = np.zeros((len(present), 6))
        full[present] = values
        return full

    def _check_point(self, item, k, twist, accel):
        """Point k's checks in the order of a single setpoint (raises the first failing)."""
        what = _point(item, k)
        self._pose_values(tuple(item.transforms[k].tolist()), what + 'pose')
        for column, name, values in ((1, 'velocities', twist), (2, 'accelerations', accel)):
            if item.counts[k, column] == 0 and not self._zero_missing():
                raise SetpointError(f'{what}no {name}', 'missing_motion')
            if not np.isfinite(values).all():
                raise SetpointError(f'{what}{name} has a non-finite value: {values.tolist()}',
                                    'non_finite')

    def _trajectory_core(self) -> InverseDynamics:
        """
        Return the trajectories' own core, its warm starts forgotten.

        The trajectories' own core (made on first use like the stream's), warm starts
        forgotten: every trajectory starts afresh and is warm-started along its points.
        """
        if self.trajectory_dynamics is None:
            dyn = self.dynamics
            self.trajectory_dynamics = InverseDynamics(
                dyn.model, formulation=dyn.formulation, solver=dyn.solver, rtol=dyn.rtol,
                gravity=dyn.gravity, max_actuator_force=dyn.max_actuator_force,
                max_motor_torque=dyn.max_motor_torque)
        self.trajectory_dynamics.rtol = self.dynamics.rtol
        self.trajectory_dynamics.reset()
        return self.trajectory_dynamics

    def _motion_input(self, kind: str, item: Input) -> list:
        self.counters.received[kind] += 1
        self._newest[kind] = item
        if not self.exact:
            return []
        if self.last_stamp is not None and item.stamp <= self.last_stamp:
            self.counters.ignored_inputs += 1          # its setpoint is computed or past
            return []
        buffer = self._pending[kind]
        _insert_sorted(buffer, item.stamp, item)
        if len(buffer) > EXACT_BUFFER_LIMIT:
            buffer.popitem(last=False)
            self.counters.ignored_inputs += 1
        return self._exact_progress(item.stamp)

    # ----- sync_policy exact ------------------------------------------------------------------
    def _exact_progress(self, stamp: int) -> list:
        """Compute the set of ``stamp`` if complete, then drop what can no longer match."""
        if self._exact_newest is None or stamp > self._exact_newest:
            self._exact_newest = stamp
        outcomes = []
        if all(stamp in buffer for buffer in self._pending.values()):
            position, orientation = self._pending['pose'].pop(stamp)
            twist, accel = self._pending['twist'].pop(stamp), self._pending['accel'].pop(stamp)
            # Older setpoints can no longer be computed (their outputs would regress).
            outcomes += self._evict(stamp, 'a newer setpoint was complete first')
            outcomes.append(self._compute(stamp, position, orientation, twist, accel))
        outcomes += self._evict(self._exact_newest - self.timeout,
                                f'its twist/accel did not arrive within input_timeout '
                                f'{self.timeout / NS:g} s')
        return outcomes

    def _evict(self, before: int, why: str) -> list:
        """Reject pending poses and drop pending twists/accels with stamps < before."""
        outcomes = []
        for kind, buffer in self._pending.items():
            while buffer and next(iter(buffer)) < before:
                oldest, _ = buffer.popitem(last=False)
                if kind == 'pose':
                    outcomes.append(self._reject(
                        oldest, 'missing_motion',
                        f'setpoint {oldest / NS:.9f} s: {why} (sync_policy exact)'))
        return outcomes

    def _flush_exact(self, why: str) -> list:
        outcomes = [self._reject(stamp, 'missing_motion', why)
                    for stamp in self._pending['pose']]
        for buffer in self._pending.values():
            buffer.clear()
        self._exact_newest = None
        return outcomes

    # ----- validation -----------------------------------------------------------------------
    def _check_frame(self, frame_id: str, what: str):
        if frame_id != self.base_frame:
            raise SetpointError(f'{what} frame_id {frame_id!r} is not the base frame '
                                f'{self.base_frame!r}', 'wrong_frame')

    def _pose_arrays(self, item: Input, what: str = 'pose_setpoint'):
        self._check_frame(item.frame_id, what)
        return self._pose_values(item.values, what)

    def _pose_values(self, values, what: str):
        if not all(map(math.isfinite, values)):
            raise SetpointError(f'{what} has a non-finite value: {list(values)}', 'non_finite')
        qx, qy, qz, qw = values[3:]
        norm = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
        if abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE:
            raise SetpointError(f'{what} quaternion norm is {norm:.9g}, not 1 '
                                f'(tolerance {QUATERNION_NORM_TOLERANCE:g})', 'bad_quaternion')
        return np.array(values[:3]), np.array(values[3:])     # position, quaternion

    def _check_stamp(self, stamp: int, what: str = 'pose_setpoint'):
        last = self.last_stamp
        if last is None:
            return
        if stamp < last:
            raise SetpointError(f'{what} stamp {stamp / NS:.9f} s is older than the '
                                f'last computed one {last / NS:.9f} s', 'stamp_regression')
        if self.exact and (stamp == last or stamp in self._pending['pose']):
            raise SetpointError(f'{what} stamp {stamp / NS:.9f} s repeated '
                                '(sync_policy exact)', 'duplicate_stamp')

    def _check_message(self, item: MultiDOFInput, what: str):
        """Frame, joint names and the lengths of every point of a setpoint message."""
        self._check_frame(item.frame_id, what)
        if item.joint_names != (self.platform_joint,):
            raise SetpointError(f'{what} joint_names {list(item.joint_names)} is not '
                                f'[{self.platform_joint!r}]', 'wrong_joint')
        counts = item.counts
        bad = (counts[:, 0] != 1) | (counts[:, 1] > 1) | (counts[:, 2] > 1)
        if bad.any():
            k = int(np.argmax(bad))
            transforms, velocities, accelerations = counts[k].tolist()
            raise SetpointError(
                f'{_point(item, k)}{transforms} transforms, {velocities} velocities, '
                f'{accelerations} accelerations (one transform, zero or one velocity and '
                'acceleration for the one joint)', 'mismatched_lengths')

    def _zero_missing(self) -> bool:
        return self.missing_motion == 'zero' and not self.exact

    def _motion_vector(self, name: str, item: Input | None, stamp: int,
                       missing: str | None = None):
        """
        Return (v, ω) or (a, α) for the pose of ``stamp``, its age, whether taken as zero.

        The age is in ns (None: no input); zero with missing_motion zero.
        """
        zero = self._zero_missing()
        if item is None:
            if zero:
                return np.zeros(6), None, True
            raise SetpointError(missing or f'no {name}_setpoint received yet', 'missing_motion')
        age = stamp - item.stamp
        if abs(age) > self.timeout:
            if zero:
                return np.zeros(6), age, True
            raise SetpointError(f'{name}_setpoint stamp is {age / NS:.6g} s from the pose '
                                f'stamp (input_timeout {self.timeout / NS:g} s)',
                                'stale_motion')
        if item.frame_id != self.base_frame:
            raise SetpointError(f'{name}_setpoint frame_id {item.frame_id!r} is not the base '
                                f'frame {self.base_frame!r}', 'wrong_frame')
        if not all(map(math.isfinite, item.values)):
            raise SetpointError(f'{name}_setpoint has a non-finite value: {list(item.values)}',
                                'non_finite')
        return np.array(item.values), age, False

    def _wrench_vector(self, stamp: int, orientation, drop: bool = True):
        """
        Return the wrench ON the platform in B for the pose of ``stamp``.

        The wrench ON the platform in B for the pose of ``stamp`` (None: no load): of the
        orientation (a quaternion), or of the poses of rotations (N, 3, 3).  A stale wrench
        gives no load, and is dropped (forgotten and counted) with ``drop``.
        """
        item = self._newest['wrench']
        if item is None:
            return None, None
        age = stamp - item.stamp
        if abs(age) > self.timeout:
            if drop:
                self._newest['wrench'] = None
                self.counters.wrench_dropped += 1
            return None, age
        if item.frame_id not in (self.base_frame, self.platform_frame):
            raise SetpointError(f'external_wrench frame_id {item.frame_id!r} is neither the '
                                f'base frame {self.base_frame!r} nor the platform frame '
                                f'{self.platform_frame!r}', 'wrench_frame')
        if not all(map(math.isfinite, item.values)):
            raise SetpointError(f'external_wrench has a non-finite value: {list(item.values)}',
                                'non_finite')
        wrench = np.array(item.values)
        if item.frame_id == self.platform_frame:                      # into the base frame
            rotation = (quaternion_to_matrix(orientation) if orientation.shape == (4,)
                        else orientation)
            wrench = np.swapaxes(rotation @ wrench.reshape(2, 3).T, -1, -2).reshape(
                rotation.shape[:-2] + (6,))
        return wrench, age

    # ----- one setpoint ------------------------------------------------------------------------
    def _compute(self, stamp, position, orientation, twist_item, accel_item, missing=None):
        try:
            twist, twist_age, twist_zeroed = self._motion_vector(
                'twist', twist_item, stamp, missing and missing.format('velocities'))
            accel, accel_age, accel_zeroed = self._motion_vector(
                'accel', accel_item, stamp, missing and missing.format('accelerations'))
            wrench, wrench_age = self._wrench_vector(stamp, orientation)
            result = self.dynamics.solve(position, orientation, twist, accel, wrench)
        except SetpointError as err:
            return self._reject(stamp, err.reason, str(err))
        self.last_stamp = stamp
        self.counters.computed += 1
        self.counters.motion_zeroed += twist_zeroed or accel_zeroed    # once a setpoint
        return Computed(stamp, result, {'twist': twist_age, 'accel': accel_age,
                                        'wrench': wrench_age})

    def _reject(self, stamp, reason, message) -> Rejected:
        self.counters.rejected[reason] += 1
        return Rejected(stamp, reason, message)


def _point(item: MultiDOFInput, k: int) -> str:
    """'point k: ' of a trajectory, '' for a single setpoint (the prefix of a message)."""
    return f'point {k}: ' if len(item.counts) != 1 else ''


def _non_finite_rows(values) -> np.ndarray:
    return np.flatnonzero(~np.isfinite(values).all(axis=1))


def _bad_norms(poses) -> np.ndarray:
    norm = np.sqrt(np.einsum('ij,ij->i', poses[:, 3:], poses[:, 3:]))
    return np.flatnonzero(~(np.abs(norm - 1.0) <= QUATERNION_NORM_TOLERANCE))


def _insert_sorted(buffer: OrderedDict, stamp: int, value):
    """buffer[stamp] = value, keeping the buffer ordered by stamp (oldest first)."""
    new = stamp not in buffer
    buffer[stamp] = value
    if new and len(buffer) > 1:
        keys = iter(reversed(buffer))
        next(keys)
        if stamp < next(keys):                  # arrived out of order: rare, re-sort
            items = sorted(buffer.items())
            buffer.clear()
            buffer.update(items)
