"""
The buffers of ``sync_policy exact``: poses, twists and accelerations waiting by stamp.

A pose is computed when its twist and acceleration of the same stamp have arrived; the
stream (``stream.SetpointStream``) decides what to compute and reject, these buffers keep
the waiting inputs in stamp order, at most EXACT_BUFFER_LIMIT of each.

Core (no ROS): imports ``setpoints`` (the limit).
"""
from __future__ import annotations

from collections import OrderedDict

from .setpoints import EXACT_BUFFER_LIMIT


class ExactBuffers:
    """Poses, twists and accelerations waiting for the others of their stamp."""

    def __init__(self):
        self.pending = {'pose': OrderedDict(), 'twist': OrderedDict(), 'accel': OrderedDict()}
        self.newest = None            # the newest stamp any of them brought

    @property
    def poses(self) -> int:
        return len(self.pending['pose'])

    def has_pose(self, stamp: int) -> bool:
        return stamp in self.pending['pose']

    def add(self, kind: str, stamp: int, value):
        """Buffer an input; return the stamp of the oldest one pushed out by it (None: none)."""
        buffer = self.pending[kind]
        _insert_sorted(buffer, stamp, value)
        if len(buffer) > EXACT_BUFFER_LIMIT:
            oldest, _ = buffer.popitem(last=False)
            return oldest
        return None

    def take(self, stamp: int):
        """Note ``stamp`` as arrived; return its (pose, twist, accel) if complete, else None."""
        if self.newest is None or stamp > self.newest:
            self.newest = stamp
        if not all(stamp in buffer for buffer in self.pending.values()):
            return None
        return tuple(self.pending[kind].pop(stamp) for kind in ('pose', 'twist', 'accel'))

    def evict(self, before: int) -> list:
        """Drop every input with a stamp < before; return the stamps of the poses dropped."""
        poses = []
        for kind, buffer in self.pending.items():
            while buffer and next(iter(buffer)) < before:
                oldest, _ = buffer.popitem(last=False)
                if kind == 'pose':
                    poses.append(oldest)
        return poses

    def flush(self) -> list:
        """Drop everything; return the stamps of the poses that were waiting."""
        poses = list(self.pending['pose'])
        for buffer in self.pending.values():
            buffer.clear()
        self.newest = None
        return poses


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
