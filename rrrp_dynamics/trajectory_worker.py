"""
The node's trajectory worker: one thread that computes trajectories one at a time.

A trajectory of 10,000 points takes a good part of a second to compute; on the executor's
one thread it would hold up the single setpoints behind it (a few of them at 1 kHz fill a
subscription's queue and are lost).  The node hands every trajectory to this worker and
goes on; the kernels release the GIL, so both are computed at once.  One trajectory is
computed at a time, in the order they arrived (as an offline replay computes them); at most
WAITING_LIMIT wait, and beyond that the oldest waiting one is given up (``superseded``): a
newer plan replaces an older one that has not started.

Beside the node (no ROS): imports ``contract`` (its reason, ``superseded``).
"""
from __future__ import annotations

from collections import deque
import threading

from .contract import SUPERSEDED, WORKER_REASONS  # noqa: F401 (the worker's reasons)
#: Trajectories that may wait while one is computed (each holds its message's arrays).
WAITING_LIMIT = 10


class TrajectoryWorker:
    """Run ``compute(job)`` for submitted jobs on one thread, one at a time, in order."""

    def __init__(self, compute, superseded, name: str = 'trajectory worker',
                 limit: int = WAITING_LIMIT):
        """``compute(job)`` runs on the thread; ``superseded(job)`` in the caller of submit."""
        self._compute = compute
        self._superseded = superseded
        self._limit = limit
        self._condition = threading.Condition()
        self._waiting = deque()
        self._busy = False
        self._stopping = False
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def submit(self, job):
        """Queue ``job``; beyond the limit the oldest waiting job is given up (``superseded``)."""
        with self._condition:
            self._waiting.append(job)
            given_up = self._waiting.popleft() if len(self._waiting) > self._limit else None
            self._condition.notify()
        if given_up is not None:
            self._superseded(given_up)

    def idle(self) -> bool:
        """Return whether no job is waiting or running."""
        with self._condition:
            return not self._waiting and not self._busy

    def stop(self, timeout: float = 30.0) -> bool:
        """Give up the waiting jobs, let the running one end; whether the thread ended."""
        with self._condition:
            self._stopping = True
            self._waiting.clear()
            self._condition.notify()
        self._thread.join(timeout)
        return not self._thread.is_alive()

    def _run(self):
        while True:
            with self._condition:
                self._busy = False
                while not self._waiting and not self._stopping:
                    self._condition.wait()
                if self._stopping:
                    return
                job = self._waiting.popleft()
                self._busy = True
            self._compute(job)          # never raises: the node's compute catches everything
