"""
The command line's regressor command (issue 20): ``base-parameters``.

    rrrp-dynamics base-parameters --params links[,payload,friction,drive] [--model FILE]
                                  [--formulation exact|paper] [--samples N] [--seed N]
                                  [--tolerance T]

The identifiable combinations of the parameter sets on a rich excitation of the model
(base_parameters, doc/regressor.md): the rank, the condition number of the base columns,
each base parameter by name and the unidentifiable names.  ``cli`` registers it with
``add_regressor_commands``; a bad option exits with code 2 (a bad model file too,
``cli.main``; ``drive`` without a drive and its torque constant too), an excitation outside
the model's workspace with code 1.  Part of the command line (beside ``cli``, which imports it).
"""
from __future__ import annotations

import argparse
from pathlib import Path
import sys

from .base_parameters import base_parameters, excitation, RANK_TOLERANCE
from .dynamics import FORMULATIONS, InverseDynamics
from .errors import SetpointError
from .inertial_parameters import PARAMETER_SETS, parameter_sets
from .model import default_model, load_model


def add_regressor_commands(sub):
    command = sub.add_parser('base-parameters',
                             help='the identifiable combinations of parameter sets '
                                  '(doc/regressor.md)')
    command.add_argument('--params', type=_sets, required=True, metavar='SETS',
                         help=f'comma-separated, of {", ".join(PARAMETER_SETS)}')
    command.add_argument('--model', type=Path, help='model YAML file (default: the paper '
                                                    'model)')
    command.add_argument('--formulation', choices=FORMULATIONS, default='exact',
                         help='exact (default) or paper')
    command.add_argument('--samples', type=_at_least(50), default=4000, metavar='N',
                         help='setpoints of the random smooth excitation (default 4000)')
    command.add_argument('--seed', type=int, default=0, help='of the excitation (default 0)')
    command.add_argument('--tolerance', type=float, default=RANK_TOLERANCE, metavar='T',
                         help=f'of the numerical rank (default {RANK_TOLERANCE:g})')
    command.set_defaults(run=run_base_parameters)


def _sets(text: str) -> tuple:
    try:
        return parameter_sets(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


def _at_least(smallest: int):
    def number(text: str) -> int:
        value = int(text)
        if value < smallest:
            raise argparse.ArgumentTypeError(f'must be at least {smallest}, got {value}')
        return value
    return number


def run_base_parameters(args) -> int:
    model = load_model(args.model) if args.model else default_model()
    dynamics = InverseDynamics(model, formulation=args.formulation)
    try:
        regressor = dynamics.regressor(excitation(model, args.samples, args.seed), args.params)
        base = base_parameters(regressor.matrix, regressor.names, args.tolerance)
    except SetpointError as err:          # the excitation leaves this model's workspace
        print(f'rrrp-dynamics: error: base-parameters: the excitation, setpoint {err.row}: '
              f'{err}', file=sys.stderr)
        return 1
    except ValueError as err:             # e.g. drive without a drive, a bad tolerance
        print(f'rrrp-dynamics: error: base-parameters: {err}', file=sys.stderr)
        return 2
    print(f'base parameters of {",".join(args.params)} ({regressor.measured}s; model '
          f'{model.source}, {args.formulation} formulation, {args.samples} setpoints of a '
          'random smooth motion about home)')
    print(f'rank {base.rank} of {len(base.names)}; condition number of the base columns '
          f'(unit norm) {base.condition_number:.4g}; rank tolerance {base.tolerance:g}')
    for text in base.combinations:
        print(f'  {text}')
    print('unidentifiable: ' + (', '.join(base.unidentifiable) or 'none'))
    return 0
