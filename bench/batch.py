"""
Throughput and memory of the offline ``rrrp-dynamics solve`` path.

    python bench/batch.py [--setpoints 100000] [--solvers gmres,block,direct] [--jobs 0,1,2]

Writes a CSV of smooth random motions at 1 kHz (±15 mm, ±10 mm in z, ±5°, 0.2–3 Hz, with
an external wrench), then for each solver and each ``--jobs`` value (0: the default, all
cores) runs the whole process ``rrrp-dynamics solve`` (start-up, CSV parsing, solving,
writing) and prints setpoints per second, its peak memory and the largest force difference
to ``direct`` with the first jobs value; then, for the default options, the split of one
such process into start-up (interpreter, imports, loading the compiled kernels from their
cache), parse, compute and write, measured inside a process of the same kind.
"""
import argparse
import csv
from pathlib import Path
import subprocess
import sys
import tempfile
import time

import numpy as np

from rrrp_dynamics.csv_io import INPUT_COLUMNS
from rrrp_dynamics.rotation import matrix_to_quaternion
from rrrp_dynamics.trajectory import SinusoidalMotion

SCRIPT = Path(sys.executable).parent / 'rrrp-dynamics'


def make_table(count, seed=2026):
    rng = np.random.default_rng(seed)
    rows = []
    per_motion = 10_000
    for start in range(0, count, per_motion):
        motion = SinusoidalMotion.random(rng)
        wrench = rng.uniform(-20, 20, 6) * [1, 1, 1, 0.1, 0.1, 0.1]
        for k in range(min(per_motion, count - start)):
            t = (start + k) * 1e-3
            s = motion.state(k * 1e-3)
            rows.append([t, *s.position, *matrix_to_quaternion(s.rotation), *s.twist, *s.accel,
                         *wrench])
    return np.array(rows)


def write_input(path, table):
    with open(path, 'w', newline='') as stream:
        writer = csv.writer(stream, lineterminator='\n')
        writer.writerow(INPUT_COLUMNS)
        writer.writerows([[repr(float(v)) for v in row] for row in table])


#: Runs one command and prints its wall time and max RSS.  It is a small process of its
#: own because a spawned child is charged with its parent's RSS until it execs (vfork): run
#: from this script, which holds the table, every child would show ~190 MB.
RUNNER = """
import os, sys, time
for line in sys.stdin:
    argv = line.rstrip('\\n').split('\\0')
    devnull = os.open(os.devnull, os.O_WRONLY)
    start = time.perf_counter()
    pid = os.posix_spawn(argv[0], argv, os.environ,
                         file_actions=[(os.POSIX_SPAWN_DUP2, devnull, 1)])
    _, status, usage = os.wait4(pid, 0)
    os.close(devnull)
    print(time.perf_counter() - start, os.waitstatus_to_exitcode(status), usage.ru_maxrss,
          flush=True)
"""


class Runner:
    """A small process that runs commands and reports their peak RSS (wait4)."""

    def __init__(self):
        self.process = subprocess.Popen([sys.executable, '-c', RUNNER], stdin=subprocess.PIPE,
                                        stdout=subprocess.PIPE, text=True)

    def run_cli(self, solver, jobs, source, target):
        """Wall time and peak RSS (MB) of one ``rrrp-dynamics solve`` (jobs 0: default)."""
        argv = [str(SCRIPT), 'solve', '--input', str(source), '--output', str(target),
                '--solver', solver] + (['--jobs', str(jobs)] if jobs else [])
        self.process.stdin.write('\0'.join(argv) + '\n')
        self.process.stdin.flush()
        elapsed, code, max_rss = self.process.stdout.readline().split()
        if int(code):
            raise SystemExit(f'{solver}: rrrp-dynamics solve failed')
        return float(elapsed), int(max_rss) / 1024.0     # ru_maxrss is in KiB on Linux


#: One ``solve`` as the command line runs it, timed by part (start-up: a bare interpreter's
#: start and exit, measured by the caller, plus the imports and loading the batch kernel).
SPLIT = """
import sys, time
t0 = time.perf_counter()
from rrrp_dynamics.cli import make_dynamics, build_parser
from rrrp_dynamics.csv_io import read_setpoint_table, write_forces_csv
from rrrp_dynamics.newton_euler import solve_rows
from rrrp_dynamics.solve import solve_table
import numpy as np
args = build_parser().parse_args(['solve', '--input', sys.argv[1], '--output', sys.argv[2]])
dynamics = make_dynamics(args, args.gravity)
solve_rows.compiled()                  # the batch kernel, loaded from its cache
t1 = time.perf_counter()
table, lines = read_setpoint_table(args.input)
t2 = time.perf_counter()
forces = solve_table(dynamics, table, lines, args.input)
t3 = time.perf_counter()
write_forces_csv(args.output, np.column_stack([table[:, 0], forces]))
t4 = time.perf_counter()
print(t1 - t0, t2 - t1, t3 - t2, t4 - t3)
"""


def split(source, target):
    """(start-up, parse, compute, write) seconds of one default ``solve`` process."""
    start = time.perf_counter()
    subprocess.run([sys.executable, '-c', 'pass'], check=True)
    interpreter = time.perf_counter() - start          # a bare interpreter's start and exit
    done = subprocess.run([sys.executable, '-c', SPLIT, str(source), str(target)],
                          capture_output=True, text=True, check=True)
    imports, parse, compute, write = (float(v) for v in done.stdout.split())
    return interpreter + imports, parse, compute, write


def main():
    parser = argparse.ArgumentParser(description=__doc__.strip().split('\n')[0])
    parser.add_argument('--setpoints', type=int, default=100_000)
    parser.add_argument('--solvers', default='gmres,block,direct')
    parser.add_argument('--jobs', default='0,1,2',
                        help='--jobs values of solve, 0 for the default (default 0,1,2)')
    args = parser.parse_args()
    solvers = args.solvers.split(',')
    jobs_values = [int(j) for j in args.jobs.split(',')]
    runner = Runner()                     # before the table: it stays small
    table = make_table(args.setpoints)
    with tempfile.TemporaryDirectory() as tmp:
        source = Path(tmp) / 'setpoints.csv'
        write_input(source, table)
        print(f'{args.setpoints} setpoints, {source.stat().st_size / 1e6:.0f} MB of CSV')
        print(f'{"solver":<8} {"jobs":>7} {"whole process":>14} {"setpoints/s":>12} '
              f'{"peak RSS":>10} {"max |f − f_direct|":>20}')
        outputs = {}
        runner.run_cli(solvers[0], 0, source, Path(tmp) / 'warm.csv')   # numba's cache
        for solver in sorted(solvers, key=lambda name: name != 'direct'):   # direct first
            for jobs in jobs_values:
                target = Path(tmp) / f'{solver}-{jobs}.csv'
                elapsed, peak_mb = runner.run_cli(solver, jobs, source, target)
                outputs[solver, jobs] = np.loadtxt(target, delimiter=',', skiprows=1)[:, 1:]
                reference = outputs.get(('direct', jobs_values[0]))
                diff = (np.max(np.abs(outputs[solver, jobs] - reference))
                        if reference is not None else float('nan'))
                print(f'{solver:<8} {jobs or "default":>7} {elapsed:12.2f} s '
                      f'{args.setpoints / elapsed:12.0f} {peak_mb:7.0f} MB {diff:20.1e}')
        parts = split(source, Path(tmp) / 'split.csv')
        print(f'\ndefault solve, split: start-up {parts[0]:.2f} s, parse {parts[1]:.2f} s, '
              f'compute {parts[2]:.2f} s ({args.setpoints / parts[2]:.0f} setpoints/s), '
              f'write {parts[3]:.2f} s')


if __name__ == '__main__':
    main()
