"""
A ``setpoint`` message of N ≠ 1 points: a trajectory, checked point by point, solved in one batch.

``SetpointStream.trajectory_request`` takes what a trajectory needs from the stream when
it arrives (its settings and the newest wrench) into a ``TrajectoryRequest``; ``run`` then
checks and solves it on any thread (the node's worker) without touching the stream: every
point is checked like a single setpoint, stamped header.stamp + time_from_start, with the
newest wrench (its age taken at header.stamp) for every point, and the whole trajectory is
computed in one batch on the trajectories' own core, or rejected under one reason naming
the first bad point (``TRAJECTORY_REASONS`` beyond the setpoint's).

Core (no ROS): imports ``cdr``, ``contract``, ``stream_checks``, ``outcomes``, ``counters``,
``dynamics``, ``errors``, ``rotation``.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from .cdr import Input, MultiDOFInput
from .contract import NS
from .counters import StreamCounters
from .dynamics import InverseDynamics
from .errors import SetpointError
from .outcomes import Rejected, TrajectoryComputed
from .rotation import quaternion_to_matrix
from .stream_checks import (bad_norms, check_message, non_finite_rows, point, pose_values,
                            wrench_vector)


@dataclass(frozen=True, eq=False)
class TrajectoryRequest:
    """A trajectory and the stream's settings and newest wrench at its arrival."""

    item: MultiDOFInput
    wrench: Input | None
    base_frame: str
    platform_frame: str
    platform_joint: str
    max_points: int
    zero_missing: bool         # missing_motion zero (sync_policy latest)
    timeout: int               # input_timeout (ns)
    rtol: float
    core: Callable[[float], InverseDynamics]   # the trajectories' core, warm starts reset
    counters: StreamCounters
    threads: int | None = None   # of the batch (None: solve_batch's default)

    def run(self):
        """Return a TrajectoryComputed, or a Rejected naming the first bad point; counted."""
        try:
            outcome = self._solve()
        except SetpointError as err:
            self.counters.reject_trajectory(err.reason)
            return Rejected(self.item.stamp, err.reason, str(err))
        return outcome

    def _solve(self) -> TrajectoryComputed:
        item = self.item
        count, what = len(item.counts), 'setpoint trajectory'
        if count == 0:
            raise SetpointError(f'{what} has no points', 'empty_trajectory')
        if count > self.max_points:
            raise SetpointError(f'{what} has {count} points, more than max_trajectory_points '
                                f'{self.max_points}', 'too_many_points')
        check_message(item, what, self.base_frame, self.platform_joint)
        times = item.times[:, 0] * NS + item.times[:, 1]
        unordered = np.diff(times) <= 0
        if unordered.any():
            k = int(np.argmax(unordered)) + 1
            raise SetpointError(f'{point(item, k)}time_from_start {times[k] / NS:.9f} s is not '
                                f'after that of point {k - 1} ({times[k - 1] / NS:.9f} s)',
                                'unordered_time')
        poses = item.transforms
        twists = _motion(item, 1, item.velocities)
        accels = _motion(item, 2, item.accelerations)
        bad = [non_finite_rows(poses), bad_norms(poses)]
        bad += [non_finite_rows(twists), non_finite_rows(accels)]
        if not self.zero_missing:
            bad += [np.flatnonzero(item.counts[:, 1:].min(axis=1) == 0)]
        first = min((int(rows[0]) for rows in bad if len(rows)), default=None)
        if first is not None:                      # raises: the first bad point's reason
            self._check_point(first, twists[first], accels[first])
        rotations = quaternion_to_matrix(poses[:, 3:])
        wrench, age, _ = wrench_vector(self.wrench, item.stamp, rotations, self.timeout,
                                       self.base_frame, self.platform_frame)
        if wrench is not None and wrench.ndim == 1:
            wrench = np.broadcast_to(wrench, (count, 6))
        try:
            result = self.core(self.rtol).solve_batch(poses[:, :3], rotations, twists, accels,
                                                      wrench, threads=self.threads)
        except SetpointError as err:               # the core names the first bad row
            row = getattr(err, 'row', None)
            prefix = 'setpoint trajectory: ' if row is None else point(item, row)
            raise SetpointError(f'{prefix}{err}', err.reason) from None
        arrays = (result.actuator_forces, result.q, result.qd, result.qdd)
        if not all(np.isfinite(a).all() for a in arrays):
            raise SetpointError('setpoint trajectory: the core returned a non-finite value',
                                'non_finite_result')
        zeroed = (int(np.count_nonzero((item.counts[:, 1:] == 0).any(axis=1)))
                  if self.zero_missing else 0)
        self.counters.compute_trajectory(zeroed)
        return TrajectoryComputed(item.stamp, result, item.times, age)

    def _check_point(self, k, twist, accel):
        """Point k's checks in the order of a single setpoint (raises the first failing)."""
        item = self.item
        what = point(item, k)
        pose_values(tuple(item.transforms[k].tolist()), what + 'pose')
        for column, name, values in ((1, 'velocities', twist), (2, 'accelerations', accel)):
            if item.counts[k, column] == 0 and not self.zero_missing:
                raise SetpointError(f'{what}no {name}', 'missing_motion')
            if not np.isfinite(values).all():
                raise SetpointError(f'{what}{name} has a non-finite value: {values.tolist()}',
                                    'non_finite')


def _motion(item, column, values):
    """(N, 6) twists or accelerations of every point, zero where a point has none."""
    present = item.counts[:, column] == 1
    if present.all():
        return values
    full = np.zeros((len(present), 6))
    full[present] = values
    return full
