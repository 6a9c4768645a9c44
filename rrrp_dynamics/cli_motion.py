"""
The command line's motion commands (issue 20): ``fk`` and ``excite``.

    rrrp-dynamics fk --input LEGS.csv --output POSES.csv [--model FILE] [--cutoff HZ]
                     [--no-filter]
    rrrp-dynamics excite --duration S --params payload[,friction,links] --output FILE.csv
                         [--rate HZ] [--model FILE] [--seed N] [--max-leg-speed M/S] ...

``fk``: leg positions (t, q4_1…q4_6, and optionally their rates qd4_1…qd4_6 and
accelerations qdd4_1…qdd4_6) → the platform's poses, twists and accelerations in
``solve``'s input columns (forward_kinematics, leg_signals).  ``excite``: an optimised
identification trajectory in the same columns (excite), with its condition number and the
paper spiral's.  ``cli`` registers them with ``add_motion_commands``; a bad option exits
with code 2, a bad input file or a sample without a pose with code 1 (``FILE:LINE:
reason``; nothing written).  Part of the command line (beside ``cli``, which imports it).
"""
from __future__ import annotations

import argparse
import csv
import math
from pathlib import Path
import sys

import numpy as np

from . import excite as excite_tool
from .csv_io import INPUT_COLUMNS, InputFileError, write_forces_csv
from .forward_kinematics import ForwardKinematics, ForwardKinematicsError, quaternions_xyzw
from .inertial_parameters import PARAMETER_SETS, parameter_sets
from .leg_signals import DEFAULT_CUTOFF_HZ, LegSignalError, setpoints_from_leg_positions
from .model import default_model, load_model

LEG_COLUMNS = ('t',) + tuple(f'q4_{j}' for j in range(1, 7))
RATE_COLUMNS = tuple(f'qd4_{j}' for j in range(1, 7))
ACCELERATION_COLUMNS = tuple(f'qdd4_{j}' for j in range(1, 7))


def add_motion_commands(sub):
    fk = sub.add_parser('fk', help='forward kinematics: measured leg positions q4 -> the '
                                   "platform's poses, twists, accelerations (solve's input)")
    fk.add_argument('--input', type=Path, required=True, metavar='LEGS.csv',
                    help='columns ' + ','.join(LEG_COLUMNS) + ' (m), optionally '
                         'qd4_1..qd4_6 (m/s) and qdd4_1..qdd4_6 (m/s²)')
    fk.add_argument('--output', type=Path, required=True, metavar='POSES.csv',
                    help='setpoints in the columns ' + ','.join(INPUT_COLUMNS))
    fk.add_argument('--model', type=Path, help='model YAML file (default: the paper model)')
    fk.add_argument('--cutoff', type=_positive_float, default=DEFAULT_CUTOFF_HZ, metavar='HZ',
                    help='without rate columns: the zero-phase low-pass before '
                         f'differentiating (default {DEFAULT_CUTOFF_HZ:g} Hz)')
    fk.add_argument('--no-filter', action='store_true',
                    help='without rate columns: differentiate q4 as it is (noise-free data)')
    fk.set_defaults(run=run_fk)

    excite = sub.add_parser('excite', help='an identification trajectory (a Fourier series '
                                           "optimised for the regressor) in solve's input")
    excite.add_argument('--duration', type=_positive_float, default=20.0, metavar='S',
                        help='seconds, from and back to rest at home (default 20)')
    excite.add_argument('--params', type=_sets, default=('payload',), metavar='SETS',
                        help=f'comma-separated, of {", ".join(PARAMETER_SETS)} (default '
                             'payload)')
    excite.add_argument('--output', type=Path, required=True, metavar='FILE.csv',
                        help='setpoints in the columns ' + ','.join(INPUT_COLUMNS))
    excite.add_argument('--rate', type=_positive_float, default=1000.0, metavar='HZ',
                        help='samples a second (default 1000)')
    excite.add_argument('--model', type=Path, help='model YAML file (default: the paper '
                                                   'model)')
    excite.add_argument('--seed', type=int, default=0, help='of the random starts (default 0)')
    excite.add_argument('--harmonics', type=int, default=excite_tool.DEFAULT_HARMONICS,
                        metavar='L', help='of the Fourier series (default '
                                          f'{excite_tool.DEFAULT_HARMONICS})')
    excite.add_argument('--base-frequency', type=_positive_float,
                        default=excite_tool.DEFAULT_BASE_FREQUENCY, metavar='HZ',
                        help=f'f_0 (default {excite_tool.DEFAULT_BASE_FREQUENCY:g} Hz)')
    excite.add_argument('--max-leg-speed', type=_positive_float,
                        default=excite_tool.DEFAULT_MAX_LEG_SPEED, metavar='M/S',
                        help=f'|q̇4| (default {excite_tool.DEFAULT_MAX_LEG_SPEED:g} m/s)')
    excite.add_argument('--max-leg-acceleration', type=_positive_float,
                        default=excite_tool.DEFAULT_MAX_LEG_ACCELERATION, metavar='M/S2',
                        help=f'|q̈4| (default {excite_tool.DEFAULT_MAX_LEG_ACCELERATION:g} '
                             'm/s²)')
    excite.add_argument('--max-force', type=_positive_float, metavar='N',
                        help="|f| of the actuators (default: the model's actuator.max_force)")
    excite.add_argument('--stroke-margin', type=float,
                        default=excite_tool.DEFAULT_STROKE_MARGIN, metavar='M',
                        help='kept inside each end of the stroke (default '
                             f'{excite_tool.DEFAULT_STROKE_MARGIN:g} m)')
    excite.add_argument('--time-budget', type=_positive_float,
                        default=excite_tool.DEFAULT_TIME_BUDGET, metavar='S',
                        help='seconds of optimisation (default '
                             f'{excite_tool.DEFAULT_TIME_BUDGET:g})')
    excite.set_defaults(run=run_excite)


def _positive_float(text: str) -> float:
    value = float(text)
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f'must be a positive number, got {text}')
    return value


def _sets(text: str) -> tuple:
    try:
        return parameter_sets(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


def read_leg_positions(path: Path) -> tuple:
    """Return (the columns by name, line numbers) of a leg-position CSV; InputFileError."""
    with open(path, newline='', encoding='utf-8') as stream:
        reader = csv.reader(stream)
        header = [name.strip() for name in next(reader, [])]
        missing = [name for name in LEG_COLUMNS if name not in header]
        if missing:
            raise InputFileError(f'{path}:1: missing column(s) {", ".join(missing)} (expected '
                                 f'{",".join(LEG_COLUMNS)}[,qd4_1..qd4_6,qdd4_1..qdd4_6])')
        rates = [name in header for name in RATE_COLUMNS + ACCELERATION_COLUMNS]
        if any(rates) and not all(rates):
            raise InputFileError(f'{path}:1: give all of qd4_1..qd4_6 and qdd4_1..qdd4_6 or '
                                 'none of them')
        rows, lines = [], []
        for row in reader:
            if not row or all(not cell.strip() for cell in row):
                continue
            if len(row) != len(header):
                raise InputFileError(f'{path}:{reader.line_num}: expected {len(header)} '
                                     f'values, got {len(row)}')
            values = []
            for name, cell in zip(header, row):
                try:
                    value = float(cell)
                except ValueError:
                    raise InputFileError(f'{path}:{reader.line_num}: column {name}: not a '
                                         f'number: {cell.strip()!r}') from None
                if not math.isfinite(value):
                    raise InputFileError(f'{path}:{reader.line_num}: column {name}: not '
                                         f'finite: {cell.strip()!r}')
                values.append(value)
            rows.append(values)
            lines.append(reader.line_num)
    if not rows:
        raise InputFileError(f'{path}: no data rows after the header')
    table = np.array(rows)
    return {name: table[:, k] for k, name in enumerate(header)}, np.array(lines)


def run_fk(args) -> int:
    model = load_model(args.model) if args.model else default_model()
    columns, lines = read_leg_positions(args.input)
    t = columns['t']
    q4 = np.column_stack([columns[name] for name in LEG_COLUMNS[1:]])
    try:
        if RATE_COLUMNS[0] in columns:
            qd4 = np.column_stack([columns[name] for name in RATE_COLUMNS])
            qdd4 = np.column_stack([columns[name] for name in ACCELERATION_COLUMNS])
            positions, rotations, twists, accels = ForwardKinematics(model).motion_stream(
                q4, qd4, qdd4)
            table = np.zeros((len(t), len(INPUT_COLUMNS)))
            table[:, 0], table[:, 1:4] = t, positions
            table[:, 4:8], table[:, 8:14], table[:, 14:20] = (quaternions_xyzw(rotations),
                                                              twists, accels)
            how = 'the rates given'
        else:
            cutoff = None if args.no_filter else args.cutoff
            table = setpoints_from_leg_positions(model, t, q4, cutoff).table
            how = ('differentiated without a filter' if cutoff is None
                   else f'a zero-phase low-pass of {cutoff:g} Hz, differentiated')
    except ForwardKinematicsError as err:
        raise InputFileError(f'{args.input}:{lines[err.sample]}: {err}') from None
    except LegSignalError as err:
        raise InputFileError(f'{args.input}: {err}') from None
    write_forces_csv(args.output, table, INPUT_COLUMNS)
    print(f'{len(t)} samples of leg positions ({how}) -> poses, twists, accelerations; '
          f'wrote {args.output}')
    return 0


def run_excite(args) -> int:
    model = load_model(args.model) if args.model else default_model()
    try:
        made = excite_tool.design(
            model, args.duration, args.params, args.rate, seed=args.seed,
            harmonics=args.harmonics, base_frequency=args.base_frequency,
            max_leg_speed=args.max_leg_speed, max_leg_acceleration=args.max_leg_acceleration,
            max_force=args.max_force, stroke_margin=args.stroke_margin,
            time_budget=args.time_budget)
    except excite_tool.ExcitationError as err:
        print(f'rrrp-dynamics: error: excite: {err}', file=sys.stderr)
        return 2
    spiral = excite_tool.condition_number(model, excite_tool.paper_spiral_table(model),
                                          args.params)
    write_forces_csv(args.output, made.table, INPUT_COLUMNS)
    found = made.peaks
    print(f'excite: {args.duration:g} s at {args.rate:g} Hz ({len(made.table)} setpoints), '
          f'{args.harmonics} harmonics of {args.base_frequency:g} Hz, from and back to rest '
          f'at home; {made.evaluations} evaluations')
    print(f'condition number of the base columns for {",".join(args.params)}: '
          f'{made.condition_number:.4g} (the paper spiral: {spiral:.4g}, '
          f'{spiral / made.condition_number:.3g} times as large)')
    print(f'q4 in [{found["q4_min"]:.4f}, {found["q4_max"]:.4f}] m, |q̇4| ≤ '
          f'{found["leg_speed"]:.4g} m/s, |q̈4| ≤ {found["leg_acceleration"]:.4g} m/s², '
          f'|f| ≤ {found["force"]:.4g} N')
    print(f'wrote {args.output}')
    return 0
