"""
The node's optional stage timing: where the CPU of each callback goes (bench/node_latency.py).

Off unless ``RRRP_NODE_PROFILE=<file.json>`` is set in the node's environment; then
``stage_timing_hook()`` gives a ``StageProfile`` that the node calls at the ends of its
stages, and the node's ``main`` writes the totals to that file when it stops.  Off, the node
pays one ``is None`` test a stage.  Thread CPU (time.thread_time_ns) of every stage: an input
callback's ``decode``, ``core`` (the stream: checks and solve) and ``publish``, the whole
callback (``callbacks``), the ``diagnostics`` timer and the worker's ``trajectory``; each
input callback longer than SLOW_CALLBACK_NS (wall time) is listed with its split, its page
faults, context switches and Python GC runs.

Beside the node (no ROS): imports nothing of the package.
"""
from __future__ import annotations

import gc
import json
import os
from pathlib import Path
import resource
import threading
import time

#: The environment variable naming the file the stage times are written to.
PROFILE_VARIABLE = 'RRRP_NODE_PROFILE'
#: An input callback longer than this (wall time) is listed with its split.
SLOW_CALLBACK_NS = 1_500_000
STAGES = ('decode', 'core', 'publish', 'callbacks', 'diagnostics', 'trajectory')
_PARTS = ('decode', 'core', 'publish')


def stage_timing_hook():
    """Return the StageProfile the environment asks for (None: profiling off)."""
    path = os.environ.get(PROFILE_VARIABLE)
    return StageProfile(Path(path)) if path else None


class StageProfile:
    """Totals of thread CPU by stage, from ``started()`` (the executor's spin) on."""

    def __init__(self, path: Path):
        self.path = path
        self.totals = dict.fromkeys(STAGES, 0)
        self.calls = dict.fromkeys(STAGES, 0)
        self.slow = []
        self._lock = threading.Lock()
        self._start = None             # (main thread CPU, process CPU) at started()
        self._callback = None          # (thread CPU, wall, last mark, rusage, GC runs, parts)
        self._collections = 0
        gc.callbacks.append(self._count_collection)

    def _count_collection(self, phase, info):
        if phase == 'start':
            self._collections += 1

    def started(self):
        """Start counting (the node's executor begins to spin: start-up solves excluded)."""
        self._start = (time.thread_time_ns(), time.process_time_ns())

    # ----- an input callback: begin, its stages' ends, end -----------------------------------
    def begin(self):
        now = time.thread_time_ns()
        self._callback = [now, time.monotonic_ns(), now,
                          resource.getrusage(resource.RUSAGE_THREAD), self._collections,
                          dict.fromkeys(_PARTS, 0)]

    def mark(self, stage: str):
        """End ``stage`` of the input callback running (decode, core, publish)."""
        callback = self._callback
        if callback is None:
            return
        now = time.thread_time_ns()
        callback[5][stage] += now - callback[2]
        callback[2] = now

    def end(self):
        """End the input callback running: its parts and the whole."""
        callback, self._callback = self._callback, None
        if callback is None or self._start is None:
            return
        now = time.thread_time_ns()
        spent, wall = now - callback[0], time.monotonic_ns() - callback[1]
        with self._lock:
            for part, value in callback[5].items():
                self.totals[part] += value
                self.calls[part] += value > 0
            self.totals['callbacks'] += spent
            self.calls['callbacks'] += 1
        if wall > SLOW_CALLBACK_NS:
            usage, before = resource.getrusage(resource.RUSAGE_THREAD), callback[3]
            self.slow.append({'cpu_us': spent // 1000, 'wall_us': wall // 1000,
                              **{f'{k}_us': v // 1000 for k, v in callback[5].items()},
                              'faults': usage.ru_minflt + usage.ru_majflt
                              - before.ru_minflt - before.ru_majflt,
                              'waits': usage.ru_nvcsw - before.ru_nvcsw,
                              'preempted': usage.ru_nivcsw - before.ru_nivcsw,
                              'gc': self._collections - callback[4]})

    # ----- the other stages: timed whole -----------------------------------------------------
    def timed(self, stage: str, start_ns: int):
        """Count ``stage`` (diagnostics, trajectory) from thread CPU ``start_ns`` to now."""
        if self._start is not None:
            with self._lock:
                self.totals[stage] += time.thread_time_ns() - start_ns
                self.calls[stage] += 1

    def write(self, counters: dict):
        """Write the totals, the main thread's and the process's CPU and ``counters``."""
        main, process = self._start or (time.thread_time_ns(), time.process_time_ns())
        self.path.write_text(json.dumps({
            'totals_ns': self.totals, 'calls': self.calls,
            'main_ns': time.thread_time_ns() - main,
            'process_ns': time.process_time_ns() - process,
            'counters': counters, 'slow_callbacks': self.slow}))
