"""
``SetpointStream``: one stream of setpoints through one InverseDynamics (setpoints.py's contract).

What ``inverse_dynamics_node`` does with its input topics and what an offline bag replay does
with the same messages: every pose (or one-point setpoint message) is computed or rejected
under one reason, counted in one ``counters.StreamCounters``.  The checks are
``stream_checks``'s, the buffers of sync_policy exact ``stream_exact``'s, trajectories
``stream_trajectory``'s.

Core (no ROS): imports ``contract``, ``cdr`` (the input types), ``setpoints``,
``stream_checks``, ``stream_exact``, ``stream_trajectory``, ``outcomes``, ``counters``,
``dynamics``, ``errors``.
"""
from __future__ import annotations

import math

from .cdr import Input, MultiDOFInput
from .contract import (BASE_FRAME, DEFAULT_INPUT_TIMEOUT, DEFAULT_MAX_TRAJECTORY_POINTS,
                       MISSING_MOTION_POLICIES, NS, PLATFORM_FRAME, PLATFORM_JOINT,
                       SYNC_POLICIES)
from .counters import StreamCounters
from .dynamics import InverseDynamics
from .errors import SetpointError
from .outcomes import Computed, Rejected
from .setpoints import EXACT_BUFFER_LIMIT
from .stream_checks import check_frame, check_message, motion_vector, pose_values, wrench_vector
from .stream_exact import ExactBuffers
from .stream_trajectory import TrajectoryRequest


class SetpointStream:
    """One stream of setpoints through one InverseDynamics (whose warm starts it keeps)."""

    def __init__(self, dynamics: InverseDynamics, sync_policy: str = 'latest',
                 missing_motion: str = 'reject', input_timeout: float = DEFAULT_INPUT_TIMEOUT,
                 base_frame: str = BASE_FRAME, platform_frame: str = PLATFORM_FRAME,
                 platform_joint: str = PLATFORM_JOINT,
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
        self._exact = ExactBuffers()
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
            why = f'sync_policy changed to {sync_policy}'
            outcomes = [self._reject(stamp, 'missing_motion', why)
                        for stamp in self._exact.flush()]
        self.sync_policy, self.missing_motion = sync_policy, missing_motion
        self.timeout = round(input_timeout * NS)
        return outcomes

    @property
    def exact(self) -> bool:
        return self.sync_policy == 'exact'

    @property
    def pending_setpoints(self) -> int:
        """exact: poses waiting for their twist/accel."""
        return self._exact.poses

    # ----- inputs --------------------------------------------------------------------------
    def twist(self, item: Input) -> list:
        return self._motion_input('twist', item)

    def accel(self, item: Input) -> list:
        return self._motion_input('accel', item)

    def wrench(self, item: Input) -> list:
        self.counters.receive('wrench')
        self._newest['wrench'] = item
        return []

    def pose(self, item: Input) -> list:
        """
        Take one pose: one setpoint.

        One setpoint: the outcomes it completes (in exact mode maybe none yet, or some
        older ones it makes impossible).
        """
        self.counters.receive('pose')
        what = 'pose_setpoint'
        try:
            check_frame(item.frame_id, self.base_frame, what)
            position, orientation = pose_values(item.values, what)
            self._check_stamp(item.stamp)
        except SetpointError as err:
            return [self._reject(item.stamp, err.reason, str(err))]
        if not self.exact:
            return [self._compute(item.stamp, position, orientation, self._newest['twist'],
                                  self._newest['accel'])]
        outcomes = []
        oldest = self._exact.add('pose', item.stamp, (position, orientation))
        if oldest is not None:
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
        self.counters.receive(kind, malformed=True)
        if kind in ('pose', 'setpoint'):
            return [self._reject(None, 'malformed_message', f'{kind}: {message}')]
        return []

    def setpoint(self, item: MultiDOFInput) -> list:
        """
        Take a ``setpoint`` message of one point: one setpoint.

        A ``setpoint`` message of one point: one setpoint, checked and computed like a pose
        with the point's own twist and acceleration (the newest wrench).
        """
        self.counters.receive('setpoint')
        stamp, what = item.stamp, 'setpoint'
        try:
            check_message(item, what, self.base_frame, self.platform_joint)
            position, orientation = pose_values(tuple(item.transforms[0].tolist()), what)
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

        A TrajectoryComputed, or a Rejected whose message names the first bad point.
        Counted in counters.trajectories / trajectory_rejected, not as setpoints.
        """
        return self.trajectory_request(item).run()

    def trajectory_request(self, item: MultiDOFInput, threads: int | None = None):
        """
        Take a trajectory now, to be computed by its ``run()`` later, on any thread.

        Counted as received now; ``run`` uses the settings and the newest wrench of now, and
        the trajectories' own core (one ``run`` at a time): the stream goes on meanwhile.
        ``threads``: of its batch (None: solve_batch's default).
        """
        self.counters.receive('trajectory')
        return TrajectoryRequest(item, self._newest['wrench'], self.base_frame,
                                 self.platform_frame, self.platform_joint,
                                 self.max_trajectory_points, self._zero_missing(),
                                 self.timeout, self.dynamics.rtol, self._trajectory_core,
                                 self.counters, threads)

    def _trajectory_core(self, rtol: float) -> InverseDynamics:
        """
        Return the trajectories' own core, its warm starts forgotten.

        Made on first use like the stream's: every trajectory starts afresh and is
        warm-started along its points.
        """
        if self.trajectory_dynamics is None:
            dyn = self.dynamics
            self.trajectory_dynamics = InverseDynamics(
                dyn.model, formulation=dyn.formulation, solver=dyn.solver, rtol=dyn.rtol,
                gravity=dyn.gravity, max_actuator_force=dyn.max_actuator_force,
                max_motor_torque=dyn.max_motor_torque)
        self.trajectory_dynamics.rtol = rtol
        self.trajectory_dynamics.reset()
        return self.trajectory_dynamics

    def _motion_input(self, kind: str, item: Input) -> list:
        self.counters.receive(kind)
        self._newest[kind] = item
        if not self.exact:
            return []
        if self.last_stamp is not None and item.stamp <= self.last_stamp:
            self.counters.ignore_input()          # its setpoint is computed or past
            return []
        if self._exact.add(kind, item.stamp, item) is not None:
            self.counters.ignore_input()
        return self._exact_progress(item.stamp)

    # ----- sync_policy exact ------------------------------------------------------------------
    def _exact_progress(self, stamp: int) -> list:
        """Compute the set of ``stamp`` if complete, then drop what can no longer match."""
        outcomes = []
        complete = self._exact.take(stamp)
        if complete is not None:
            (position, orientation), twist, accel = complete
            # Older setpoints can no longer be computed (their outputs would regress).
            outcomes += self._evict(stamp, 'a newer setpoint was complete first')
            outcomes.append(self._compute(stamp, position, orientation, twist, accel))
        outcomes += self._evict(self._exact.newest - self.timeout,
                                f'its twist/accel did not arrive within input_timeout '
                                f'{self.timeout / NS:g} s')
        return outcomes

    def _evict(self, before: int, why: str) -> list:
        """Reject pending poses and drop pending twists/accels with stamps < before."""
        return [self._reject(oldest, 'missing_motion',
                             f'setpoint {oldest / NS:.9f} s: {why} (sync_policy exact)')
                for oldest in self._exact.evict(before)]

    # ----- checks ------------------------------------------------------------------------------
    def _check_stamp(self, stamp: int, what: str = 'pose_setpoint'):
        last = self.last_stamp
        if last is None:
            return
        if stamp < last:
            raise SetpointError(f'{what} stamp {stamp / NS:.9f} s is older than the '
                                f'last computed one {last / NS:.9f} s', 'stamp_regression')
        if self.exact and (stamp == last or self._exact.has_pose(stamp)):
            raise SetpointError(f'{what} stamp {stamp / NS:.9f} s repeated '
                                '(sync_policy exact)', 'duplicate_stamp')

    def _zero_missing(self) -> bool:
        return self.missing_motion == 'zero' and not self.exact

    # ----- one setpoint ------------------------------------------------------------------------
    def _compute(self, stamp, position, orientation, twist_item, accel_item, missing=None):
        dropped = False
        zero, timeout, base = self._zero_missing(), self.timeout, self.base_frame
        try:
            twist, twist_age, twist_zeroed = motion_vector(
                'twist', twist_item, stamp, timeout, base, zero,
                missing and missing.format('velocities'))
            accel, accel_age, accel_zeroed = motion_vector(
                'accel', accel_item, stamp, timeout, base, zero,
                missing and missing.format('accelerations'))
            wrench, wrench_age, dropped = wrench_vector(
                self._newest['wrench'], stamp, orientation, timeout, base, self.platform_frame)
            if dropped:                               # stale: forgotten, no load
                self._newest['wrench'] = None
                self.counters.drop_wrench()
            result = self.dynamics.solve(position, orientation, twist, accel, wrench)
        except SetpointError as err:
            return self._reject(stamp, err.reason, str(err), dropped)
        self.last_stamp = stamp
        self.counters.compute(twist_zeroed or accel_zeroed)      # zeroed: once a setpoint
        return Computed(stamp, result, {'twist': twist_age, 'accel': accel_age,
                                        'wrench': wrench_age}, dropped)

    def _reject(self, stamp, reason, message, wrench_dropped=False) -> Rejected:
        self.counters.reject(reason)
        return Rejected(stamp, reason, message, wrench_dropped)
