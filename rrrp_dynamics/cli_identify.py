"""
The command line's ``identify`` (issue 20): a model's parameter sets fitted to measurements.

    rrrp-dynamics identify --input FILE.csv|BAG --params payload[,friction,links,drive]
                           [--model BASE] --output FITTED.yaml [--validate 0.2]
                           [--cutoff HZ] [--measured-topic T] [--report DIR]

``cli`` registers it with ``add_identify_command``.  The input is read by
``identify_input``, fitted by ``identification``; the output is the base model with the
fitted values (a model file the node loads as it is), the report goes to stdout and, with
--report, to DIR (report.txt, forces.csv, forces.png).  Bad input or data that cannot
identify the parameters: one line on stderr, exit 1, nothing written; bad options or a bad
model file exit 2 (doc/identify.md).  Part of the command line (beside ``cli``, which
imports it; it imports no other part of it).
"""
from __future__ import annotations

import argparse
import math
from pathlib import Path
import sys

import numpy as np

from . import identification
from .csv_io import write_forces_csv
from .identify_input import read_input
from .model import default_model, load_model
from .plot import PlotError


def add_identify_command(sub):
    identify = sub.add_parser('identify', help='fit parameter sets of the model (payload, '
                                               'friction, links, drive) to measured forces')
    identify.add_argument('--input', type=Path, required=True, metavar='FILE.csv|BAG',
                          help="solve's input columns + f1..f6 (N) [+ i1..i6 (A)]; or t, "
                               'q4_1..q4_6 + f1..f6 (leg positions at a fixed rate); or a '
                               "bag of the node's inputs with --measured-topic")
    identify.add_argument('--params', type=_params, required=True, metavar='SETS',
                          help='comma-separated, of ' + ', '.join(identification.PARAMETER_SETS))
    identify.add_argument('--model', type=Path, metavar='BASE',
                          help='the base model YAML (default: the paper model); its values '
                               'are kept for all else')
    identify.add_argument('--output', type=Path, required=True, metavar='FITTED.yaml',
                          help='the fitted model file to write')
    identify.add_argument('--validate', type=_fraction, default=0.2, metavar='FRACTION',
                          help='hold out the last FRACTION in time (not fitted; default 0.2)')
    identify.add_argument('--cutoff', type=_positive_float, metavar='HZ',
                          help='leg positions: the zero-phase filter cut-off (doc/identify.md)')
    identify.add_argument('--measured-topic', metavar='TOPIC',
                          help='bag: the measured sensor_msgs/JointState (names '
                               'leg<j>_actuator, effort in N)')
    identify.add_argument('--report', type=Path, metavar='DIR',
                          help='also write report.txt, forces.csv and forces.png here')
    identify.set_defaults(run=run_identify)


def _params(text: str) -> tuple:
    try:
        return identification.parse_params(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


def _fraction(text: str) -> float:
    value = float(text)
    if not 0 <= value < 1:
        raise argparse.ArgumentTypeError(f'must be in [0, 1), got {text}')
    return value


def _positive_float(text: str) -> float:
    value = float(text)
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f'must be a positive number, got {text}')
    return value


def _error(text: str) -> int:
    print(f'rrrp-dynamics: error: {text}', file=sys.stderr)
    return 1


def run_identify(args) -> int:
    model = load_model(args.model) if args.model else default_model()
    parent = args.output.parent if str(args.output.parent) else Path('.')
    if not parent.is_dir():
        return _error(f'--output {args.output}: {parent} is not a directory')
    data = read_input(args.input, model, args.cutoff, args.measured_topic,
                      'drive' in args.params)
    try:
        result = identification.fit(model, data, args.params, args.validate)
    except identification.IdentificationError as err:
        return _error(f'{args.input}: {err}')
    lines = identification.report_lines(result, data)
    print('\n'.join(lines))
    if args.report is not None:
        _write_report(args.report, result, lines, data)
    if result.problems:
        return _error(f'{args.input}: the fit is not physically consistent, {args.output} not '
                      f'written: {"; ".join(result.problems)}')
    header = (f'Fitted by rrrp-dynamics identify --params {",".join(args.params)} from '
              f'{args.input}\n(base model {model.source}; {result.fitted_samples} samples '
              f'fitted, {len(data) - result.fitted_samples} held out)')
    identification.write_model(result, args.output, header)
    print(f'wrote {args.output}')
    return 0


def _write_report(directory: Path, result, lines, data):
    directory.mkdir(parents=True, exist_ok=True)
    (directory / 'report.txt').write_text('\n'.join(lines) + '\n', encoding='utf-8')
    columns = (('t',) + tuple(f'measured{j}' for j in range(1, 7))
               + tuple(f'predicted{j}' for j in range(1, 7)))
    write_forces_csv(directory / 'forces.csv',
                     np.column_stack([result.t, result.measured, result.predicted]), columns)
    try:
        identification.plot_fit(result, directory / 'forces.png',
                                f'identify {",".join(result.params)}: {Path(data.source).name}')
    except PlotError as err:
        print(f'rrrp-dynamics: warning: no forces.png: {err}', file=sys.stderr)
    print(f'wrote {directory}/report.txt, forces.csv'
          + (', forces.png' if (directory / 'forces.png').exists() else ''))
