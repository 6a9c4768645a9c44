"""
The input of ``identify``: setpoints and measured actuator forces, read and checked.

Three forms (doc/identify.md):

- a CSV of ``solve``'s input columns (csv_io.INPUT_COLUMNS) plus the measured actuator forces
  ``f1…f6`` (N) and, for the ``drive`` set, the measured motor currents ``i1…i6`` (A);
- a CSV of ``t``, ``q4_1…q4_6`` (the measured leg positions, ``leg<j>_joint4`` of
  ``joint_states``: the leg length − U_b − U_p, m, at a fixed rate) and the forces: the
  setpoints come from ``leg_signals.setpoints_from_leg_positions`` (forward kinematics,
  zero-phase filtering and differentiation); the forces go through the same filter, so that
  both sides of forces = Y·π + f_0 see the same band;
- a bag of the node's inputs plus a measured sensor_msgs/JointState topic with ``effort``
  (names ``leg<j>_actuator``, contract.ACTUATOR_NAMES, effort in N): the inputs become
  setpoints as the node makes them (``replay.decode``, ``setpoints.SetpointStream`` with
  sync_policy latest), the efforts are matched to them by stamp.

Bad input is an ``IdentifyInputError`` whose message names what is wrong (file, line,
column, topic); nothing is fitted then, and nothing written.  A tool below ``cli``: imports
the core (``contract``, ``setpoints``, ``leg_signals``), ``csv_io``, ``rosbag_io`` and
``replay`` (its decoder); no rclpy.
"""
from __future__ import annotations

import csv
from dataclasses import dataclass, field
import io
from pathlib import Path
import re

import numpy as np

from . import setpoints
from .contract import ACTUATOR_NAMES, BASE_FRAME, JOINT_STATE, NS, PLATFORM_FRAME
from .csv_io import INPUT_COLUMNS, InputFileError, MOTOR_CURRENT_COLUMNS
from .replay import decode
from .rosbag_io import (ALL_INPUT_TOPICS, bag_topics, BagError, deserialize, input_groups,
                        INPUT_KINDS, read_bag)

FORCE_COLUMNS = tuple(f'f{j}' for j in range(1, 7))
CURRENT_COLUMNS = MOTOR_CURRENT_COLUMNS
LEG_POSITION_COLUMNS = ('t',) + tuple(f'q4_{j}' for j in range(1, 7))
#: Fewer samples than this cannot be a fit of anything (and the filter needs them).
MIN_SAMPLES = 100
#: Bag: a setpoint between two measured messages farther apart than this many median
#: measured periods lies in a gap of the log and is not matched.
MEASURED_GAP = 2.5


class IdentifyInputError(InputFileError):
    """Input that ``identify`` cannot use: the message names the file and what is wrong."""


@dataclass
class IdentificationData:
    """Setpoints and what was measured at them, in time order."""

    table: np.ndarray                 # (N, 26) solve's input columns, t first
    forces: np.ndarray | None         # (N, 6) measured actuator forces (N)
    currents: np.ndarray | None       # (N, 6) measured motor currents (A), or None
    source: str                       # where it was read from, for the report
    form: str                         # 'setpoints', 'leg positions' or 'bag'
    notes: list = field(default_factory=list)    # what was done to it, for the report

    @property
    def t(self) -> np.ndarray:
        return self.table[:, 0]

    def __len__(self) -> int:
        return len(self.table)


def read_input(path: Path, model, cutoff_hz: float | None = None,
               measured_topic: str | None = None, currents: bool = False
               ) -> IdentificationData:
    """
    Read and check the input of ``identify`` (any of the three forms).

    ``model``: for the forward kinematics of leg positions; ``cutoff_hz``: their filter
    (leg positions only; None: leg_signals' default); ``measured_topic``: the bag's
    measured JointState (required for a bag); ``currents``: i1…i6 are required (the drive
    set).  Raises IdentifyInputError.
    """
    path = Path(path)
    if not path.exists():
        raise IdentifyInputError(f'{path}: no such file or bag')
    is_bag = path.is_dir() or path.suffix.lower() in ('.db3', '.mcap')
    if is_bag:
        if measured_topic is None:
            raise IdentifyInputError(f'{path}: a bag needs --measured-topic (the measured '
                                     'sensor_msgs/JointState with effort)')
        if cutoff_hz is not None:
            raise IdentifyInputError('--cutoff applies to leg positions (a CSV of t, q4_1…) '
                                     'only')
        if currents:
            raise IdentifyInputError(f'{path}: the drive set needs measured currents i1…i6, '
                                     'which only a CSV carries')
        data = read_bag_input(path, measured_topic)
    else:
        if measured_topic is not None:
            raise IdentifyInputError('--measured-topic applies to a bag input only')
        data = read_csv_input(path, model, cutoff_hz, currents)
    return data


# ----- CSV ------------------------------------------------------------------------------
def _read_columns(path: Path) -> tuple[tuple, np.ndarray, np.ndarray]:
    """
    Return (header, values (N, columns), line numbers (N,)); every cell a finite number.

    A plain file (no blank lines, every cell a finite number) is parsed by numpy in one go;
    anything else by the row parser, which names the line and the column.
    """
    try:
        text = Path(path).read_text(encoding='utf-8')
    except UnicodeDecodeError as err:
        raise IdentifyInputError(f'{path}: not a UTF-8 text file ({err})') from None
    first, _, body = text.partition('\n')
    header = tuple(name.strip() for name in next(csv.reader([first]), ()) if first.strip())
    if not header:
        raise IdentifyInputError(f'{path}:1: empty file (expected a header)')
    duplicates = sorted({name for name in header if header.count(name) > 1})
    if duplicates:
        raise IdentifyInputError(f'{path}:1: column(s) given twice: {", ".join(duplicates)}')
    if body.strip() and not re.search(r'\n[ \t\r]*\n', '\n' + body.rstrip('\r\n ')):
        try:
            values = np.loadtxt(io.StringIO(body), delimiter=',', ndmin=2)
        except ValueError:
            values = None
        if (values is not None and values.shape[1] == len(header)
                and np.all(np.isfinite(values))):
            return header, values, np.arange(2, len(values) + 2)
    return header, *_parse_rows(path, text, header)


def _parse_rows(path: Path, text: str, header: tuple):
    """Parse the rows one by one: (values, line numbers), naming the first bad cell."""
    reader = csv.reader(io.StringIO(text))
    next(reader)
    rows, lines = [], []
    for row in reader:
        if not row or all(not cell.strip() for cell in row):
            continue
        if len(row) != len(header):
            raise IdentifyInputError(f'{path}:{reader.line_num}: expected {len(header)} '
                                     f'values, got {len(row)}')
        rows.append(row)
        lines.append(reader.line_num)
    try:
        values = np.array(rows, dtype=float).reshape(len(rows), len(header))
    except ValueError:
        for row, line in zip(rows, lines):
            for name, cell in zip(header, row):
                try:
                    float(cell)
                except ValueError:
                    raise IdentifyInputError(f'{path}:{line}: column {name}: not a number: '
                                             f'{cell.strip()!r}') from None
        raise
    bad = ~np.isfinite(values)
    if bad.any():
        row, column = np.argwhere(bad)[0]
        count = int(bad.any(axis=1).sum())
        raise IdentifyInputError(
            f'{path}:{lines[row]}: column {header[column]}: not finite '
            f'({rows[row][column].strip()!r}; {count} row(s) with NaN or inf: remove or '
            'repair them)')
    return values, np.array(lines)


def _check_columns(path: Path, header: tuple, required: tuple, optional: tuple = ()):
    missing = [name for name in required if name not in header]
    if missing:
        raise IdentifyInputError(f'{path}:1: missing column(s) {", ".join(missing)} '
                                 f'(expected {",".join(required)})')
    unknown = [name for name in header if name not in required + optional]
    if unknown:
        raise IdentifyInputError(f'{path}:1: unknown column(s) {", ".join(unknown)} '
                                 f'(expected {",".join(required + optional)})')


def check_times(path, t: np.ndarray, lines: np.ndarray, what: str = 't'):
    """Enough samples, t increasing strictly (the error names the line)."""
    if len(t) < MIN_SAMPLES:
        raise IdentifyInputError(f'{path}: too few samples: {len(t)} (need at least '
                                 f'{MIN_SAMPLES})')
    back = np.flatnonzero(np.diff(t) <= 0)
    if len(back):
        k = int(back[0]) + 1
        raise IdentifyInputError(f'{path}:{lines[k]}: {what} = {t[k]:.9g} does not increase '
                                 f'(previous {t[k - 1]:.9g}): the samples must be in time '
                                 'order, one per time')


def read_csv_input(path: Path, model, cutoff_hz: float | None = None,
                   currents: bool = False) -> IdentificationData:
    """Read a CSV of setpoints or of leg positions, with the measured forces."""
    header, values, lines = _read_columns(path)
    # The drive set fits the currents (the forces, when given, fix the power flow).
    measured = CURRENT_COLUMNS if currents else FORCE_COLUMNS
    optional = FORCE_COLUMNS if currents else CURRENT_COLUMNS
    legs = 'q4_1' in header or not set(INPUT_COLUMNS[1:]) & set(header)
    _check_columns(path, header, (LEG_POSITION_COLUMNS if legs else INPUT_COLUMNS) + measured,
                   optional)
    column = {name: values[:, header.index(name)] for name in header}
    t = column['t']
    check_times(path, t, lines)
    forces = (np.column_stack([column[name] for name in FORCE_COLUMNS])
              if 'f1' in column else None)
    measured_currents = (np.column_stack([column[name] for name in CURRENT_COLUMNS])
                         if currents else None)
    if not legs:
        if cutoff_hz is not None:
            raise IdentifyInputError('--cutoff applies to leg positions (a CSV of t, q4_1…) '
                                     'only')
        table = np.column_stack([column[name] for name in INPUT_COLUMNS])
        return IdentificationData(table, forces, measured_currents, str(path), 'setpoints')
    q4 = np.column_stack([column[name] for name in LEG_POSITION_COLUMNS[1:]])
    return from_leg_positions(path, model, t, q4, forces, measured_currents, cutoff_hz)


def from_leg_positions(path, model, t, q4, forces, currents=None, cutoff_hz=None
                       ) -> IdentificationData:
    """Setpoints of measured leg positions at a fixed rate; the forces filtered alike."""
    from . import leg_signals
    cutoff = leg_signals.DEFAULT_CUTOFF_HZ if cutoff_hz is None else cutoff_hz
    try:
        step = leg_signals.check_time(t)
        signals = leg_signals.setpoints_from_leg_positions(model, t, q4, cutoff)
        if forces is not None:
            forces = leg_signals.low_pass(forces, step, cutoff)
        if currents is not None:
            currents = leg_signals.low_pass(currents, step, cutoff)
    except ValueError as err:            # LegSignalError, ForwardKinematicsError
        raise IdentifyInputError(f'{path}: leg positions: {err}') from None
    return IdentificationData(
        signals.table, forces, currents, str(path), 'leg positions',
        [f'leg positions at {1.0 / step:.6g} Hz: forward kinematics, differentiation, a '
         f'zero-phase low-pass of {cutoff:g} Hz (positions and forces alike)'])


# ----- bag ------------------------------------------------------------------------------
class _Recorder:
    """
    Stands in for InverseDynamics in a SetpointStream: it keeps each setpoint's inputs.

    The stream does with the bag's messages what the node does (frames, stamps, the newest
    twist, acceleration and wrench, a wrench in the platform frame rotated into the base
    frame); the recorder's ``solve`` keeps the row instead of solving it.
    """

    def __init__(self):
        self.rows = []

    def solve(self, position, orientation, twist, accel, wrench=None, gravity=None):
        self.rows.append(np.concatenate([position, orientation, twist, accel,
                                         np.zeros(6) if wrench is None else wrench]))
        return len(self.rows) - 1


def bag_setpoints(path: Path):
    """
    Return (stamps (N,) ns, table rows (N, 25) without t, notes) of a bag's node inputs.

    As the node computes them (sync_policy latest); the rejected ones are left out and
    counted in the notes; trajectories (setpoint messages of N ≠ 1 points) are left out.
    """
    recorder = _Recorder()
    stream = setpoints.SetpointStream(recorder, 'latest', base_frame=BASE_FRAME,
                                      platform_frame=PLATFORM_FRAME)
    stamps, trajectories = [], 0
    for _, group in input_groups(path):
        for topic, raw in group:
            kind = INPUT_KINDS[topic]
            try:
                item = decode(topic, raw)
            except ValueError as err:                   # cdr.CdrError
                stream.malformed(kind, str(err))
                continue
            if kind == 'setpoint' and len(item.counts) != 1:
                trajectories += 1
                continue
            for outcome in getattr(stream, kind)(item):
                if isinstance(outcome, setpoints.Computed):
                    stamps.append(outcome.stamp)
    notes = []
    rejected = dict(stream.counters.rejected)
    if any(rejected.values()):
        notes.append('setpoints the node would reject, left out: ' + ', '.join(
            f'{reason} {count}' for reason, count in sorted(rejected.items()) if count))
    if trajectories:
        notes.append(f'{trajectories} trajectory message(s) (N ≠ 1 points) left out')
    rows = np.array(recorder.rows).reshape(-1, len(INPUT_COLUMNS) - 1)
    return np.array(stamps, dtype=np.int64), rows, notes


def measured_efforts(path: Path, topic: str) -> tuple[np.ndarray, np.ndarray]:
    """Return (stamps (M,) ns, efforts (M, 6) N) of the measured JointState topic."""
    types = bag_topics(path)
    if topic not in types:
        raise IdentifyInputError(f'{path}: no topic {topic} (topics: '
                                 f'{", ".join(sorted(types)) or "none"})')
    if types[topic] != JOINT_STATE:
        raise IdentifyInputError(f'{path}: topic {topic} has type {types[topic]}, expected '
                                 f'{JOINT_STATE}')
    stamps, efforts, order = [], [], None
    for _, _, raw in read_bag(path, {topic}):
        msg = deserialize(raw, JOINT_STATE)
        names = tuple(msg.name)
        if order is None or names != order[0]:
            missing = [name for name in ACTUATOR_NAMES if name not in names]
            if missing:
                raise IdentifyInputError(
                    f'{path}: {topic} at {len(stamps)}: measured names missing: '
                    f'{", ".join(missing)} (names: {", ".join(names) or "none"})')
            order = names, [names.index(name) for name in ACTUATOR_NAMES]
        effort = np.asarray(msg.effort, dtype=float)
        if len(effort) != len(names):
            raise IdentifyInputError(f'{path}: {topic} message {len(stamps)}: {len(effort)} '
                                     f'efforts for {len(names)} names (effort in N needed)')
        stamps.append(msg.header.stamp.sec * NS + msg.header.stamp.nanosec)
        efforts.append(effort[order[1]])
    if not stamps:
        raise IdentifyInputError(f'{path}: no {topic} messages')
    stamps, efforts = np.array(stamps, dtype=np.int64), np.array(efforts)
    if not np.all(np.isfinite(efforts)):
        k = int(np.flatnonzero(~np.isfinite(efforts).all(axis=1))[0])
        raise IdentifyInputError(f'{path}: {topic} message {k}: effort not finite '
                                 f'({efforts[k].tolist()})')
    back = np.flatnonzero(np.diff(stamps) <= 0)
    if len(back):
        k = int(back[0]) + 1
        raise IdentifyInputError(f'{path}: {topic} message {k}: stamp {stamps[k] / NS:.9f} s '
                                 f'does not increase (previous {stamps[k - 1] / NS:.9f} s)')
    return stamps, efforts


def match_by_stamp(stamps: np.ndarray, measured_stamps: np.ndarray, efforts: np.ndarray):
    """
    Return (matched setpoint indices, efforts at them) of measured efforts at setpoints.

    A setpoint with a measured message of its own stamp takes it; any other is linearly
    interpolated between the measured messages around it, unless they lie farther apart
    than MEASURED_GAP median measured periods; setpoints outside the measured span are
    left out.
    """
    inside = np.flatnonzero((stamps >= measured_stamps[0]) & (stamps <= measured_stamps[-1]))
    if len(measured_stamps) == 1:
        return inside, np.repeat(efforts, len(inside), axis=0)
    at = stamps[inside]
    right = np.clip(np.searchsorted(measured_stamps, at), 1, len(measured_stamps) - 1)
    left = right - 1
    span = (measured_stamps[right] - measured_stamps[left]).astype(float)
    period = float(np.median(np.diff(measured_stamps)))
    weight = (at - measured_stamps[left]) / span
    exact = measured_stamps[right] == at
    keep = (span <= MEASURED_GAP * period) | exact | (measured_stamps[left] == at)
    values = (efforts[left] * (1 - weight)[:, None] + efforts[right] * weight[:, None])
    return inside[keep], values[keep]


def read_bag_input(path: Path, topic: str) -> IdentificationData:
    """Read a bag's node inputs as setpoints, with the measured efforts matched to them."""
    try:
        if not set(ALL_INPUT_TOPICS) & bag_topics(path).keys():
            raise IdentifyInputError(f"{path}: none of the node's input topics "
                                     f'({", ".join(ALL_INPUT_TOPICS)})')
        stamps, rows, notes = bag_setpoints(path)
        measured_stamps, efforts = measured_efforts(path, topic)
    except BagError as err:
        raise IdentifyInputError(str(err)) from None
    if not len(stamps):
        raise IdentifyInputError(f'{path}: no setpoint the node would compute ('
                                 + '; '.join(notes) + ')')
    order = np.flatnonzero(np.diff(stamps) <= 0)
    if len(order):
        k = int(order[0]) + 1
        raise IdentifyInputError(f'{path}: setpoint {k}: stamp {stamps[k] / NS:.9f} s '
                                 'repeated (one measurement per stamp)')
    index, matched = match_by_stamp(stamps, measured_stamps, efforts)
    if len(index) < len(stamps):
        notes.append(f'{len(stamps) - len(index)} of {len(stamps)} setpoints without a '
                     f'measurement on {topic} (outside its span or in a gap) left out')
    t = (stamps[index] - stamps[0]) / NS
    check_times(f'{path} (setpoints matched to {topic})', t, index)
    table = np.column_stack([t, rows[index]])
    notes.insert(0, f"{len(stamps)} setpoints of the node's inputs, efforts of {topic} "
                    f'matched by stamp; t = 0 at {stamps[0] / NS:.9f} s')
    return IdentificationData(table, matched, None, str(path), 'bag', notes)
