"""The offline command line, ``rrrp-dynamics`` (no ROS needed).

    rrrp-dynamics paper --condition 3 [--csv FILE]
    rrrp-dynamics solve --input IN.csv --output OUT.csv [--model FILE] [--gravity GX GY GZ]
                        [--solver gmres|direct|block] [--formulation exact|paper]
                        [--jobs N]

Errors in the input are reported as ``FILE:LINE: reason`` with exit code 1; nothing
half-written is left behind (the output is written to a temporary file and renamed at the
end).  Bad options or a bad model file exit with code 2.
"""
from __future__ import annotations

import argparse
import csv
import math
import multiprocessing
import os
import re
import sys
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from . import bag
from .dynamics import FORMULATIONS, SOLVERS, InverseDynamics
from .errors import ModelError, SetpointError
from .model import default_model, load_model
from .trajectory import PAPER_TIMES, paper_condition

INPUT_COLUMNS = ('t', 'px', 'py', 'pz', 'qx', 'qy', 'qz', 'qw', 'vx', 'vy', 'vz', 'wx', 'wy',
                 'wz', 'ax', 'ay', 'az', 'alx', 'aly', 'alz', 'fx', 'fy', 'fz', 'mx', 'my', 'mz')
OUTPUT_COLUMNS = ('t', 'f1', 'f2', 'f3', 'f4', 'f5', 'f6')


class InputFileError(Exception):
    """A problem with the input CSV: the message is ``FILE:LINE: reason``."""


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.run(args)
    except BrokenPipeError:                       # e.g. `rrrp-dynamics paper | head`
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1
    except ModelError as err:
        print(f'rrrp-dynamics: error: model: {err}', file=sys.stderr)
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
    paper.set_defaults(run=run_paper)

    solve = sub.add_parser('solve', help='actuator forces for every setpoint of a CSV file')
    solve.add_argument('--input', type=Path, required=True,
                       help='input CSV with the header ' + ','.join(INPUT_COLUMNS))
    solve.add_argument('--output', type=Path, required=True,
                       help='output CSV with the header ' + ','.join(OUTPUT_COLUMNS))
    add_model_options(solve)
    solve.add_argument('--gravity', type=float, nargs=3, metavar=('GX', 'GY', 'GZ'),
                       help="gravity in the base frame (default: the model's, (0, 0, -9.8))")
    solve.add_argument('--jobs', type=_positive_int, default=1,
                       help='processes that solve parts of the file in parallel (default 1; '
                            'each part warm-starts on its own)')
    solve.set_defaults(run=run_solve)
    bag.add_commands(sub)
    return parser


def _positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f'must be at least 1, got {value}')
    return value


def add_model_options(parser: argparse.ArgumentParser):
    parser.add_argument('--model', type=Path, help='model YAML file (default: the paper model)')
    parser.add_argument('--solver', choices=SOLVERS, default='gmres',
                        help='linear solver: gmres (default, preconditioned), direct (sparse '
                             'LU), block (block elimination, vectorised over setpoints)')
    parser.add_argument('--formulation', choices=FORMULATIONS, default='exact',
                        help='exact: 156 unknowns, exact rigid-body physics (default); '
                             "paper: the paper's 150 unknowns")


def make_dynamics(args, gravity=None) -> InverseDynamics:
    model = load_model(args.model) if args.model else default_model()
    if gravity is not None and not all(math.isfinite(g) for g in gravity):
        raise InputFileError(f'--gravity must be finite, got {list(gravity)}')
    return InverseDynamics(model, formulation=args.formulation, solver=args.solver,
                           gravity=gravity)


# ----- paper -------------------------------------------------------------------------
def run_paper(args) -> int:
    dynamics = make_dynamics(args)
    rows = []
    for t, state, gravity, wrench in paper_condition(args.condition, PAPER_TIMES,
                                                     dynamics.model.home_height,
                                                     dynamics.model.gravity):
        result = dynamics.solve(state.position, state.rotation, state.twist, state.accel,
                                wrench, gravity)
        rows.append((t, *result.actuator_forces))
    if args.csv:
        write_forces_csv(args.csv, rows)
    print(f"Paper condition {args.condition} ({args.formulation} formulation, {args.solver}): "
          'actuator forces f_4jz (N)')
    print(f"{'t (s)':>6} " + ' '.join(f'{"f" + str(j):>11}' for j in range(1, 7)))
    for row in rows:
        print(f'{row[0]:6.2f} ' + ' '.join(f'{f:11.6f}' for f in row[1:]))
    if args.csv:
        print(f'wrote {args.csv}')
    return 0


# ----- solve -------------------------------------------------------------------------
#: Setpoints solved together by ``solve_batch`` (small enough to stay in cache).
CHUNK = 256


def run_solve(args) -> int:
    dynamics = make_dynamics(args, args.gravity)
    table, lines = read_setpoint_table(args.input)
    jobs = min(args.jobs, math.ceil(len(table) / CHUNK))
    if jobs > 1:
        # Contiguous parts, one process each (fork: the dynamics is inherited, not rebuilt);
        # the first failing part in file order is reported.
        parts = np.array_split(np.arange(len(table)), jobs)
        with ProcessPoolExecutor(jobs, mp_context=multiprocessing.get_context('fork')) as pool:
            futures = [pool.submit(solve_table, dynamics, table[rows], lines[rows], args.input)
                       for rows in parts]
            forces = np.concatenate([future.result() for future in futures])
    else:
        forces = solve_table(dynamics, table, lines, args.input)
    write_forces_csv(args.output, np.column_stack([table[:, 0], forces]))
    print(f'{len(table)} setpoints solved, wrote {args.output}')
    return 0


def solve_table(dynamics: InverseDynamics, table, lines, path) -> np.ndarray:
    """Actuator forces (N, 6) of the rows of a setpoint table, CHUNK rows per solve_batch;
    InputFileError ``FILE:LINE: reason`` for the first row that fails."""
    forces = np.empty((len(table), 6))
    for start in range(0, len(table), CHUNK):
        chunk = table[start:start + CHUNK]
        try:
            forces[start:start + CHUNK] = dynamics.solve_batch(
                chunk[:, 1:4], chunk[:, 4:8], chunk[:, 8:14], chunk[:, 14:20],
                chunk[:, 20:26]).actuator_forces
        except SetpointError:
            # Find the failing row (and its own reason) one setpoint at a time.
            for k, row in enumerate(chunk):
                try:
                    forces[start + k] = dynamics.solve(row[1:4], row[4:8], row[8:14],
                                                       row[14:20], row[20:26]).actuator_forces
                except SetpointError as err:
                    raise InputFileError(f'{path}:{lines[start + k]}: {err}') from None
    return forces


def read_setpoint_table(path: Path):
    """(table (N, 26), line numbers (N,)) of a setpoint CSV.  A well-formed file (the
    header, then rows of 26 finite numbers, no blank lines) is parsed by numpy in one go;
    anything else by ``read_setpoints``, which names the line and the defect."""
    with open(path, 'rb') as stream:
        header = stream.readline()
        blank_lines = re.search(rb'\n[ \t\r]*\n[^\n]', b'\n' + stream.read()) is not None
    if header.decode('utf-8', 'replace').strip().replace(' ', '') == ','.join(INPUT_COLUMNS) \
            and not blank_lines:
        try:
            table = np.loadtxt(path, delimiter=',', skiprows=1, ndmin=2, encoding='utf-8')
        except (ValueError, UnicodeDecodeError):
            table = None
        if (table is not None and len(table) and table.shape[1] == len(INPUT_COLUMNS)
                and np.all(np.isfinite(table))):
            return table, np.arange(2, len(table) + 2)
    rows = list(read_setpoints(path))
    return (np.array([values for _, values in rows]),
            np.array([line for line, _ in rows]))


def read_setpoints(path: Path):
    """Yield (line number, 26 floats) for every data row; InputFileError on any defect."""
    with open(path, newline='', encoding='utf-8') as stream:
        reader = csv.reader(stream)
        header = next(reader, None)
        if header is None:
            raise InputFileError(f'{path}:1: empty file (expected the header '
                                 f'{",".join(INPUT_COLUMNS)})')
        header = [name.strip() for name in header]
        if tuple(header) != INPUT_COLUMNS:
            missing = [c for c in INPUT_COLUMNS if c not in header]
            detail = (f'missing column(s) {", ".join(missing)}' if missing else
                      f'columns out of order or unknown: {",".join(header)}')
            raise InputFileError(f'{path}:1: bad header: {detail} (expected '
                                 f'{",".join(INPUT_COLUMNS)})')
        count = 0
        for row in reader:
            line = reader.line_num
            if not row or all(not cell.strip() for cell in row):
                continue
            if len(row) != len(INPUT_COLUMNS):
                raise InputFileError(f'{path}:{line}: expected {len(INPUT_COLUMNS)} values, '
                                     f'got {len(row)}')
            values = np.empty(len(INPUT_COLUMNS))
            for i, (name, cell) in enumerate(zip(INPUT_COLUMNS, row)):
                try:
                    values[i] = float(cell)
                except ValueError:
                    raise InputFileError(f'{path}:{line}: column {name}: not a number: '
                                         f'{cell.strip()!r}') from None
                if not math.isfinite(values[i]):
                    raise InputFileError(f'{path}:{line}: column {name}: not finite: '
                                         f'{cell.strip()!r}')
            count += 1
            yield line, values
        if count == 0:
            raise InputFileError(f'{path}: no data rows after the header')


def write_forces_csv(path: Path, rows):
    """Write t,f1..f6 with full float precision (repr), atomically."""
    path = Path(path)
    handle, temporary = tempfile.mkstemp(prefix=f'.{path.name}.', suffix='.partial',
                                         dir=path.parent if str(path.parent) else '.')
    try:
        with os.fdopen(handle, 'w', newline='', encoding='utf-8') as stream:
            stream.write(','.join(OUTPUT_COLUMNS) + '\n')
            stream.writelines(','.join(map(repr, row)) + '\n'
                              for row in np.asarray(rows, dtype=float).tolist())
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(temporary, 0o666 & ~umask)          # as open() would (mkstemp makes 0600)
        os.replace(temporary, path)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise


if __name__ == '__main__':
    sys.exit(main())
