"""
The apparatus of bench/node_latency.py: the node's process, its peers' processes, timing.

The node runs as a subprocess (``node_command``, its output to a log), the receiver and the
joint-wrench sink as processes of node_latency.py (``--role receiver|sink``: their code is
here; the sender's is in node_latency.py beside the message templates it writes), each a
``Child`` whose stdout event lines (READY, START, …) are read by a thread.  Clocks: every
record is CLOCK_MONOTONIC (``monotonic_ns``); the CPU of a process is utime + stime of all
its threads (``cpu_seconds``), its memory VmRSS/VmHWM (``memory_kb``).  The motion is the
periodic spiral (``periodic_spiral``), checked against the package's paper_state.
"""
from __future__ import annotations

import ctypes
import json
import math
import os
from pathlib import Path
import shlex
import signal
import struct
import subprocess
import sys
import threading
import time

import numpy as np

NS = 1_000_000_000
HOME_HEIGHT = 0.295
WARMUP = (100.0, 100)        # Hz, setpoints
RECOVERY = (20.0, 20)        # Hz, setpoints
TRAJECTORY_WARMUP = (2.0, 3)  # Hz, trajectories (also the trajectory case's recovery)
NAMESPACE = '/node_latency'
STARTUP_TIMEOUT = 60.0       # s: node start, discovery


def monotonic_ns() -> int:
    return time.clock_gettime_ns(time.CLOCK_MONOTONIC)


# ----- trajectory --------------------------------------------------------------------------
def periodic_spiral(t):
    """
    Return the periodic paper spiral at times t (s), vectorised.

    (position (N,3), quaternion (N,4) x,y,z,w, twist (N,6), accel (N,6), wrench ON the
    platform (N,6)) of the periodic paper spiral at times t (s), vectorised.
    """
    t = np.asarray(t, float)
    s, c = np.sin(t), np.cos(t)
    zero = np.zeros_like(t)
    position = np.stack([0.005 * s, 0.005 * c, HOME_HEIGHT + 0.002 * s], axis=1)
    velocity = np.stack([0.005 * c, -0.005 * s, 0.002 * c], axis=1)
    acceleration = np.stack([-0.005 * s, -0.005 * c, -0.002 * s], axis=1)
    amplitude = np.deg2rad([1.0, 2.0, 5.0])
    rpy, rate, acc = amplitude * s[:, None], amplitude * c[:, None], -amplitude * s[:, None]
    phi, theta, psi = rpy.T
    cf, sf, ct, st, cp, sp = (np.cos(phi), np.sin(phi), np.cos(theta), np.sin(theta),
                              np.cos(psi), np.sin(psi))
    # R = Rz(psi) Ry(theta) Rx(phi)
    rot = np.empty((len(t), 3, 3))
    rot[:, 0] = np.stack([cp * ct, cp * st * sf - sp * cf, cp * st * cf + sp * sf], axis=1)
    rot[:, 1] = np.stack([sp * ct, sp * st * sf + cp * cf, sp * st * cf - cp * sf], axis=1)
    rot[:, 2] = np.stack([-st, ct * sf, ct * cf], axis=1)
    # omega = E rate, alpha = E acc + dE/dt rate (paper Eqs. 6-7)
    col0 = np.stack([ct * cp, ct * sp, -st], axis=1)
    col1 = np.stack([-sp, cp, zero], axis=1)
    col2 = np.stack([zero, zero, zero + 1.0], axis=1)
    td, pd = rate[:, 1], rate[:, 2]
    dcol0 = np.stack([-st * td * cp - ct * sp * pd, -st * td * sp + ct * cp * pd, -ct * td],
                     axis=1)
    dcol1 = np.stack([-cp * pd, -sp * pd, zero], axis=1)
    omega = col0 * rate[:, :1] + col1 * rate[:, 1:2] + col2 * rate[:, 2:]
    alpha = (col0 * acc[:, :1] + col1 * acc[:, 1:2] + col2 * acc[:, 2:]
             + dcol0 * rate[:, :1] + dcol1 * rate[:, 1:2])
    # quaternion of R (trace branch of Shepperd's method: |angles| <= 5 deg, trace ~ 3)
    trace = rot[:, 0, 0] + rot[:, 1, 1] + rot[:, 2, 2]
    w = 0.5 * np.sqrt(1.0 + trace)
    quaternion = np.stack([(rot[:, 2, 1] - rot[:, 1, 2]) / (4 * w),
                           (rot[:, 0, 2] - rot[:, 2, 0]) / (4 * w),
                           (rot[:, 1, 0] - rot[:, 0, 1]) / (4 * w), w], axis=1)
    quaternion /= np.linalg.norm(quaternion, axis=1, keepdims=True)
    force = np.einsum('nij,nj->ni', rot, np.stack([10 * s, 10 * c, -10 * s], axis=1))
    moment = np.einsum('nij,nj->ni', rot, np.stack([s, 2 * c, 3 * s], axis=1))
    wrench = -np.concatenate([force, moment], axis=1)
    return (position, quaternion, np.concatenate([velocity, omega], axis=1),
            np.concatenate([acceleration, alpha], axis=1), wrench)


def check_trajectory(samples=200) -> float:
    """Largest deviation of periodic_spiral from the package's reference functions."""
    from rrrp_dynamics.rotation import matrix_to_quaternion
    from rrrp_dynamics.trajectory import paper_state, paper_wrench_on_platform
    t = np.random.default_rng(7).uniform(0.0, 70.0, samples)
    pos, quat, twist, accel, wrench = periodic_spiral(t)
    worst = 0.0
    for k, tk in enumerate(t):
        ref = paper_state(float(tk), HOME_HEIGHT)
        ref_pos, ref_twist, ref_accel = ref.position.copy(), ref.twist.copy(), ref.accel.copy()
        ref_pos[2] = HOME_HEIGHT + 0.002 * math.sin(tk)      # the periodic rise
        ref_twist[2] = 0.002 * math.cos(tk)
        ref_accel[2] = -0.002 * math.sin(tk)
        for mine, theirs in ((pos[k], ref_pos), (quat[k], matrix_to_quaternion(ref.rotation)),
                             (twist[k], ref_twist), (accel[k], ref_accel),
                             (wrench[k], paper_wrench_on_platform(float(tk), ref.rotation))):
            worst = max(worst, float(np.max(np.abs(mine - theirs))))
    return worst


# ----- ROS helpers (children only) ---------------------------------------------------------
def _qos(depth):
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


def _say(*words):
    print(*words, flush=True)


def _set_timer_slack(ns=1):
    """Let time.sleep wake up within microseconds instead of the default 50 µs slack."""
    try:
        pr_set_timerslack = 29
        ctypes.CDLL(None, use_errno=True).prctl(pr_set_timerslack, ctypes.c_ulong(ns), 0, 0, 0)
    except (OSError, AttributeError):
        pass


# ----- receiver ----------------------------------------------------------------------------
def _listening_node(name, namespace):
    """
    Return (node, stop) of a listening child process.

    rclpy initialised without its signal handlers: SIGINT and SIGTERM append to ``stop``,
    the process's spin loop ends and it writes its records.
    """
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    stop = []
    signal.signal(signal.SIGINT, lambda *_: stop.append(1))
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    return rclpy.create_node(name, namespace=namespace), stop


def run_receiver(args) -> int:
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.serialization import deserialize_message
    from rrrp_dynamics.executor import SetpointExecutor
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory

    node, stop = _listening_node('node_latency_receiver', args.ns)
    times, raw = [], []
    diagnostics = []
    name_prefix = args.ns.strip('/') + '/'

    def on_output(data, clock=monotonic_ns, add_time=times.append, add_raw=raw.append):
        add_time(clock())           # raw bytes: decoded after the run, not while measuring
        add_raw(data)

    def on_diagnostics(msg):
        now = monotonic_ns()
        for status in msg.status:
            if status.name.startswith(name_prefix) and status.name.endswith('inverse dynamics'):
                diagnostics.append({'t': now, 'level': int.from_bytes(status.level, 'little')
                                    if isinstance(status.level, bytes) else int(status.level),
                                    'message': status.message,
                                    'values': {kv.key: kv.value for kv in status.values}})

    trajectory = args.form == 'trajectory'
    output_type, topic = ((JointTrajectory, 'feedforward_trajectory') if trajectory
                          else (JointState, 'actuator_efforts'))
    node.create_subscription(output_type, topic, on_output, _qos(1000), raw=True)
    under_times, under_raw = [], []          # under: the trajectories among the setpoints
    if args.form == 'under':
        node.create_subscription(
            JointTrajectory, 'feedforward_trajectory',
            lambda data: (under_times.append(monotonic_ns()), under_raw.append(data)),
            _qos(100), raw=True)
    node.create_subscription(DiagnosticArray, '/diagnostics', on_diagnostics, _qos(100))
    executor = SetpointExecutor()      # the node's own: the leaner, less CPU beside it
    executor.add_node(node)
    deadline = time.monotonic() + STARTUP_TIMEOUT
    while node.count_publishers(topic) < 1:
        if time.monotonic() > deadline or stop:
            _say(f'ERROR receiver: no {topic} publisher')
            return 1
        executor.spin_once(timeout_sec=0.01)
    _say('READY')
    try:
        while not stop:
            executor.spin_once(timeout_sec=0.05)
    finally:
        stamps, velocity, effort, points = [], [], [], []
        for data in raw:
            msg = deserialize_message(data, output_type)
            stamps.append(msg.header.stamp.sec * NS + msg.header.stamp.nanosec)
            if trajectory:
                points.append(len(msg.points))
                last = msg.points[-1] if msg.points else None
                velocity.append(last.velocities if last else [math.nan] * 6)
                effort.append(last.effort if last else [math.nan] * 6)
            else:
                velocity.append(msg.velocity)
                effort.append(msg.effort)
        under_stamps = []
        for data in under_raw:
            msg = deserialize_message(data, JointTrajectory)
            under_stamps.append(msg.header.stamp.sec * NS + msg.header.stamp.nanosec)
        np.savez(args.out, stamp=np.array(stamps, np.int64), recv=np.array(times, np.int64),
                 traj_stamp=np.array(under_stamps, np.int64),
                 traj_recv=np.array(under_times, np.int64),
                 velocity=np.array(velocity, float).reshape(-1, 6),
                 effort=np.array(effort, float).reshape(-1, 6),
                 points=np.array(points, np.int64))
        Path(str(args.out) + '.diag.json').write_text(json.dumps(diagnostics))
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


# ----- joint-wrench sink ----------------------------------------------------------------------
def run_wrench_sink(args) -> int:
    import rclpy
    from geometry_msgs.msg import WrenchStamped
    from rrrp_dynamics.executor import SetpointExecutor
    from rrrp_dynamics.setpoints import WRENCH_JOINTS

    node, stop = _listening_node('node_latency_wrench_sink', args.ns)
    received = [0]

    def on_wrench(data):
        received[0] += 1
    for j, i in WRENCH_JOINTS:
        node.create_subscription(WrenchStamped, f'joint_wrenches/leg{j}/joint{i}', on_wrench,
                                 _qos(1000), raw=True)
    executor = SetpointExecutor()      # the node's own: the leaner, less CPU beside it
    executor.add_node(node)
    _say('READY')
    try:
        while not stop:
            executor.spin_once(timeout_sec=0.05)
    finally:
        _say(f'joint wrench messages received: {received[0]}')
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


# ----- orchestration -----------------------------------------------------------------------
def hold_cpu_dma_latency(microseconds):
    """
    Hold the PM QoS CPU latency at ``microseconds`` until this process ends (None: not).

    The kernel keeps the request while the file stays open: the descriptor is returned, to
    be kept (the CPUs then skip the idle states slower to leave than this, e.g. halting).
    """
    if microseconds is None:
        return None
    fd = os.open('/dev/cpu_dma_latency', os.O_WRONLY)
    os.write(fd, struct.pack('i', microseconds))
    return fd


def idle_state(microseconds) -> str:
    """Say how idle CPUs wait: the cpuidle driver, and a held latency."""
    try:
        driver = Path('/sys/devices/system/cpu/cpuidle/current_driver').read_text().strip()
    except OSError:
        driver = 'unknown'
    held = (f'cpu_dma_latency held at {microseconds} µs' if microseconds is not None
            else 'cpu_dma_latency not held')
    return f'cpuidle {driver}, {held}'


CLK_TCK = os.sysconf('SC_CLK_TCK')


def cpu_seconds(pid) -> float:
    """Return utime + stime (s) of all threads of pid."""
    with open(f'/proc/{pid}/stat') as f:
        fields = f.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def memory_kb(pid) -> dict:
    out = {}
    with open(f'/proc/{pid}/status') as f:
        for line in f:
            if line.startswith(('VmRSS:', 'VmHWM:')):
                key, value = line.split(':')
                out[key] = int(value.split()[0])
    return out


def stop_process(proc, timeout=10.0):
    """SIGINT, wait, SIGKILL: the process is gone on return."""
    if proc is None or proc.poll() is not None:
        return
    try:
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(5.0)
    except ProcessLookupError:
        pass


class Child:
    """A subprocess whose stdout lines are read by a thread (event lines: WORD [value])."""

    def __init__(self, cmd, env, log_path, stdout=True):
        self.log = open(log_path, 'w')
        self.events = {}
        self.lines = []
        self.cond = threading.Condition()
        self.proc = subprocess.Popen(cmd, env=env, stdin=subprocess.DEVNULL,
                                     stdout=subprocess.PIPE if stdout else self.log,
                                     stderr=self.log, text=True)
        self.on_event = None
        if stdout:
            threading.Thread(target=self._read, daemon=True).start()

    def _read(self):
        for line in self.proc.stdout:
            self.log.write(line)
            self.log.flush()
            word = line.split()[0] if line.split() else ''
            now = monotonic_ns()
            if self.on_event is not None and word:
                self.on_event(word, now)
            with self.cond:
                self.lines.append(line)
                self.events.setdefault(word, now)
                self.cond.notify_all()

    def wait_event(self, word, timeout, also=None):
        """Wait for an event line; returns False on timeout, process exit or an ERROR line."""
        deadline = time.monotonic() + timeout
        with self.cond:
            while word not in self.events:
                if 'ERROR' in self.events or self.proc.poll() is not None:
                    return False
                if also is not None and also.proc.poll() is not None:
                    return False
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self.cond.wait(min(left, 0.1))
        return True

    def stop(self, timeout=10.0):
        stop_process(self.proc, timeout)
        self.log.close()


def ros_env(args):
    env = dict(os.environ)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['ROS_DOMAIN_ID'] = str(args.domain_id)
    env['PYTHONUNBUFFERED'] = '1'
    return env


def node_command(args, joint_wrenches: bool) -> list:
    if args.node_cmd:
        cmd = shlex.split(args.node_cmd)
    else:
        cmd = [str(Path(sys.executable).parent / 'inverse_dynamics_node')]
    flag = lambda b: 'true' if b else 'false'      # noqa: E731
    return cmd + ['--ros-args', '-r', f'__ns:={args.ns}',
                  '-p', f'publish_joint_wrenches:={flag(joint_wrenches)}',
                  '-p', f'publish_joint_states:={flag(args.joint_states == "on")}',
                  '-p', f'sync_policy:={args.sync_policy}',
                  '-p', f'qos_depth:={args.qos_depth}',
                  '-p', f'base_frame:={args.base_frame}',
                  *args.node_arg]
