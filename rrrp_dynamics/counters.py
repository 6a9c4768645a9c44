"""
The counts of one setpoint stream and of its consumer (the node), in one place.

``SetpointStream`` counts what it receives, computes and rejects; the node counts the
setpoints it rejects itself (``non_finite_result``, ``internal_error``) and the trajectories
its worker fails on through the same object, so /diagnostics, ``node.counters()`` and an
offline replay read one set of numbers.  Every change goes through a method under one lock:
the node computes trajectories on a worker thread while its executor thread feeds setpoints.

Core (no ROS): imports nothing of the package.
"""
from __future__ import annotations

from collections import Counter
import threading


class StreamCounters:
    """Counts of setpoints, inputs and trajectories; safe to change from two threads."""

    def __init__(self):
        self._lock = threading.Lock()
        self.computed = 0                 # setpoints computed (and answered by the consumer)
        self.rejected = Counter()         # setpoints rejected, by reason
        self.received = Counter()         # by input: pose, twist, accel, wrench, setpoint, …
        self.malformed = Counter()        # undecodable messages, by input
        #: computed setpoints (trajectory points) whose twist and/or accel was taken as zero
        #: (missing_motion zero): once each
        self.motion_zeroed = 0
        self.wrench_dropped = 0           # stale wrenches dropped
        self.ignored_inputs = 0           # exact: twists/accels of stamps past or overflowing
        self.trajectories = 0             # trajectories computed
        self.trajectory_rejected = Counter()   # trajectories rejected, by reason
        self.report_errors = 0            # diagnostics reports that failed (logged)

    # ----- inputs ----------------------------------------------------------------------------
    def receive(self, kind: str, malformed: bool = False):
        """Count one message of input ``kind`` (and whether it could not be decoded)."""
        with self._lock:
            self.received[kind] += 1
            if malformed:
                self.malformed[kind] += 1

    def ignore_input(self):
        with self._lock:
            self.ignored_inputs += 1

    def drop_wrench(self):
        with self._lock:
            self.wrench_dropped += 1

    # ----- setpoints -------------------------------------------------------------------------
    def compute(self, zeroed: bool = False):
        """Count one computed setpoint (``zeroed``: its twist or accel was taken as zero)."""
        with self._lock:
            self.computed += 1
            self.motion_zeroed += bool(zeroed)

    def reject(self, reason: str, computed: bool = False):
        """
        Count one rejected setpoint under ``reason``.

        ``computed``: the stream had computed it and its consumer could not answer it (a
        non-finite result, an error while publishing): it moves from computed to rejected.
        """
        with self._lock:
            self.rejected[reason] += 1
            if computed:
                self.computed -= 1

    # ----- trajectories ----------------------------------------------------------------------
    def compute_trajectory(self, zeroed_points: int = 0):
        with self._lock:
            self.trajectories += 1
            self.motion_zeroed += int(zeroed_points)

    def reject_trajectory(self, reason: str, computed: bool = False):
        """Count one rejected trajectory (``computed``: as ``reject``'s)."""
        with self._lock:
            self.trajectory_rejected[reason] += 1
            if computed:
                self.trajectories -= 1

    def report_failed(self):
        """Count a diagnostics report that could not be made (an internal error, logged)."""
        with self._lock:
            self.report_errors += 1

    # ----- reading ---------------------------------------------------------------------------
    def snapshot(self) -> dict:
        """Return a consistent copy of every count (Counters copied)."""
        with self._lock:
            return {'computed': self.computed, 'rejected': Counter(self.rejected),
                    'received': Counter(self.received), 'malformed': Counter(self.malformed),
                    'motion_zeroed': self.motion_zeroed, 'wrench_dropped': self.wrench_dropped,
                    'ignored_inputs': self.ignored_inputs, 'trajectories': self.trajectories,
                    'trajectory_rejected': Counter(self.trajectory_rejected),
                    'report_errors': self.report_errors}
