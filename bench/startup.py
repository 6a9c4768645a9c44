"""
Start-up time and peak memory of the node and of a one-setpoint script, side by side.

    python bench/startup.py

Each row is one process (peak RSS its own, wait4), each in a new, empty kernel cache
(RRRP_KERNEL_CACHE set to a new temporary directory) unless it says otherwise:

  import                      ``python -c 'import rrrp_dynamics.dynamics'``: the whole process
  cold (compiles)             the first start with no compiled kernels: it compiles them
  install step                ``rrrp-dynamics compile`` (what make venv and colcon build run),
                              with its per-kernel split
  first start after install   the same cache again: the kernels load
  warm                        once more

For the node (``inverse_dynamics_node``, ROS_DOMAIN_ID and ROS_AUTOMATIC_DISCOVERY_RANGE as set
by the caller) the time is from the start of the process to its ``ready`` log line, then it
is stopped with SIGINT; for the script it is the whole process.
"""
import os
from pathlib import Path
import signal
import subprocess
import sys
import tempfile
import time

from rrrp_dynamics.live_replay import NodeStartError, wait_for_ready_line

BIN = Path(sys.executable).parent
SCRIPT = ('import numpy as np; from rrrp_dynamics import InverseDynamics; '
          'print(InverseDynamics().solve([0, 0, 0.295], [0, 0, 0, 1], np.zeros(6), '
          'np.zeros(6)).actuator_forces)')


def node_to_ready(env):
    """Return (seconds to the node's 'ready' line, peak RSS in MB)."""
    start = time.perf_counter()
    process = subprocess.Popen([str(BIN / 'inverse_dynamics_node')], env=env,
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    try:
        wait_for_ready_line(process.stdout, process)
    except NodeStartError as err:
        raise SystemExit(f'startup: {err}') from None
    finally:
        ready = time.perf_counter() - start
        process.send_signal(signal.SIGINT)
        process.stdout.read()
        _, _, usage = os.wait4(process.pid, 0)
    return ready, usage.ru_maxrss / 1024


def whole_process(argv, env):
    """Return (seconds of the whole process, peak RSS in MB, its stderr)."""
    start = time.perf_counter()
    process = subprocess.Popen(argv, env=env, stdout=subprocess.DEVNULL,
                               stderr=subprocess.PIPE, text=True)
    error = process.stderr.read()
    _, status, usage = os.wait4(process.pid, 0)
    if os.waitstatus_to_exitcode(status):
        raise SystemExit(f'{argv} failed: {error}')
    return time.perf_counter() - start, usage.ru_maxrss / 1024, error


def script(env):
    """Return (seconds of the whole one-setpoint process, peak RSS in MB)."""
    return whole_process([sys.executable, '-c', SCRIPT], env)[:2]


def show(name, kind, seconds, rss, note=''):
    print(f'{name:<20} {kind:<27} {seconds:7.2f} s   peak RSS {rss:6.0f} MB  {note}',
          flush=True)


def main():
    compile_command = [str(BIN / 'rrrp-dynamics'), 'compile']
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, RRRP_KERNEL_CACHE=cache)
        seconds, rss, _ = whole_process([sys.executable, '-c', 'import rrrp_dynamics.dynamics'],
                                        env)
        show('python', 'import', seconds, rss)
    for name, run in (('node to "ready"', node_to_ready), ('one solve() script', script)):
        with tempfile.TemporaryDirectory() as cache:
            show(name, 'cold (compiles)', *run(dict(os.environ, RRRP_KERNEL_CACHE=cache)))
        with tempfile.TemporaryDirectory() as cache:
            env = dict(os.environ, RRRP_KERNEL_CACHE=cache)
            seconds, rss, log = whole_process(compile_command, env)
            split = [line.split(': ', 1)[1] for line in log.splitlines() if 'kernel ' in line]
            show(name, 'install step (compile)', seconds, rss, '; '.join(split))
            show(name, 'first start after install', *run(env))
            show(name, 'warm', *run(env))


if __name__ == '__main__':
    main()
