"""
The command line, ``rrrp-dynamics``: the top of the package (nothing imports it).

    rrrp-dynamics paper --condition 3 [--csv FILE] [--model FILE] [--drive]
    rrrp-dynamics solve --input IN.csv --output OUT.csv [--model FILE] [--gravity GX GY GZ]
                        [--solver gmres|direct|block] [--formulation exact|paper]
                        [--jobs N] [--drive]
    rrrp-dynamics make-bag (--condition {1,2,3} [--rate HZ] | --input TRAJ.csv) --out DIR
                           [--storage sqlite3|mcap]
    rrrp-dynamics replay IN_BAG --out OUT_BAG [--offline | --live] [--rate-scale S] ...
    rrrp-dynamics compare BAG_A BAG_B [--tol N]
    rrrp-dynamics plot BAG_OR_CSV --out FILE.png [--compare OTHER_BAG_OR_CSV]
    rrrp-dynamics demo [--out DIR] [--rate HZ] [--ready-timeout S]
    rrrp-dynamics compile [--check]
    rrrp-dynamics describe --format urdf|mjcf [--model FILE] [--output FILE] [--drive]
    rrrp-dynamics simulate [--trajectory paper|FILE.csv] [--condition N] [--speed S]
                           [--controller pd,pd+ff,ff] [--rate HZ] [--delay N] [--out DIR] ...

Builds the argparse parser, registers every subcommand and turns its options into calls of
the tools (``solve``, ``input_bags``, ``replay``, ``live_replay``, ``compare``, ``plot``,
``demo``), which get a model or an ``InverseDynamics``, never the parsed arguments.  May
import anything in the package.  Only ``replay --live`` and ``demo`` need ROS (rclpy is
imported when they run).

Errors in an input CSV are reported as ``FILE:LINE: reason`` with exit code 1; nothing
half-written is left behind (the output is written to a temporary file and renamed at the
end).  Bad options or a bad model file exit with code 2 (``--drive`` with a model without
an ``actuator.drive`` section too).  A bag command's error is one
line, exit 1 (``compare``: 2).
"""
from __future__ import annotations

import argparse
import math
import os
from pathlib import Path
import sys
import threading
import time

from . import compare as compare_tool
from . import demo as demo_tool
from . import kernel_cache
from . import plot as plot_tool
from . import setpoints
from .cli_identify import add_identify_command
from .cli_motion import add_motion_commands
from .cli_regressor import add_regressor_commands
from .cli_twin import add_twin_commands
from .csv_io import INPUT_COLUMNS, InputFileError, OUTPUT_COLUMNS, write_forces_csv
from .dynamics import FORMULATIONS, InverseDynamics, SOLVERS
from .errors import ModelError
from .input_bags import csv_setpoints, paper_custom_data, paper_setpoints
from .live_replay import replay_live
from .model import default_model, load_model
from .replay import DEFAULT_INPUT_TIMEOUT, replay_offline
from .rosbag_io import (BAG_FORMATS, BagError, CUSTOM_SOURCE, make_bag, recorded_gravity,
                        STORAGES)
from .solve import paper_forces, result_header, solve_file


#: Commands that never run a kernel (no compile before them).
_NO_KERNELS = ('compare', 'plot', 'compile', 'describe')


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        if args.command not in _NO_KERNELS:
            prepare_kernels()
        return args.run(args)
    except BrokenPipeError:                       # e.g. `rrrp-dynamics paper | head`
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1
    except ModelError as err:
        print(f'rrrp-dynamics: error: model: {err}', file=sys.stderr)
        return 2
    except DriveOptionError as err:
        print(f'rrrp-dynamics: error: {err}', file=sys.stderr)
        return 2
    except (InputFileError, OSError) as err:
        print(f'rrrp-dynamics: error: {err}', file=sys.stderr)
        return 1


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='rrrp-dynamics',
        description='Inverse dynamics of the 6-RR-RP-RR parallel manipulator (offline tools).')
    sub = parser.add_subparsers(dest='command', required=True, metavar='COMMAND')

    paper = sub.add_parser('paper', help="the paper's trajectory and condition: t and the six "
                                         'actuator forces')
    paper.add_argument('--condition', type=int, choices=(1, 2, 3), default=3,
                       help='1: inertia only, 2: + gravity, 3: + external load (default 3)')
    paper.add_argument('--csv', type=Path, help='also write the table to this CSV file')
    add_model_options(paper)
    add_drive_option(paper)
    paper.set_defaults(run=run_paper)

    solve = sub.add_parser('solve', help='actuator forces for every setpoint of a CSV file')
    solve.add_argument('--input', type=Path, required=True,
                       help='input CSV with the header ' + ','.join(INPUT_COLUMNS))
    solve.add_argument('--output', type=Path, required=True,
                       help='output CSV with the header ' + ','.join(OUTPUT_COLUMNS))
    add_model_options(solve)
    solve.add_argument('--gravity', type=float, nargs=3, metavar=('GX', 'GY', 'GZ'),
                       help="gravity in the base frame (default: the model's, (0, 0, -9.8))")
    solve.add_argument('--jobs', type=_positive_int, default=None,
                       help='threads that solve parts of the file in parallel (default: all '
                            'cores, or NUMBA_NUM_THREADS; each part warm-starts on its own)')
    add_drive_option(solve)
    solve.set_defaults(run=run_solve)
    add_bag_commands(sub)
    compile_kernels = sub.add_parser(
        'compile', help='compile the core kernels into their cache now (the install step '
                        'runs it; without it the first start compiles)')
    compile_kernels.add_argument('--check', action='store_true',
                                 help='only say whether they are compiled (exit 1: not yet)')
    compile_kernels.set_defaults(run=run_compile)
    add_twin_commands(sub)
    add_regressor_commands(sub)
    add_motion_commands(sub)
    add_identify_command(sub)
    return parser


# ----- the compiled kernels --------------------------------------------------------------
class _Progress:
    """Compile progress on stderr: its lines, and on a terminal a line that ticks the seconds."""

    def __init__(self):
        self._tty, self._since = sys.stderr.isatty(), time.monotonic()
        self._done = threading.Event()
        if self._tty:
            threading.Thread(target=self._tick, daemon=True).start()

    def __call__(self, line: str):
        self._since = time.monotonic()
        print(('\r\033[K' if self._tty else '') + f'rrrp-dynamics: {line}', file=sys.stderr,
              flush=True)

    def _tick(self):
        while not self._done.wait(1.0):
            print(f'\r\033[Krrrp-dynamics: … {time.monotonic() - self._since:.0f} s',
                  end='', file=sys.stderr, flush=True)

    def close(self):
        self._done.set()
        if self._tty:
            print('\r\033[K', end='', file=sys.stderr, flush=True)


def prepare_kernels(load: bool = False) -> dict:
    """
    Compile the core kernels if they are missing, saying so, with the progress.

    When they are compiled, each loads at its first use (a command loads only those it
    uses), or now with ``load``.
    """
    from . import dynamics  # noqa: F401  (defines every entry kernel)
    if kernel_cache.compile_needed() is None:
        return kernel_cache.prepare() if load else {}
    progress = _Progress()
    try:
        return kernel_cache.prepare(progress)
    finally:
        progress.close()


def run_compile(args) -> int:
    directory = kernel_cache.cache_directory()
    reason = kernel_cache.compile_needed()
    if args.check:
        state = (f'are compiled in {directory}' if reason is None
                 else f'need a compile: {reason}')
        print(f'rrrp-dynamics: the core kernels {state}')
        return 0 if reason is None else 1
    began = time.perf_counter()
    seconds = prepare_kernels(load=True)
    if reason is None:
        print(f'rrrp-dynamics: the core kernels are compiled already, in {directory} (loaded '
              f'in {sum(seconds.values()):.2f} s)')
    else:
        split = ', '.join(f'{name} {value:.1f} s' for name, value in seconds.items())
        print(f'rrrp-dynamics: compiled the core kernels in {time.perf_counter() - began:.1f} s '
              f'({split}; {kernel_cache.SEPARATE_KERNEL} beside the others with two CPUs) '
              f'into {directory}')
    return 0


def add_bag_commands(sub):
    """Register make-bag, replay, compare, plot and demo on the subparsers."""
    make = sub.add_parser('make-bag', help="a bag of the node's input topics from the paper's "
                                           'trajectory or a setpoint CSV')
    source = make.add_mutually_exclusive_group(required=True)
    source.add_argument('--condition', type=int, choices=(1, 2, 3),
                        help="the paper's trajectory and condition (spec §6)")
    source.add_argument('--input', type=Path, metavar='TRAJ.csv',
                        help='setpoints in the solve format (' + ','.join(INPUT_COLUMNS)
                             + '); stamps from t, wrench in the base frame')
    make.add_argument('--rate', type=float, metavar='HZ',
                      help="with --condition: resample the 3 s at HZ (default: the paper's "
                           '31 samples, 10 Hz)')
    make.add_argument('--out', type=Path, required=True, help='the bag directory to create')
    make.add_argument('--storage', choices=STORAGES, default='sqlite3',
                      help='storage plugin (default sqlite3)')
    make.add_argument('--format', choices=tuple(BAG_FORMATS), default='four',
                      help='four: pose_setpoint, twist_setpoint, accel_setpoint, '
                           'external_wrench (default); setpoint: external_wrench and the '
                           'one-message setpoint (MultiDOFJointTrajectory)')
    make.add_argument('--model', type=Path,
                      help='model YAML (home height and gravity; default: the paper model)')
    make.set_defaults(run=reporting_errors(run_make_bag))

    replay = sub.add_parser('replay', help="the node's outputs for every input of a bag, "
                                           'computed offline or by a running node')
    replay.add_argument('in_bag', type=Path, metavar='IN_BAG')
    replay.add_argument('--out', type=Path, required=True, metavar='OUT_BAG',
                        help='the output bag to create')
    mode = replay.add_mutually_exclusive_group()
    mode.add_argument('--offline', dest='live', action='store_false',
                      help='run the core in this process (default)')
    mode.add_argument('--live', action='store_true',
                      help='send the inputs to a running inverse_dynamics_node and record '
                           'its outputs')
    replay.add_argument('--rate-scale', type=float, metavar='S',
                        help='--live: no faster than the recorded timing, S times as fast '
                             '(default: as fast as the node keeps up); lockstep either way')
    replay.add_argument('--timeout', type=float, default=5.0,
                        help='--live: seconds to wait for the outputs of a setpoint (default 5)')
    replay.add_argument('--namespace', default='',
                        help="--live: the node's namespace (default: the root)")
    replay.add_argument('--sync-policy', choices=setpoints.SYNC_POLICIES,
                        help="--offline: the node's sync_policy to reproduce (default latest)")
    replay.add_argument('--input-timeout', type=float, metavar='S',
                        help="--offline: the node's input_timeout to reproduce (default "
                             f'{DEFAULT_INPUT_TIMEOUT:g} s)')
    add_model_options_for_offline(replay)
    replay.add_argument('--max-motor-torque', type=float, metavar='NM',
                        help="--offline: the node's max_motor_torque to reproduce (N·m; "
                             'default 0 = no bound; needs a model with a drive)')
    replay.add_argument('--storage', choices=STORAGES, default='sqlite3',
                        help='storage of the output bag (default sqlite3)')
    replay.set_defaults(run=reporting_errors(run_replay), live=False)

    compare = sub.add_parser('compare', help='compare the outputs of two bags by stamp '
                                             '(exit 1 when they differ)')
    compare.add_argument('bag_a', type=Path, metavar='BAG_A')
    compare.add_argument('bag_b', type=Path, metavar='BAG_B')
    compare.add_argument('--tol', type=float, default=1e-6, metavar='N',
                         help='largest allowed difference, N and N·m (default 1e-6)')
    compare.set_defaults(run=reporting_errors(run_compare, exit_code=2))

    plot = sub.add_parser('plot', help='plot the six actuator forces against time (PNG)')
    plot.add_argument('source', type=Path, metavar='BAG_OR_CSV',
                      help='an output bag or a forces CSV (t,f1..f6)')
    plot.add_argument('--out', type=Path, required=True, help='the image file to write')
    plot.add_argument('--compare', type=Path, metavar='BAG_OR_CSV',
                      help='also plot the difference to this bag or CSV')
    plot.set_defaults(run=reporting_errors(run_plot))

    demo = sub.add_parser('demo', help="the main job: the paper's condition 3 through the live "
                                       'node; forces CSV, output bag and plot')
    demo.add_argument('--out', type=Path, default=Path('demo_output'),
                      help='directory for the results (default ./demo_output)')
    demo.add_argument('--rate', type=float, metavar='HZ',
                      help="resample the trajectory at HZ (default: the paper's 31 samples)")
    demo.add_argument('--ready-timeout', type=float, default=600.0, metavar='S',
                      help='seconds to wait for the node to log its ready line (a first start '
                           'compiles its kernels; default 600)')
    demo.add_argument('--discovery-timeout', type=float, default=60.0, metavar='S',
                      help='seconds to wait, once the node is ready, for DDS to connect it '
                           '(default 60)')
    demo.add_argument('--format', choices=tuple(BAG_FORMATS), default='four',
                      help='the input form sent to the node: four topics (default) or the '
                           'one-message setpoint; the other is checked offline')
    demo.set_defaults(run=reporting_errors(run_demo))


def reporting_errors(run, exit_code: int = 1):
    """Wrap a command's run(args): a BagError is printed as one line, exit ``exit_code``."""
    def wrapped(args) -> int:
        try:
            return run(args)
        except BagError as err:
            print(f'rrrp-dynamics: error: {err}', file=sys.stderr)
            return exit_code
    return wrapped


def _positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f'must be at least 1, got {value}')
    return value


def add_model_options(parser: argparse.ArgumentParser):
    parser.add_argument('--model', type=Path, help='model YAML file (default: the paper model)')
    parser.add_argument('--solver', choices=SOLVERS, default='gmres',
                        help='linear solver: gmres (default, preconditioned), direct (sparse '
                             'LU), block (the block elimination of each matrix, exact)')
    parser.add_argument('--formulation', choices=FORMULATIONS, default='exact',
                        help='exact: 156 unknowns, exact rigid-body physics (default); '
                             "paper: the paper's 150 unknowns")


def add_drive_option(parser: argparse.ArgumentParser):
    parser.add_argument('--drive', action='store_true',
                        help="also the motor torques tau1..tau6 (N·m) and, with the drive's "
                             "torque_constant, currents i1..i6 (A) of the model's "
                             'actuator.drive (see config/example_drive_6rrrprr.yaml)')


class DriveOptionError(Exception):
    """--drive or --max-motor-torque that cannot be used (exit 2): the message says why."""


def make_dynamics(args, gravity=None, max_motor_torque=None) -> InverseDynamics:
    model = load_model(args.model) if args.model else default_model()
    if gravity is not None and not all(math.isfinite(g) for g in gravity):
        raise InputFileError(f'--gravity must be finite, got {list(gravity)}')
    if max_motor_torque is not None and not (math.isfinite(max_motor_torque)
                                             and max_motor_torque >= 0):
        raise DriveOptionError(f'--max-motor-torque must be finite and ≥ 0, got '
                               f'{max_motor_torque!r}')
    if (getattr(args, 'drive', False) or max_motor_torque) and model.drive is None:
        option = '--drive' if getattr(args, 'drive', False) else '--max-motor-torque'
        raise DriveOptionError(f'{option}: the model {model.source} has no actuator.drive '
                               'section (see config/example_drive_6rrrprr.yaml)')
    return InverseDynamics(model, formulation=args.formulation, solver=args.solver,
                           gravity=gravity, max_motor_torque=max_motor_torque)


def add_model_options_for_offline(parser):
    add_model_options(parser)
    parser.add_argument('--gravity', type=float, nargs=3, metavar=('GX', 'GY', 'GZ'),
                        help="--offline: gravity in the base frame (default: the bag's "
                             "recorded condition gravity, else the model's)")


# ----- paper and solve --------------------------------------------------------------
def run_paper(args) -> int:
    dynamics = make_dynamics(args)
    rows = paper_forces(dynamics, args.condition, args.drive)
    columns = result_header(dynamics, args.drive)
    if args.csv:
        write_forces_csv(args.csv, rows, columns)
    print(f'Paper condition {args.condition} ({args.formulation} formulation, {args.solver}): '
          'actuator forces f_4jz (N)'
          + (', motor torques τ_m (N·m)' if args.drive else '')
          + (', motor currents i_m (A)' if len(columns) > 13 else ''))
    print(f"{'t (s)':>6} " + ' '.join(f'{name:>11}' for name in columns[1:]))
    for row in rows:
        print(f'{row[0]:6.2f} ' + ' '.join(f'{f:11.6f}' for f in row[1:]))
    if args.csv:
        print(f'wrote {args.csv}')
    return 0


def run_solve(args) -> int:
    dynamics = make_dynamics(args, args.gravity)
    count = solve_file(dynamics, args.input, args.output, args.jobs, args.drive)
    print(f'{count} setpoints solved, wrote {args.output}')
    return 0


# ----- bags, plot, demo ----------------------------------------------------------------
def run_make_bag(args) -> int:
    model = load_model(args.model) if args.model else default_model()
    if args.condition is not None:
        setpoints, gravity = paper_setpoints(args.condition, args.rate, model)
        custom = paper_custom_data(args.condition, gravity)
        what = f'paper condition {args.condition}, gravity {list(map(float, gravity))}'
    else:
        if args.rate is not None:
            raise BagError('--rate applies to --condition only (a CSV has its own times)')
        setpoints = csv_setpoints(args.input)
        custom = {CUSTOM_SOURCE: f'csv {args.input.name}'}
        what = f'{args.input} (the bag carries no gravity)'
    count = make_bag(args.out, setpoints, args.storage, custom, args.format)
    print(f'wrote {args.out}: {len(setpoints)} setpoints, {count} messages on '
          f'{len(BAG_FORMATS[args.format])} topics ({args.storage}, format {args.format}); '
          f'{what}')
    return 0


def run_replay(args) -> int:
    if args.live:
        offline_only = [option for option, value in (
            ('--model', args.model), ('--gravity', args.gravity),
            ('--sync-policy', args.sync_policy), ('--input-timeout', args.input_timeout),
            ('--max-motor-torque', args.max_motor_torque))
            if value is not None]
        if offline_only:
            raise BagError(f'{", ".join(offline_only)}: --offline only (a live node has its '
                           'own parameters)')
        summary = replay_live(args.in_bag, args.out, rate_scale=args.rate_scale,
                              storage=args.storage, namespace=args.namespace,
                              timeout=args.timeout)
        mode = 'live'
    else:
        if args.rate_scale is not None:
            raise BagError('--rate-scale applies to --live only')
        gravity = args.gravity if args.gravity is not None else recorded_gravity(args.in_bag)
        dynamics = make_dynamics(args, gravity, args.max_motor_torque)
        summary = replay_offline(
            args.in_bag, args.out, dynamics, args.sync_policy or 'latest', args.storage,
            DEFAULT_INPUT_TIMEOUT if args.input_timeout is None else args.input_timeout)
        mode = f'offline, gravity {dynamics.gravity.tolist()}'
    print(f'replay ({mode}): ' + '; '.join(summary.lines()))
    print(f'wrote {args.out} ({summary.messages_written} messages)')
    return 0 if summary.rejects == 0 else 1


def run_compare(args) -> int:
    return compare_tool.compare_bags(args.bag_a, args.bag_b, args.tol)


def run_plot(args) -> int:
    plot_tool.plot_forces(args.source, args.out, args.compare)
    print(f'wrote {args.out}')
    return 0


def run_demo(args) -> int:
    return demo_tool.run_demo(args.out, args.rate, args.discovery_timeout, args.format,
                              ready_timeout=args.ready_timeout)


if __name__ == '__main__':
    sys.exit(main())
