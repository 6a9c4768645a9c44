"""
The closed loop over ROS, run and measured: ``rrrp-dynamics simulate --loop ros`` (make sim).

For each controller asked for, the four nodes of ``launch/sim.launch.py`` are started as
processes in a namespace of their own (``hexapod_sim_node``, ``inverse_dynamics_node`` with
sync_policy exact and publish_joint_states false, ``hexapod_sim_controller``,
``setpoint_player``; all with use_sim_time), the twin assembled at the first setpoint's
pose and twist as offline.  A recorder takes the sim's ``platform_pose`` and
``joint_states`` of every period and its last /diagnostics report (the counts: what was
lost); the errors against the setpoints make the same ``simulate.Run`` as the offline loop,
so that the same table comes out.  ``python -m`` starts the nodes: this runs wherever the
package imports (a venv without the ROS launch tools too).

A tool: imports ``simulate``, ``readiness``, ``rotation``, ``contract``, ``dynamics``,
``model``; rclpy when a run starts.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import os
from pathlib import Path
import signal
import subprocess
import sys
import threading
import time

import numpy as np

from . import simulate
from .contract import (ACTUATED_JOINT_NAMES, CONTROLLER_NODE_NAME, DIAGNOSTICS, JOINT_STATES,
                       NS, PLATFORM_POSE, PLAYER_NODE_NAME, SIM_MODES, SIM_NODE_NAME)
from .dynamics import InverseDynamics
from .readiness import (last_lines, NodeStartError, quote_tail, READY_TIMEOUT,
                        wait_for_ready_line)
from .rotation import matrix_to_quaternion, quaternion_to_matrix

#: How long (s) a run may wait for its first state once its nodes are ready, and at most per
#: period after it (each node's ready line: readiness.READY_TIMEOUT, a first start compiles).
START_TIMEOUT = 120.0
PERIOD_TIMEOUT = 1.0


class LoopError(simulate.SimulationError):
    """The ROS loop could not run: the message says which node and why."""


@dataclass
class LoopRun:
    """One controller's run over ROS: the Run of its errors and the sim's counts."""

    run: simulate.Run
    counts: dict = field(default_factory=dict)
    missing: int = 0                      # periods whose state the recorder never got


def _ros_value(value) -> str:
    """Return a parameter's value as ``-p`` takes it (floats exact, always with a point)."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, float):
        return f'{value:.17e}'
    if isinstance(value, (list, tuple, np.ndarray)):
        return '[' + ','.join(f'{float(v):.17e}' for v in value) + ']'
    return str(value)


#: The loop's nodes: name -> (module run by ``python -m``, console script).
LOOP_NODES = {SIM_NODE_NAME: ('sim_node', SIM_NODE_NAME),
              'inverse_dynamics_node': ('node_main', 'inverse_dynamics_node'),
              CONTROLLER_NODE_NAME: ('sim_controller', CONTROLLER_NODE_NAME),
              PLAYER_NODE_NAME: ('sim_player', PLAYER_NODE_NAME)}


def loop_parameters(setpoints: simulate.Setpoints, controller: str = 'pd+ff', *,
                    mode: str = 'lock_step', rate: float = 1000.0, trajectory='paper',
                    condition: int = 3, speed: float = 1.0, duration: float = 0.0,
                    model_file=None, bandwidth: float = simulate.BANDWIDTH,
                    dt: float | None = None, integrator: str | None = None,
                    subscribers: int = 1) -> dict:
    """
    Return {node name: parameters} of the loop's four nodes (make sim's and sim.launch.py's).

    The sim starts at the first setpoint's pose and twist and stops after the last; the
    node computes on exact stamps and leaves joint_states to the sim; ``subscribers``: how
    many joint_states subscribers the sim waits for (the controller, a recorder).
    """
    model = {'model_file': str(model_file)} if model_file else {}
    gravity = [float(g) for g in setpoints.gravity]
    sim = {**model, 'mode': mode, 'rate': float(rate), 'gravity': gravity,
           'start_pose': [*map(float, setpoints.position[0]),
                          *map(float, matrix_to_quaternion(setpoints.rotation[0]))],
           'start_twist': [float(v) for v in setpoints.twist[0]],
           'duration': float(setpoints.t[-1] - setpoints.t[0]),
           'wait_for_wrench': mode == 'lock_step', 'wait_for_subscribers': int(subscribers)}
    sim.update({k: v for k, v in (('dt', dt), ('integrator', integrator)) if v is not None})
    return {
        SIM_NODE_NAME: sim,
        'inverse_dynamics_node': {**model, 'sync_policy': 'exact',
                                  'publish_joint_states': False,
                                  'publish_joint_wrenches': False, 'gravity': gravity},
        CONTROLLER_NODE_NAME: {**model, 'bandwidth': float(bandwidth),
                               'feedforward': controller.endswith('ff'),
                               'feedback': controller.startswith('pd')},
        PLAYER_NODE_NAME: {**model, 'trajectory': str(trajectory), 'condition': int(condition),
                           'speed': float(speed), 'rate': float(rate),
                           'duration': float(duration), 'wrench_subscribers': 2},
    }


def node_commands(setpoints, controller: str, namespace: str, **options) -> dict:
    """Return {name: argv} of the loop's four nodes (``python -m``, use_sim_time)."""
    commands = {}
    for name, params in loop_parameters(setpoints, controller, **options).items():
        argv = [sys.executable, '-m', f'rrrp_dynamics.{LOOP_NODES[name][0]}', '--ros-args',
                '-r', f'__ns:=/{namespace}', '-p', 'use_sim_time:=true']
        for key, value in params.items():
            argv += ['-p', f'{key}:={_ros_value(value)}']
        commands[name] = argv
    return commands


class _Recorder:
    """The sim's states by stamp and its newest report, in ``namespace`` (rclpy)."""

    def __init__(self, context, namespace: str):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PoseStamped
        from rclpy.executors import SingleThreadedExecutor
        from sensor_msgs.msg import JointState

        self.node = rclpy.create_node('sim_recorder', namespace=f'/{namespace}',
                                      context=context)
        self.poses, self.legs, self.efforts, self.report = {}, {}, {}, None
        self.first_at = self.last_at = None
        self.changed = threading.Condition()
        self._prefix = f'{namespace}/{SIM_NODE_NAME}'
        depth = 1000
        self.node.create_subscription(PoseStamped, PLATFORM_POSE.name, self._on_pose, depth)
        self.node.create_subscription(JointState, JOINT_STATES.name, self._on_states, depth)
        self.node.create_subscription(DiagnosticArray, DIAGNOSTICS.name, self._on_report,
                                      depth)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self):
        try:
            self.executor.spin()
        except Exception:  # noqa: BLE001 — the context's shutdown ends it
            pass

    def _stamp(self, header) -> int:
        return header.stamp.sec * NS + header.stamp.nanosec

    def _on_pose(self, msg):
        p, o = msg.pose.position, msg.pose.orientation
        with self.changed:
            now = time.monotonic()
            self.first_at = self.first_at or now
            self.last_at = now
            self.poses.setdefault(self._stamp(msg.header), ([p.x, p.y, p.z],
                                                            [o.x, o.y, o.z, o.w]))
            self.changed.notify_all()

    def _on_states(self, msg):
        at = [list(msg.name).index(n) for n in ACTUATED_JOINT_NAMES]
        with self.changed:
            stamp = self._stamp(msg.header)
            self.legs.setdefault(stamp, np.asarray(msg.position)[at])
            self.efforts.setdefault(stamp, np.asarray(msg.effort)[at])
            self.changed.notify_all()

    def _on_report(self, msg):
        for status in msg.status:
            if status.name.startswith(self._prefix):
                with self.changed:
                    self.report = {kv.key: kv.value for kv in status.values}
                    self.changed.notify_all()

    def wait(self, predicate, timeout: float, alive) -> bool:
        deadline = time.monotonic() + timeout
        with self.changed:
            while not predicate():
                if not alive() or time.monotonic() > deadline:
                    return False
                self.changed.wait(0.2)
        return True

    def close(self):
        self.executor.shutdown(timeout_sec=5.0)
        self.node.destroy_node()


def _stop(processes):
    for process in processes.values():
        if process.poll() is None:
            process.send_signal(signal.SIGINT)
    for process in processes.values():
        try:
            process.wait(timeout=30)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


def run_controller_over_ros(setpoints, ref, controller: str, namespace: str, log_dir: Path,
                            **options) -> LoopRun:
    """Run one controller through the four nodes; return its errors and the sim's counts."""
    import rclpy
    from rclpy.context import Context
    from rclpy.signals import SignalHandlerOptions

    mode = options.get('mode', 'lock_step')
    if mode not in SIM_MODES:
        raise LoopError(f'--mode must be one of {", ".join(SIM_MODES)}, got {mode!r}')
    log_dir.mkdir(parents=True, exist_ok=True)
    context = Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)  # Ctrl-C stops
    recorder = _Recorder(context, namespace)
    processes, logs = {}, {}
    count = len(setpoints.t)
    stamps = [int(round(k / options.get('rate', 1000.0) * NS)) for k in range(count)]
    env = dict(os.environ, PYTHONUNBUFFERED='1')
    try:
        commands = node_commands(setpoints, controller, namespace, subscribers=2, **options)
        for name, argv in commands.items():
            logs[name] = log_dir / f'{name}.log'
            with open(logs[name], 'wb') as out:
                processes[name] = subprocess.Popen(argv, stdout=out, stderr=subprocess.STDOUT,
                                                   env=env)
        for name, process in processes.items():
            try:
                wait_for_ready_line(logs[name], process, READY_TIMEOUT)
            except NodeStartError as err:
                raise LoopError(f'{name} did not start: {err}') from None

        def alive():
            return all(p.poll() is None for p in processes.values())

        def complete():
            report = recorder.report or {}
            return (report.get('finished') == 'true'
                    and stamps[-1] in recorder.poses and stamps[-1] in recorder.legs)
        began = time.monotonic()
        done = recorder.wait(complete, START_TIMEOUT + PERIOD_TIMEOUT * count, alive)
        wall = (recorder.last_at or time.monotonic()) - (recorder.first_at or began)
        if not done:
            dead = [n for n, p in processes.items() if p.poll() is not None]
            where = dead[0] if dead else SIM_NODE_NAME
            got = sum(s in recorder.poses for s in stamps)
            raise LoopError(
                f'the ROS loop {namespace} stopped after {got} of {count} periods ('
                + (f'{where} exited' if dead else 'timed out')
                + ')' + quote_tail(str(logs[where]), last_lines(logs[where])))
    finally:
        _stop(processes)
        recorder.close()
        context.try_shutdown()
    return _loop_run(setpoints, ref, controller, recorder, stamps, wall)


def _loop_run(setpoints, ref, controller, recorder, stamps, wall) -> LoopRun:
    count = len(stamps)
    position_error, orientation_error = np.full((count, 3), np.nan), np.full(count, np.nan)
    leg_error, forces = np.full((count, 6), np.nan), np.zeros((count, 6))
    missing = 0
    for k, stamp in enumerate(stamps):
        if stamp not in recorder.poses or stamp not in recorder.legs:
            missing += 1
            continue
        position, quaternion = recorder.poses[stamp]
        rotation = quaternion_to_matrix(np.asarray(quaternion))
        position_error[k] = np.asarray(position) - setpoints.position[k]
        orientation_error[k] = simulate.rotation_angle(setpoints.rotation[k].T @ rotation)
        leg_error[k] = recorder.legs[stamp] - ref.q[k, :, 3]
        if k > 0 and stamp in recorder.efforts:
            forces[k - 1] = recorder.efforts[stamp]          # the force of period k - 1
    kept = ~np.isnan(orientation_error)
    run = simulate.Run(controller, position_error[kept], orientation_error[kept],
                       leg_error[kept], forces[kept], wall)
    counts = dict(recorder.report or {})
    return LoopRun(run, counts, missing)


def run_over_ros(model, setpoints, controllers, out: Path, **options) -> list[LoopRun]:
    """Run every controller through the ROS loop (one after the other); their LoopRuns."""
    ref = simulate.reference(InverseDynamics(model, gravity=setpoints.gravity), setpoints)
    runs = []
    for controller in controllers:
        namespace = 'sim_' + controller.replace('+', '_')
        runs.append(run_controller_over_ros(setpoints, ref, controller, namespace,
                                            out / 'ros_logs' / namespace, **options))
    return runs


def loss_lines(loop_runs) -> list[str]:
    """Return one line a run: what the sim counted (steps, stale, held, refused, ...)."""
    lines = []
    for loop in loop_runs:
        c = loop.counts
        keys = ('steps', 'commands', 'held', 'stale', 'overruns', 'resent',
                'refused.wrong_length', 'refused.non_finite')
        lines.append(f'{loop.run.controller}: sim counts ' + ', '.join(
            f'{k} {c.get(k, "?")}' for k in keys)
            + (f'; {loop.missing} periods not recorded' if loop.missing else ''))
    return lines


def difference_lines(loop_runs, offline_runs) -> list[str]:
    """Return, per controller, the largest difference of the ROS loop's errors from offline."""
    lines = []
    for loop, offline in zip(loop_runs, offline_runs):
        a, b = loop.run, offline
        if len(a.orientation_error) != len(b.orientation_error):
            lines.append(f'{a.controller}: {len(a.orientation_error)} periods recorded, '
                         f'{len(b.orientation_error)} offline: not compared')
            continue
        position = float(np.abs(a.position_error - b.position_error).max())
        orientation = float(np.abs(a.orientation_error - b.orientation_error).max())
        legs = float(np.abs(a.leg_error - b.leg_error).max())
        lines.append(f'{a.controller}: ROS loop - offline loop: max |d position error| '
                     f'{position:.3g} m, |d orientation error| {orientation:.3g} rad, '
                     f'|d leg error| {legs:.3g} m')
    return lines
