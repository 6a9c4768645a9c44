"""
Offline replay: the node's outputs for the inputs of a bag, computed by the core here.

The node's path without ROS, function for function: a bag holds the node's CDR as it is,
so every input message is decoded by ``cdr.decode`` (with rosbags' deserialiser as the
fallback where the node has rclpy's), fed to the same ``setpoints.SetpointStream``, and
every output written with the node's encoder (``outputs.OutputMessages``): an offline
replay writes the bytes the node would publish.  ``ReplaySummary`` is shared with
``live_replay``.  Imports the core (``cdr``, ``cdr_fallback``, ``outputs``, ``setpoints``)
and ``rosbag_io``; no rclpy.
"""
from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
import sys

import numpy as np

from . import cdr, setpoints
from .cdr_fallback import Fallback
from .contract import BASE_FRAME, DEFAULT_INPUT_TIMEOUT, PLATFORM_FRAME
from .outputs import OutputMessages
from .rosbag_io import (ALL_INPUT_TOPICS, BagWriter, input_groups, INPUT_KINDS, OUTPUT_TOPICS,
                        typestore)


def _warn(text: str):
    print(f'rrrp-dynamics: warning: {text}', file=sys.stderr)


def _rosbags_deserialize(kind: str, raw):
    return typestore().deserialize_cdr(raw, ALL_INPUT_TOPICS[_TOPICS[kind]])


_TOPICS = {kind: topic for topic, kind in INPUT_KINDS.items()}
#: The offline fallback of cdr.decode: rosbags' deserialiser (one warning a process).
FALLBACK = Fallback(_rosbags_deserialize, _warn)


def decode(topic: str, raw, fallback=FALLBACK):
    """Decode one raw input message of a bag topic as the node does (``cdr.decode``)."""
    return cdr.decode(INPUT_KINDS[topic], raw, fallback)


def feed(stream: setpoints.SetpointStream, topic: str, raw, fallback=FALLBACK) -> list:
    """
    Give one raw input message of a bag topic to a SetpointStream: its outcomes.

    As the node's input callback: a message that cannot be decoded is counted as malformed
    (a pose or setpoint message is then a rejected setpoint).  A setpoint message of N ≠ 1
    points (a trajectory) is not a setpoint: it gives none (the node answers it on
    feedforward_trajectory; a replay does not record those).
    """
    kind = INPUT_KINDS[topic]
    try:
        item = cdr.decode(kind, raw, fallback)
    except cdr.CdrError as err:
        return stream.malformed(kind, str(err))
    if kind == 'setpoint' and len(item.counts) != 1:
        stream.trajectory(item)
        return []
    return getattr(stream, kind)(item)


@dataclass
class ReplaySummary:
    """
    What a replay did.

    Inputs are the setpoints (pose or one-point setpoint messages); each should give one
    output.
    """

    inputs: int = 0
    outputs: int = 0
    reject_reasons: Counter = field(default_factory=Counter)
    latencies: list = field(default_factory=list)      # s, live only
    messages_written: int = 0

    @property
    def rejects(self) -> int:
        return self.inputs - self.outputs

    def lines(self) -> list[str]:
        reasons = [f'{r}: {n}' for r, n in sorted(self.reject_reasons.items())]
        unexplained = self.rejects - sum(self.reject_reasons.values())
        if unexplained > 0:
            reasons.append(f'no reason reported (dropped or never complete): {unexplained}')
        text = [f'{self.inputs} inputs, {self.outputs} outputs, {self.rejects} rejects'
                + (f' ({", ".join(reasons)})' if reasons else '')]
        if self.latencies:
            ms = np.array(self.latencies) * 1e3
            p50, p99 = np.percentile(ms, [50, 99])
            text.append(f'latency p50 {p50:.2f} ms, p99 {p99:.2f} ms, max {ms.max():.2f} ms')
        if self.reject_reasons.get('stamp_regression'):
            text.append('stamp_regression: the node has computed newer stamps (restart it to '
                        'replay a bag again)')
        return text


def replay_offline(in_bag: Path, out_bag: Path, dynamics, sync_policy: str = 'latest',
                   storage: str = 'sqlite3',
                   input_timeout: float = DEFAULT_INPUT_TIMEOUT) -> ReplaySummary:
    """
    Run the core on the inputs of ``in_bag`` as the node does; write its outputs to ``out_bag``.

    The node's decoders, SetpointStream and encoder; the output bag holds the node's output
    topics, each message the bytes the node publishes.
    """
    stream = setpoints.SetpointStream(dynamics, sync_policy, input_timeout=input_timeout,
                                      base_frame=BASE_FRAME, platform_frame=PLATFORM_FRAME)
    encoder = OutputMessages()
    summary = ReplaySummary()
    with BagWriter(out_bag, OUTPUT_TOPICS, storage) as writer:
        for _, group in input_groups(in_bag):
            for topic, raw in group:
                before = stream.counters.received['pose'] + stream.counters.received['setpoint']
                for outcome in feed(stream, topic, raw):
                    if isinstance(outcome, setpoints.Computed):
                        summary.outputs += 1
                        for out_topic, data in encoder.setpoint(outcome.stamp, outcome.result):
                            writer.write(out_topic.bag_name, outcome.stamp, data)
                summary.inputs += (stream.counters.received['pose']
                                   + stream.counters.received['setpoint'] - before)
        summary.messages_written = sum(writer.counts.values())
    summary.reject_reasons = Counter(stream.counters.rejected)
    return summary
