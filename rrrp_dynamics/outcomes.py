"""
What a setpoint stream gives for its inputs: computed or rejected setpoints and trajectories.

Core (no ROS): imports ``dynamics`` (the result types).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .dynamics import BatchResult, DynamicsResult


@dataclass(frozen=True)
class Computed:
    stamp: int
    result: DynamicsResult
    ages: dict            # 'twist'/'accel'/'wrench' → pose stamp − input stamp (ns) or None
    wrench_dropped: bool = False   # a stale wrench was dropped for it (computed without load)


@dataclass(frozen=True)
class Rejected:
    stamp: int
    reason: str
    message: str
    wrench_dropped: bool = False   # a stale wrench was dropped before it was rejected


@dataclass(frozen=True)
class TrajectoryComputed:
    stamp: int
    result: BatchResult        # per point: forces, q, q̇, q̈
    times: np.ndarray          # (N, 2) time_from_start sec, nanosec, as received
    wrench_age: int | None     # header.stamp − wrench stamp (ns), None: no load
