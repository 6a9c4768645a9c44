"""
The main job: the paper's condition-3 trajectory through the live node.

    rrrp-dynamics demo [--out DIR] [--rate HZ] [--format four|setpoint]

Starts ``inverse_dynamics_node`` (default model, ``sync_policy:=exact``) as a subprocess,
waits for the ready line in its log (a first start after an install compiles the core
kernels: its log lines are echoed meanwhile, ``demo: node: …``), writes
the condition-3 setpoints into DIR/input_bag (the four topics, or with ``--format
setpoint`` the one-message ``setpoint`` form), replays them live in lockstep and records the
node's outputs into DIR/output_bag, then writes DIR/forces.csv (t,f1..f6) and DIR/forces.png,
checks the live forces against the core run offline on the same bag and on the same
setpoints in the other form (DIR/input_bag_<other form>), prints a short table and the paths,
and stops the node with SIGINT.  The node's log is
DIR/node.log.  Exit 1 when anything failed (node died, missing outputs, a mismatch); a node
that dies before it is ready is reported at once with its exit code and the end of its log.

DDS stays on this machine (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST); the domain is the
environment's ROS_DOMAIN_ID.  Earlier results in DIR are replaced.

A tool below ``cli``: imports the bag tools (``input_bags``, ``replay``, ``live_replay``,
``readiness``), ``plot`` and the I/O and core below them; rclpy only through ``live_replay``.
"""
from __future__ import annotations

import os
from pathlib import Path
import re
import shutil
import signal
import subprocess
import sys
import tempfile

from . import plot
from .csv_io import write_forces_csv
from .dynamics import InverseDynamics
from .input_bags import paper_custom_data, paper_setpoints
from .live_replay import check_domain_id, replay_live
from .readiness import (exit_status, last_lines, NodeStartError, quote_tail, READY_TIMEOUT,
                        wait_for_ready_line)
from .replay import replay_offline
from .rosbag_io import BagError, make_bag, read_forces, STAMP_EPOCH_NS, time_of_stamp

#: The live forces must equal the offline ones to this (N); warm starts differ by ~1e-12.
LIVE_OFFLINE_TOLERANCE = 1e-9
#: Table rows every this many ns of trajectory time.
TABLE_STEP_NS = 500_000_000
NODE_STOP_TIMEOUT = 15.0
#: While waiting for the node to be ready, a progress line every this many s.
READY_PROGRESS_EVERY = 10.0
#: A line of rclpy's console log, ``[LEVEL] [stamp] [logger]: message``: the node's own
#: lines, echoed while the demo waits for it (anything else is noise there: blank lines,
#: Python warnings; all of it stays in node.log, and its end is quoted if the node dies).
ROS_LOG_LINE = re.compile(r'\[(?P<level>[A-Z]+)\] \[[^\]]*\] \[[^\]]*\]: (?P<message>.*)')


def node_command() -> list[str]:
    """Return the node's console script beside this Python (or the module: not installed)."""
    script = Path(sys.executable).parent / 'inverse_dynamics_node'
    if script.is_file():
        return [str(script)]
    return [sys.executable, '-c', 'import sys; from rrrp_dynamics.node_main import main; '
                                  'sys.exit(main())']


def run_demo(out: Path, rate: float | None = None, discovery_timeout: float = 60.0,
             form: str = 'four', *, ready_timeout: float = READY_TIMEOUT,
             command: list[str] | None = None) -> int:
    """
    Run the demo into the directory ``out``; the exit code (1 when anything failed).

    ``ready_timeout``: how long (s) the node may take to log its ready line (its start-up,
    kernels compiled); ``discovery_timeout``: how long then for DDS to connect it.
    ``command``: the node's command, without its ROS arguments (default ``node_command()``).
    """
    if not ready_timeout > 0:
        raise BagError(f'--ready-timeout must be > 0 s, got {ready_timeout!r}')
    try:
        import matplotlib  # noqa: F401  (fail before starting anything)
    except ImportError:
        raise plot.PlotError(plot.MATPLOTLIB_MISSING) from None
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    check_domain_id()
    out.mkdir(parents=True, exist_ok=True)
    other = 'setpoint' if form == 'four' else 'four'
    paths = {name: out / name for name in ('input_bag', f'input_bag_{other}', 'output_bag',
                                           'forces.csv', 'forces.png', 'node.log')}
    for name in ('input_bag', f'input_bag_{other}', 'output_bag'):
        shutil.rmtree(paths[name], ignore_errors=True)

    setpoints, gravity = paper_setpoints(3, rate)
    for name, bag_form in (('input_bag', form), (f'input_bag_{other}', other)):
        make_bag(paths[name], setpoints, custom_data=paper_custom_data(3, gravity),
                 form=bag_form)
    print(f'demo: paper condition 3, {len(setpoints)} setpoints, input form {form}; '
          f"ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID', '0 (unset)')}, discovery on "
          'localhost')

    command = [*(node_command() if command is None else command),
               '--ros-args', '-p', 'sync_policy:=exact']
    with open(paths['node.log'], 'wb') as log:
        node = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL)
    print(f'demo: started the node (pid {node.pid}): {" ".join(command)}', flush=True)
    try:
        waited = wait_for_ready_line(paths['node.log'], node, ready_timeout,
                                     echo=_echo_node_line, progress=_print_progress,
                                     progress_every=READY_PROGRESS_EVERY)
        print(f'demo: the node is ready ({waited:.1f} s after its start)', flush=True)
        summary = replay_live(paths['input_bag'], paths['output_bag'],
                              discovery_timeout=discovery_timeout,
                              node_alive=lambda: node.poll() is None)
    except NodeStartError:
        raise                   # its message has the exit code or the wait, and the log's end
    except BagError as err:
        if node.poll() is None:
            print(_log_tail(paths['node.log']), file=sys.stderr)
            raise
        raise BagError(f'{err} ({exit_status(node.returncode)})' + quote_tail(
            str(paths['node.log']), last_lines(paths['node.log']))) from None
    finally:
        exited_early = node.poll() is not None
        node_status = stop_node(node)
    print('demo: live replay: ' + '; '.join(summary.lines()))
    print(f'demo: node stopped ({node_status})')
    failures = []
    if exited_early or node.returncode != 0:
        failures.append(f'the node ended badly ({node_status}); see {paths["node.log"]}')
    if summary.rejects:
        failures.append(f'{summary.rejects} of {len(setpoints)} setpoints gave no output')
    forces = read_forces(paths['output_bag'])
    if not forces:
        return _failed(failures)

    rows = [(time_of_stamp(stamp), *forces[stamp]) for stamp in sorted(forces)]
    write_forces_csv(paths['forces.csv'], rows)
    plot.plot_forces(paths['output_bag'], paths['forces.png'],
                     title='Paper condition 3 through inverse_dynamics_node (live)')
    largest = check_against_offline(paths['input_bag'], paths['output_bag'])
    if not largest <= LIVE_OFFLINE_TOLERANCE:
        failures.append(f'live and offline forces differ by {largest:.3g} N')
    other_form = check_against_offline(paths[f'input_bag_{other}'], paths['output_bag'])
    if not other_form <= LIVE_OFFLINE_TOLERANCE:
        failures.append(f'the {other} form offline differs from the live forces by '
                        f'{other_form:.3g} N')

    print('\nActuator forces f_4jz (N), live node, every 0.5 s:')
    print(f"{'t (s)':>6} " + ' '.join(f'{"f" + str(j):>11}' for j in range(1, 7)))
    for stamp in sorted(forces):
        if (stamp - STAMP_EPOCH_NS) % TABLE_STEP_NS == 0:
            print(f'{time_of_stamp(stamp):6.2f} '
                  + ' '.join(f'{f:11.6f}' for f in forces[stamp]))
    print(f'\nlive vs offline core: largest difference {largest:.3g} N; the {other} form '
          f'offline vs live: {other_form:.3g} N (tolerance {LIVE_OFFLINE_TOLERANCE:g})')
    for name, path in paths.items():
        print(f'  {name:<16} {path}')
    return _failed(failures)


def _echo_node_line(line: str):
    """Echo one of the node's log lines while waiting for it to be ready (not the noise)."""
    match = ROS_LOG_LINE.match(line)
    if match is None:
        return
    level, message = match['level'], match['message']
    text = message if level == 'INFO' else f'{level}: {message}'
    print(f'demo: node: {text}', flush=True)


def _print_progress(seconds: float):
    print(f'demo: waiting for the node to be ready ({seconds:.0f} s) ...', flush=True)


def _failed(failures) -> int:
    """Print the failures; the exit code (1 when there are any)."""
    for failure in failures:
        print(f'rrrp-dynamics: demo failed: {failure}', file=sys.stderr)
    return 1 if failures else 0


def check_against_offline(input_bag: Path, live_bag: Path) -> float:
    """
    Return the largest |live − offline| actuator force (N) at the same stamps.

    inf when the stamps differ; the offline run uses the default model and the node's exact
    sync policy.
    """
    with tempfile.TemporaryDirectory(prefix='rrrp-demo-') as scratch:
        offline_bag = Path(scratch) / 'offline_bag'
        replay_offline(input_bag, offline_bag, InverseDynamics(), sync_policy='exact')
        live, offline = read_forces(live_bag), read_forces(offline_bag)
    if live.keys() != offline.keys():
        return float('inf')
    return max(float(abs(live[s] - offline[s]).max()) for s in live)


def stop_node(node: subprocess.Popen) -> str:
    """SIGINT, then wait (SIGTERM and SIGKILL if it hangs); describes how it ended."""
    if node.poll() is not None:
        return f'it had exited by itself with code {node.returncode}'
    node.send_signal(signal.SIGINT)
    for sent, escalate in (('SIGINT', node.terminate), ('SIGTERM', node.kill)):
        try:
            node.wait(timeout=NODE_STOP_TIMEOUT)
            return f'{sent}, exit code {node.returncode}'
        except subprocess.TimeoutExpired:
            escalate()
    node.wait()
    return f'killed, exit code {node.returncode}'


def _log_tail(path: Path, lines: int = 20) -> str:
    text = last_lines(path, lines)
    return '\n'.join(['--- node.log (tail) ---', *text]) if text else ''
