"""
End-to-end latency, losses, CPU and memory of the running inverse_dynamics_node.

    python bench/node_latency.py                       # 1 kHz and 2 kHz for 60 s, flood 10 s
    python bench/node_latency.py --quick               # 5 s runs, 2 s flood (CI smoke)
    python bench/node_latency.py --rates 1000 --duration 20 --joint-wrenches off

For each case the node runs as a subprocess (the console script ``inverse_dynamics_node``
next to this Python, or ``--node-cmd``), freshly started with the case's parameters.  Two
more processes of this script talk to it:

  sender    publishes twist_setpoint, accel_setpoint, external_wrench, then pose_setpoint
            (all with the same stamp, as the node's README asks) at the target rate, timed
            by a sleep + busy-wait hybrid on CLOCK_MONOTONIC (timer slack 1 ns), and
            records the time just before each pose publish() call;
  receiver  subscribes actuator_efforts (records the receive time per stamp) and
            /diagnostics, spun (like the sink) by the node's own executor, which takes
            half the CPU of rclpy's;
  sink      with the joint wrenches on (``+jw``): subscribes the 30
            joint_wrenches/leg<j>/joint<i> topics (raw, counted; its count is in its log),
            since the node writes an output only when it has a subscriber.

Both clocks are CLOCK_MONOTONIC (system-wide), so the script joins the two records by
stamp after the run: latency = actuator_efforts received − pose_setpoint publish() called.
A setpoint sent in the measured phase and not answered within --grace seconds after the
end is lost.  Each case has four phases: a warm-up (1 s at 100 Hz, not measured: discovery,
first-solve preconditioner), the measured phase, a drain pause (--grace), and a recovery
phase (20 setpoints at 20 Hz, then --grace again: the node must answer all of them, at
normal latency).

The stamp of a setpoint is its scheduled time on the system clock (CLOCK_REALTIME, as the
node's clock), so the node's input_timeout and pose_latency_s see a real-time stream.

Trajectory: the paper's spiral (spec §6, rrrp_dynamics.trajectory.paper_state) with its
rise z = h + 0.002·t replaced by z = h + 0.002·sin t (ż = 0.002·cos t, z̈ = −0.002·sin t):
every other term of the spiral is already sin/cos of t, so this motion is smooth and
2π-periodic (no wrap jump, stamps stay monotonic) and stays within ±2 mm of home height,
whereas the original rise would leave the stroke (+0.12 m after 60 s).  The load is the
paper's condition 3 (paper_wrench_on_platform(t, R), the wrench ON the platform in B).
The trajectory time t is the stamp's time since the first setpoint of the case.
The vectorised trajectory here is checked against paper_state / matrix_to_quaternion /
paper_wrench_on_platform at start (max deviation printed, must be < 1e-12).

The 10 kHz flood (--flood-seconds) sends as fast as the sender can, up to 10 kHz: the node
cannot keep up, and with reliable keep-last QoS the oldest queued setpoints are dropped
(expected).  The node must stay bounded (RSS, latency of the answered setpoints) and answer
the recovery phase normally.

Node CPU is utime+stime of all its threads (/proc/<pid>/stat) over the measured phase, in %
of one core; "CPU/setpoint" is the node's CPU time from the start of the measured phase
to the end of the drain pause divided by the setpoints it answered.  RSS: VmRSS at the
start and end of the measured phase, VmHWM (peak) at the end.  The node's own counters are
read from its last /diagnostics message before the recovery phase (cumulative since its
start, i.e. warm-up + measured phase).

Inputs used (--check-samples): a sample of the answered setpoints is recomputed offline (the
default model, direct sparse LU) from the setpoint's own pose, twist, accel and wrench, and
compared with the q̇4 (velocity) and f4 (effort) the node answered: "own" = equal to the
solver tolerance (|Δq̇4| <= 1e-10 m/s, |Δf4| <= 1e-6 N); a setpoint computed with another
setpoint's twist, accel or wrench (e.g. the previous cycle's) differs by ~1e-6 m/s and
~1e-2 N.  This is the feedforward's correctness as seen by a controller.

Environment: every subprocess gets ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and
ROS_DOMAIN_ID = --domain-id (default $NODE_LATENCY_DOMAIN_ID or 47).  The script always ends
its subprocesses (SIGINT, then SIGKILL after a timeout).
"""
from __future__ import annotations

import argparse
import ctypes
import dataclasses
import gc
import json
import math
import os
from pathlib import Path
import resource
import shlex
import signal
import struct
import subprocess
import sys
import tempfile
import threading
import time

import numpy as np

NS = 1_000_000_000
HOME_HEIGHT = 0.295
WARMUP = (100.0, 100)        # Hz, setpoints
RECOVERY = (20.0, 20)        # Hz, setpoints
TRAJECTORY_WARMUP = (2.0, 3)  # Hz, trajectories (also the trajectory case's recovery)
DEFAULT_CASES = 'setpoint@1000,setpoint@2000,four@1000,setpoint@1000+jw,trajectory@2,flood'
TRAJECTORY_TARGET_MS = 20.0  # a 1,000-point trajectory answered end to end
FLOOD_RATE = 10_000.0
NAMESPACE = '/node_latency'
STARTUP_TIMEOUT = 60.0       # s: node start, discovery
P99_TARGET_MS = {('setpoint', 1000.0): 2.0, ('four', 1000.0): 3.0}   # issue #11
ZERO_LOSS_RATES = (1000.0, 2000.0)
PHASES = ('warmup', 'measured', 'recovery')
RSS_GROWTH_MB = 10.0         # flood verdict: RSS growth over the flood
RECOVERY_SLOWDOWN = 3.0      # flood verdict: recovery p50 vs warm-up p50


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


class Serialized:
    """
    An input message pre-serialised by the package's CDR templates (``cdr``).

    Its stamp and float64 groups are written in place before each raw publish: the sender
    spends no time in rclpy's conversions.
    """

    def __init__(self, template):
        self.template = template

    def write(self, name, values):
        self.template.arrays[name][:] = values

    def message(self, stamp_ns) -> bytes:
        return self.template.serialized(stamp_ns)


def input_messages(base_frame, platform_joint='platform'):
    """Return serialized templates: pose, twist, accel, wrench and setpoint."""
    from rrrp_dynamics import cdr
    out = {'pose': Serialized(cdr.stamped(base_frame, 7))}
    for name in ('twist', 'accel', 'wrench'):
        out[name] = Serialized(cdr.stamped(base_frame, 6))
    out['setpoint'] = Serialized(cdr.one_point_setpoint(base_frame, [platform_joint]))
    return out


STAMP = struct.Struct('<iI')


def trajectory_message(base_frame, points, platform_joint='platform') -> bytes:
    """
    Return a setpoint trajectory along the spiral, serialised by rclpy.

    A setpoint trajectory of ``points`` points 1 ms apart along the spiral, serialised by
    rclpy (its stamp is rewritten at offset 4 before each publish).
    """
    from geometry_msgs.msg import Transform, Twist
    from rclpy.serialization import serialize_message
    from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint
    pos, quat, twist, accel, _ = periodic_spiral(np.arange(points) * 1e-3)
    msg = MultiDOFJointTrajectory()
    msg.header.frame_id = base_frame
    msg.joint_names = [platform_joint]
    for k in range(points):
        point = MultiDOFJointTrajectoryPoint()
        t, v, a = Transform(), Twist(), Twist()
        (t.translation.x, t.translation.y, t.translation.z) = pos[k].tolist()
        (t.rotation.x, t.rotation.y, t.rotation.z, t.rotation.w) = quat[k].tolist()
        (v.linear.x, v.linear.y, v.linear.z, v.angular.x, v.angular.y,
         v.angular.z) = twist[k].tolist()
        (a.linear.x, a.linear.y, a.linear.z, a.angular.x, a.angular.y,
         a.angular.z) = accel[k].tolist()
        point.transforms, point.velocities, point.accelerations = [t], [v], [a]
        point.time_from_start.nanosec = k * 1_000_000
        msg.points.append(point)
    return bytearray(serialize_message(msg))


# ----- sender ------------------------------------------------------------------------------
def run_sender(args) -> int:
    import rclpy
    from geometry_msgs.msg import AccelStamped, PoseStamped, TwistStamped, WrenchStamped
    from rclpy.signals import SignalHandlerOptions
    from trajectory_msgs.msg import MultiDOFJointTrajectory

    _set_timer_slack()
    stop = []
    signal.signal(signal.SIGINT, lambda *_: stop.append(1))
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node('node_latency_sender', namespace=args.ns)
    qos = _qos(args.qos_depth)
    topics = {'twist': (TwistStamped, 'twist_setpoint'),
              'accel': (AccelStamped, 'accel_setpoint'),
              'wrench': (WrenchStamped, 'external_wrench'),
              'pose': (PoseStamped, 'pose_setpoint'),
              'setpoint': (MultiDOFJointTrajectory, 'setpoint')}
    used = {'four': ('twist', 'accel', 'wrench', 'pose'), 'setpoint': ('wrench', 'setpoint'),
            'trajectory': ('setpoint',)}[args.form]
    pubs = {key: node.create_publisher(topics[key][0], topics[key][1], qos) for key in used}
    deadline = time.monotonic() + STARTUP_TIMEOUT
    while min(p.get_subscription_count() for p in pubs.values()) < 1:
        if time.monotonic() > deadline or stop:
            _say('ERROR sender: the node did not subscribe the setpoint topics')
            return 1
        time.sleep(0.01)
    _say('READY')
    templates = input_messages(args.base_frame)
    publish = {key: pub.publish for key, pub in pubs.items()}
    trajectory = trajectory_message(args.base_frame, args.points) \
        if args.form == 'trajectory' else None

    origin = [None]       # realtime ns of the first setpoint: trajectory time 0
    last_stamp = [0]
    records = {key: [] for key in ('phase', 'stamp', 'sched', 'sent', 'first', 'wrench')}
    wrench_stamp = [0]

    def send_four(k, s, rows):
        wrench_stamp[0] = s
        (px, py, pz, qx, qy, qz, qw, vx, vy, vz, wx, wy, wz,
         ax, ay, az, bx, by, bz, fx, fy, fz, mx, my, mz) = rows
        for key, values in (('twist', (vx, vy, vz, wx, wy, wz)),
                            ('accel', (ax, ay, az, bx, by, bz)),
                            ('wrench', (fx, fy, fz, mx, my, mz))):
            template = templates[key]
            template.write('values', values)
            publish[key](template.message(s))
        template = templates['pose']
        template.write('values', (px, py, pz, qx, qy, qz, qw))
        data = template.message(s)
        sent = monotonic_ns()
        publish['pose'](data)
        return sent

    def send_setpoint(k, s, rows):
        if k % args.wrench_every == 0:
            wrench_stamp[0] = s
            template = templates['wrench']
            template.write('values', rows[19:25])
            publish['wrench'](template.message(s))
        template = templates['setpoint']
        template.write('pose', rows[:7])
        template.write('twist', rows[7:13])
        template.write('accel', rows[13:19])
        data = template.message(s)
        sent = monotonic_ns()
        publish['setpoint'](data)
        return sent

    def send_trajectory(k, s, rows):
        STAMP.pack_into(trajectory, 4, *divmod(s, NS))
        data = bytes(trajectory)
        sent = monotonic_ns()
        publish['setpoint'](data)
        return sent

    send = {'four': send_four, 'setpoint': send_setpoint,
            'trajectory': send_trajectory}[args.form]

    def phase(index, rate, count, spin_ns):
        period = NS / rate
        base = max(time.time_ns(), last_stamp[0] + 1)
        if origin[0] is None:
            origin[0] = base
        stamps = base + np.round(np.arange(count) * period).astype(np.int64)
        rows = np.hstack(periodic_spiral((stamps - origin[0]) / NS)).tolist()
        stamp_list = stamps.tolist()
        sched = np.empty(count, np.int64)
        sent = np.empty(count, np.int64)
        first = np.empty(count, np.int64)
        wrench = np.empty(count, np.int64)
        clock = monotonic_ns
        sleep = time.sleep
        t0 = clock() + 1_000_000
        n = count
        for k in range(count):
            target = t0 + int(k * period)
            remaining = target - clock()
            if remaining > spin_ns:
                sleep((remaining - spin_ns) / NS)
            while clock() < target:
                pass
            if stop:
                n = k
                break
            first[k] = clock()
            sent[k] = send(k, stamp_list[k], rows[k])
            sched[k] = target
            wrench[k] = wrench_stamp[0]
        last_stamp[0] = int(stamps[n - 1]) if n else last_stamp[0]
        records['phase'].append(np.full(n, index, np.int8))
        records['stamp'].append(stamps[:n])
        records['sched'].append(sched[:n])
        records['sent'].append(sent[:n])
        records['first'].append(first[:n])
        records['wrench'].append(wrench[:n])

    warmup = WARMUP if args.form != 'trajectory' else TRAJECTORY_WARMUP
    recovery = RECOVERY if args.form != 'trajectory' else TRAJECTORY_WARMUP
    try:
        phase(0, *warmup, args.spin_us * 1000)
        time.sleep(0.3)
        _say('START', monotonic_ns())
        phase(1, args.rate, int(round(args.rate * args.duration)), args.spin_us * 1000)
        _say('END', monotonic_ns())
        deadline = time.monotonic() + args.grace
        while time.monotonic() < deadline and not stop:
            time.sleep(0.02)
        _say('DRAINED', monotonic_ns())
        if not stop:
            phase(2, *recovery, args.spin_us * 1000)
        deadline = time.monotonic() + args.grace     # late answers of the recovery phase
        while time.monotonic() < deadline and not stop:
            time.sleep(0.02)
        _say('DONE', monotonic_ns())
    finally:
        np.savez(args.out, origin=np.int64(origin[0] or 0),
                 **{k: np.concatenate(v) if v else np.empty(0, np.int64)
                    for k, v in records.items()})
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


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
        np.savez(args.out, stamp=np.array(stamps, np.int64), recv=np.array(times, np.int64),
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


# ----- the node, instrumented ----------------------------------------------------------------
#: An input callback longer than this (wall time) is listed by --profile with its split.
SLOW_CALLBACK_NS = 1_500_000


def run_profiled_node(args, ros_args) -> int:
    """
    Run the node's main() with its parts timed in thread CPU.

    The node's main() with its parts timed in thread CPU (time.thread_time_ns): decoding,
    the core (InverseDynamics.solve / solve_batch), publishing (_publish, the trajectory's
    publish), the whole input callback (_feed) and the diagnostics timer; the executor's
    share is the main thread's CPU not spent in callbacks.  Totals over the whole run, and
    the split of every input callback longer than SLOW_CALLBACK_NS, are written as JSON to
    args.out at exit.
    """
    from rrrp_dynamics import node as node_module
    from rrrp_dynamics.dynamics import InverseDynamics

    totals = dict.fromkeys(('decode', 'core', 'publish', 'callbacks', 'diagnostics'), 0)
    calls = dict.fromkeys(totals, 0)
    clock = time.thread_time_ns
    parts_now = dict.fromkeys(('decode', 'core', 'publish'), 0)     # of the callback running
    slow = []                    # the input callbacks longer than SLOW_CALLBACK_NS

    def timed(part, function):
        def wrapper(*a, **kw):
            start = clock()
            try:
                return function(*a, **kw)
            finally:
                spent = clock() - start
                if started:          # from spin() on: not the warm-up solves at start-up
                    totals[part] += spent
                    calls[part] += 1
                if part in parts_now:
                    parts_now[part] += spent
        return wrapper

    collections = [0]                                    # Python GC runs

    def count_collection(phase, info):
        if phase == 'start':
            collections[0] += 1
    gc.callbacks.append(count_collection)

    def timed_callback(function):
        def wrapper(*a, **kw):
            for part in parts_now:
                parts_now[part] = 0
            usage_before, collections_before = (resource.getrusage(resource.RUSAGE_THREAD),
                                                collections[0])
            wall = time.monotonic_ns()
            start = clock()
            try:
                return function(*a, **kw)
            finally:
                spent = clock() - start
                wall = time.monotonic_ns() - wall
                totals['callbacks'] += spent
                calls['callbacks'] += 1
                if wall > SLOW_CALLBACK_NS:
                    usage = resource.getrusage(resource.RUSAGE_THREAD)
                    slow.append({'cpu_us': spent // 1000, 'wall_us': wall // 1000,
                                 **{f'{k}_us': v // 1000 for k, v in parts_now.items()},
                                 'faults': usage.ru_minflt + usage.ru_majflt
                                 - usage_before.ru_minflt - usage_before.ru_majflt,
                                 'waits': usage.ru_nvcsw - usage_before.ru_nvcsw,
                                 'preempted': usage.ru_nivcsw - usage_before.ru_nivcsw,
                                 'gc': collections[0] - collections_before})
        return wrapper

    node_module.INPUTS = {kind: (topic, timed('decode', decode), msg_type)
                          for kind, (topic, decode, msg_type) in node_module.INPUTS.items()}
    InverseDynamics.solve = timed('core', InverseDynamics.solve)
    InverseDynamics.solve_batch = timed('core', InverseDynamics.solve_batch)
    cls = node_module.InverseDynamicsNode
    cls._publish = timed('publish', cls._publish)
    cls._feed = timed_callback(cls._feed)
    cls._publish_diagnostics = timed('diagnostics', cls._publish_diagnostics)
    trajectory = node_module.cdr.JointTrajectoryMessage
    trajectory.serialized = timed('publish', trajectory.serialized)
    from rclpy.executors import SingleThreadedExecutor
    spin = SingleThreadedExecutor.spin
    started = {}

    def spin_timed(self, *a, **kw):
        started.update(main=clock(), process=time.process_time_ns())
        return spin(self, *a, **kw)
    SingleThreadedExecutor.spin = spin_timed
    made = []
    init = cls.__init__

    def keep(self, *a, **kw):
        init(self, *a, **kw)
        made.append(self)
    cls.__init__ = keep
    try:
        return node_module.main([sys.argv[0], *ros_args])
    finally:
        counters = {}
        if made:
            counters = {k: v for k, v in made[0].counters().items()
                        if not k.startswith('rejected.')}
        Path(args.out).write_text(json.dumps({
            'totals_ns': totals, 'calls': calls,
            'main_ns': clock() - started.get('main', 0),
            'process_ns': time.process_time_ns() - started.get('process', 0),
            'counters': counters, 'slow_callbacks': slow}))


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


def node_command(args, joint_wrenches: bool, profile_path=None) -> list:
    if args.node_cmd:
        cmd = shlex.split(args.node_cmd)
    elif profile_path is not None:
        cmd = [sys.executable, str(Path(__file__).resolve()), '--role', 'node', '--out',
               str(profile_path), '--']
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


def run_case(args, workdir: Path, case: Case) -> dict:
    label, rate, duration, joint_wrenches = case.label, case.rate, case.duration, case.jw
    env = ros_env(args)
    tag = label.replace(' ', '_').replace('/', '_')
    me = [sys.executable, str(Path(__file__).resolve())]
    common = ['--ns', args.ns, '--qos-depth', str(args.qos_depth),
              '--base-frame', args.base_frame, '--grace', str(args.grace),
              '--form', case.form, '--points', str(args.trajectory_points),
              '--wrench-every', str(args.wrench_every)]
    profile_path = workdir / f'{tag}.profile.json' if args.profile else None
    node = receiver = sender = sink = None
    samples = {}
    rss_peak = [0]
    try:
        node = Child(node_command(args, joint_wrenches, profile_path), env,
                     workdir / f'{tag}.node.log', stdout=False)
        # Its own ready line first (a first start compiles the kernels), then discovery.
        from rrrp_dynamics.live_replay import wait_for_ready_line
        wait_for_ready_line(workdir / f'{tag}.node.log', node.proc)
        receiver = Child(me + ['--role', 'receiver', '--out', str(workdir / f'{tag}.recv.npz'),
                               *common], env, workdir / f'{tag}.receiver.log')
        if joint_wrenches:
            sink = Child(me + ['--role', 'sink', *common], env, workdir / f'{tag}.sink.log')
            if not sink.wait_event('READY', STARTUP_TIMEOUT, also=node):
                raise RuntimeError(f'{tag}: the wrench sink did not come up')
        if not receiver.wait_event('READY', STARTUP_TIMEOUT, also=node):
            raise RuntimeError(f'{tag}: the node did not come up (logs: {workdir}/{tag}.*.log)')
        sender = Child(me + ['--role', 'sender', '--out', str(workdir / f'{tag}.send.npz'),
                             '--rate', str(rate), '--duration', str(duration),
                             '--spin-us', str(args.spin_us), *common],
                       env, workdir / f'{tag}.sender.log')

        def on_event(word, now, pid=node.proc.pid):
            if word in ('START', 'END', 'DRAINED', 'DONE'):
                try:
                    samples[word] = (now, cpu_seconds(pid), memory_kb(pid),
                                     cpu_seconds(sender.proc.pid),
                                     cpu_seconds(receiver.proc.pid))
                except (OSError, ValueError):
                    pass
        sender.on_event = on_event
        if not sender.wait_event('READY', STARTUP_TIMEOUT, also=node):
            raise RuntimeError(f'{tag}: the sender did not match the node '
                               f'(logs: {workdir}/{tag}.*.log)')
        deadline = time.monotonic() + duration + args.grace + 60.0
        while sender.proc.poll() is None:
            if node.proc.poll() is not None:
                raise RuntimeError(f'{tag}: the node exited with {node.proc.returncode}')
            if time.monotonic() > deadline:
                raise RuntimeError(f'{tag}: the sender did not finish in time')
            try:
                rss_peak[0] = max(rss_peak[0], memory_kb(node.proc.pid)['VmRSS'])
            except (OSError, KeyError):
                pass
            time.sleep(0.2)
        if sender.proc.returncode != 0 or 'DONE' not in sender.events:
            raise RuntimeError(f'{tag}: the sender failed (logs: {workdir}/{tag}.sender.log)')
        final_memory = memory_kb(node.proc.pid)
    finally:
        for child in (sender, receiver, sink, node):
            if child is not None:
                child.stop()
    out = analyse(workdir / f'{tag}.send.npz', workdir / f'{tag}.recv.npz', samples,
                  final_memory, rate, duration, label, joint_wrenches,
                  0 if case.form == 'trajectory' else args.check_samples)
    out['node_rc'] = node.proc.returncode
    out['form'] = case.form
    if profile_path is not None and profile_path.exists():
        out['profile'] = json.loads(profile_path.read_text())
    return out


#: An answer computed with its own setpoint's twist, accel and wrench matches an offline
#: solve (direct sparse LU) to the node's GMRES tolerance; one computed with the previous
#: setpoint's inputs (1 ms older at 1 kHz) differs by ~1e-6 m/s in q̇4 and ~1e-3 N in f4.
OWN_VELOCITY_TOL = 1e-10     # m/s
OWN_EFFORT_TOL = 1e-6        # N


def check_inputs(stamps, wrench_stamps, rows, origin, velocity, effort, samples) -> dict:
    """
    Recompute a sample of answered setpoints offline; count those with their own inputs.

    Recompute a sample of answered setpoints offline and count those whose actuator_efforts
    (q̇4 = velocity, f4 = effort) match their own twist, accel and wrench.  Assumes the
    node's default model, gravity and formulation.
    """
    from rrrp_dynamics.dynamics import InverseDynamics
    pick = np.unique(np.linspace(0, len(stamps) - 1, min(samples, len(stamps))).astype(int))
    pos, quat, twist, accel, _ = periodic_spiral((stamps[pick] - origin) / NS)
    wrench = periodic_spiral((wrench_stamps[pick] - origin) / NS)[4]
    dyn = InverseDynamics(solver='direct')
    dv, df = [], []
    for k, row in enumerate(rows[pick]):
        result = dyn.solve(pos[k], quat[k], twist[k], accel[k], wrench[k])
        dv.append(np.max(np.abs(result.motion.qd[:, 3] - velocity[row])))
        df.append(np.max(np.abs(result.actuator_forces - effort[row])))
    dv, df = np.array(dv), np.array(df)
    own = (dv <= OWN_VELOCITY_TOL) & (df <= OWN_EFFORT_TOL)
    return {'checked': int(len(pick)), 'own': int(own.sum()),
            'twist_other': int((dv > OWN_VELOCITY_TOL).sum()),
            'max_dv_own': float(dv[own].max()) if own.any() else math.nan,
            'max_df_own': float(df[own].max()) if own.any() else math.nan,
            'max_df': float(df.max())}


def _percentiles(values_ms):
    if len(values_ms) == 0:
        return dict.fromkeys(('p50', 'p90', 'p99', 'max'), float('nan'))
    p50, p90, p99 = np.percentile(values_ms, [50, 90, 99])
    return {'p50': p50, 'p90': p90, 'p99': p99, 'max': float(np.max(values_ms))}


def analyse(send_path, recv_path, samples, final_memory, rate, duration, label, jw,
            check_samples=0) -> dict:
    send = np.load(send_path)
    recv = np.load(recv_path)
    diag = json.loads(Path(str(recv_path) + '.diag.json').read_text())
    order = np.argsort(recv['stamp'], kind='stable')
    r_stamp, r_time = recv['stamp'][order], recv['recv'][order]
    r_velocity, r_effort = recv['velocity'][order], recv['effort'][order]
    out = {'label': label, 'rate': rate, 'duration': duration, 'joint_wrenches': jw}
    for index, name in enumerate(PHASES):
        mask = send['phase'] == index
        stamps, sent = send['stamp'][mask], send['sent'][mask]
        if len(r_stamp):
            pos = np.clip(np.searchsorted(r_stamp, stamps), 0, len(r_stamp) - 1)
            answered = r_stamp[pos] == stamps
            latency = (r_time[pos][answered] - sent[answered]) / 1e6
        else:
            answered, latency = np.zeros(len(stamps), bool), np.empty(0)
        ph = {'sent': int(mask.sum()), 'answered': int(answered.sum()),
              'lost': int(mask.sum() - answered.sum()), **_percentiles(latency)}
        if name == 'measured' and len(stamps) > 1:
            sched = send['sched'][mask]
            span = (sent[-1] - sent[0]) / NS
            ph['send_rate'] = (len(stamps) - 1) / span if span > 0 else float('nan')
            late = (send['first'][mask] - sched) / 1e3
            ph['send_late_p99_us'] = float(np.percentile(late, 99))
            ph['send_pub_us'] = float(np.median(sent - send['first'][mask]) / 1e3)
            tenth = max(1, len(latency) // 10)
            ph['p50_first10'] = float(np.median(latency[:tenth])) if len(latency) else math.nan
            ph['p50_last10'] = float(np.median(latency[-tenth:])) if len(latency) else math.nan
            ph['latency_ms'] = latency
            if check_samples and answered.any():
                ph['inputs'] = check_inputs(stamps[answered], send['wrench'][mask][answered],
                                            pos[answered], int(send['origin']), r_velocity,
                                            r_effort, check_samples)
        out[name] = ph
    out['duplicates'] = int(len(r_stamp) - len(np.unique(r_stamp)))
    if {'START', 'END', 'DRAINED'} <= samples.keys():
        (t_s, c_s, m_s, snd_s, rcv_s) = samples['START']
        (t_e, c_e, m_e, snd_e, rcv_e) = samples['END']
        (t_d, c_d, _, _, _) = samples['DRAINED']
        wall = (t_e - t_s) / NS
        out['cpu_pct'] = 100.0 * (c_e - c_s) / wall
        out['sender_cpu_pct'] = 100.0 * (snd_e - snd_s) / wall
        out['receiver_cpu_pct'] = 100.0 * (rcv_e - rcv_s) / wall
        answered = out['measured']['answered']
        out['cpu_per_setpoint_ms'] = 1e3 * (c_d - c_s) / answered if answered else math.nan
        out['rss_start_mb'] = m_s['VmRSS'] / 1024
        out['rss_end_mb'] = m_e['VmRSS'] / 1024
    out['rss_peak_mb'] = final_memory.get('VmHWM', 0) / 1024
    out['rss_final_mb'] = final_memory.get('VmRSS', 0) / 1024
    # The node's counters: the last /diagnostics before the recovery phase.
    drained = samples.get('DRAINED', (None,))[0]
    before = [d for d in diag if drained is None or d['t'] <= drained]
    if before:
        values = before[-1]['values']
        out['diag'] = values
        total_sent = out['warmup']['sent'] + out['measured']['sent']
        out['diag_total_sent'] = total_sent
    if diag:
        out['diag_final'] = diag[-1]['values']
    return out


# ----- report ------------------------------------------------------------------------------
def _f(value, spec='.2f'):
    return 'n/a' if value is None or (isinstance(value, float) and math.isnan(value)) \
        else format(value, spec)


def targets(r) -> list:
    """Return the issue's targets for this case, each 'OK' or 'MISS'."""
    m, out = r['measured'], []
    if r['label'].startswith('flood'):
        return out
    if r['form'] == 'trajectory':
        ok = m['max'] <= TRAJECTORY_TARGET_MS
        return [f'max {_f(m["max"], ".1f")} ms of {TRAJECTORY_TARGET_MS:g} ms '
                f'{"OK" if ok else "MISS"}']
    p99_target = None if r['joint_wrenches'] else P99_TARGET_MS.get((r['form'], r['rate']))
    if p99_target is not None:
        ok = m['p99'] <= p99_target
        out.append(f'p99 {m["p99"] / p99_target:.2f}x of {p99_target:g} ms '
                   f'{"OK" if ok else "MISS"}')
    if r['rate'] in ZERO_LOSS_RATES:
        out.append('0 lost OK' if m['lost'] == 0 else f'0 lost MISS ({m["lost"]})')
    return out


def report_profile(results):
    """Print the node's CPU per answer, split by where it went (--profile)."""
    rows = [r for r in results if 'profile' in r]
    if not rows:
        return
    print()
    print('== node CPU per computed setpoint (trajectory: per trajectory), instrumented run, '
          'whole run (warm-up + measured + recovery), µs')
    head = (f'{"case":<20} {"count":>7} {"total":>7} {"main":>7} {"executor":>8} {"decode":>7} '
            f'{"stream":>7} {"core":>7} {"publish":>7} {"diag":>6} {"other thr":>9}')
    print(head)
    print('-' * len(head))
    for r in rows:
        p = r['profile']
        t, counters = p['totals_ns'], p['counters']
        count = (counters.get('trajectory_computed', 0) if r['form'] == 'trajectory'
                 else counters.get('computed', 0))
        if not count:
            print(f'{r["label"]:<20} (nothing computed)')
            continue
        us = lambda ns: ns / count / 1e3       # noqa: E731
        executor = p['main_ns'] - t['callbacks'] - t['diagnostics']
        stream = t['callbacks'] - t['decode'] - t['core'] - t['publish']
        print(f'{r["label"]:<20} {count:>7} {us(p["process_ns"]):>7.0f} {us(p["main_ns"]):>7.0f} '
              f'{us(executor):>8.0f} {us(t["decode"]):>7.1f} {us(stream):>7.1f} '
              f'{us(t["core"]):>7.0f} {us(t["publish"]):>7.1f} {us(t["diagnostics"]):>6.1f} '
              f'{us(p["process_ns"] - p["main_ns"]):>9.0f}')
    print('total = process CPU from spin() on; main = its main thread; executor = main thread '
          'outside the callbacks (rclpy wait sets, taking messages, services, timers); decode '
          '= CDR → values; stream = SetpointStream checks and node bookkeeping; core = '
          'InverseDynamics.solve/solve_batch; publish = writing and publishing the outputs; '
          'other thr = DDS and rcl threads')
    report_slow_callbacks(rows)


def report_slow_callbacks(rows):
    """Print how many input callbacks took longer than SLOW_CALLBACK_NS, and the worst five."""
    print()
    print(f'input callbacks longer than {SLOW_CALLBACK_NS / 1e6:g} ms: their thread CPU of '
          'the wall time and its split (µs; stream = the rest of the callback)')
    for r in rows:
        slow = sorted(r['profile'].get('slow_callbacks', []), key=lambda c: -c['wall_us'])
        worst = '; '.join(
            f'CPU {c["cpu_us"]} of {c["wall_us"]} = decode {c["decode_us"]} core '
            f'{c["core_us"]} publish {c["publish_us"]} stream '
            f'{c["cpu_us"] - c["decode_us"] - c["core_us"] - c["publish_us"]}'
            for c in slow[:5])
        during = {k: sum(c.get(k, 0) for c in slow) for k in ('faults', 'waits', 'preempted',
                                                              'gc')}
        print(f'{r["label"]:<20} {len(slow):>5}  during them: page faults {during["faults"]}, '
              f'waits {during["waits"]}, preemptions {during["preempted"]}, GC runs '
              f'{during["gc"]}; worst: {worst}')


def report(results, args):
    print()
    print('== end-to-end latency: pose_setpoint publish() -> actuator_efforts received (ms)')
    head = (f'{"case":<20} {"jw":<3} {"rate":>6} {"sent":>7} {"answered":>8} {"lost":>6} '
            f'{"lost%":>6} {"p50":>6} {"p90":>6} {"p99":>6} {"max":>7}  {"CPU%":>5} '
            f'{"CPU/sp":>6} {"RSS MB start/end/peak":>22}  target')
    print(head)
    print('-' * len(head))
    for r in results:
        m = r['measured']
        lost_pct = 100.0 * m['lost'] / m['sent'] if m['sent'] else math.nan
        target = targets(r)
        rss = (f'{_f(r.get("rss_start_mb"), ".0f")}/{_f(r.get("rss_end_mb"), ".0f")}/'
               f'{_f(r.get("rss_peak_mb"), ".0f")}')
        print(f'{r["label"]:<20} {"on" if r["joint_wrenches"] else "off":<3} '
              f'{r["rate"]:>6.0f} {m["sent"]:>7} {m["answered"]:>8} {m["lost"]:>6} '
              f'{_f(lost_pct, ".1f"):>6} {_f(m["p50"]):>6} {_f(m["p90"]):>6} '
              f'{_f(m["p99"]):>6} {_f(m["max"]):>7}  {_f(r.get("cpu_pct"), ".0f"):>5} '
              f'{_f(r.get("cpu_per_setpoint_ms"), ".3f"):>6} {rss:>22}  {"; ".join(target)}')
    print('CPU% = node utime+stime over the measured phase, % of one core; CPU/sp = node CPU '
          'ms per answered setpoint')
    print('(1 / CPU/sp = the rate one core could sustain for this node)')

    print()
    print("== sender, receiver, recovery and the node's own counters")
    head = (f'{"case":<20} {"jw":<3} {"send Hz":>8} {"late p99":>8} {"pub µs":>6} '
            f'{"snd%":>5} {"rcv%":>5} {"p50 1st/last 10%":>17} {"warm-up p50/p99":>16} '
            f'{"recovery ans/sent":>17} {"rec p50/max":>12}')
    print(head)
    print('-' * len(head))
    for r in results:
        m, rec = r['measured'], r['recovery']
        print(f'{r["label"]:<20} {"on" if r["joint_wrenches"] else "off":<3} '
              f'{_f(m.get("send_rate"), ".0f"):>8} {_f(m.get("send_late_p99_us"), ".0f"):>8} '
              f'{_f(m.get("send_pub_us"), ".0f"):>6} {_f(r.get("sender_cpu_pct"), ".0f"):>5} '
              f'{_f(r.get("receiver_cpu_pct"), ".0f"):>5} '
              f'{_f(m.get("p50_first10")) + "/" + _f(m.get("p50_last10")):>17} '
              f'{_f(r["warmup"]["p50"]) + "/" + _f(r["warmup"]["p99"]):>16} '
              f'{str(rec["answered"]) + "/" + str(rec["sent"]):>17} '
              f'{_f(rec["p50"]) + "/" + _f(rec["max"]):>12}')
    print('late p99 = sender lateness vs its schedule (µs); pub µs = median time of the '
          'four publish() calls of a setpoint; snd%/rcv% = their CPU; warm-up = '
          f'{WARMUP[1]} setpoints at {WARMUP[0]:g} Hz before the measured phase (unloaded '
          f'latency); recovery = {RECOVERY[1]} at {RECOVERY[0]:g} Hz after the drain pause')

    print()
    head = (f'{"case":<20} {"jw":<3} {"sent":>7} {"recv.pose":>9} {"in-dropped":>10} '
            f'{"computed":>8} {"rejected":>8} {"node mean/max ms":>17} {"ans-lost":>8}  '
            f'rejected by reason')
    print('node /diagnostics (cumulative: warm-up + measured): in-dropped = poses sent but '
          'never received by the node (keep-last overwrite)')
    print(head)
    print('-' * len(head))
    for r in results:
        d = r.get('diag')
        if not d:
            print(f'{r["label"]:<20} (no /diagnostics received)')
            continue
        sent = r['diag_total_sent']
        computed, rejected = int(d.get('computed', 0)), int(d.get('rejected', 0))
        received = sum(int(d.get(f'received.{k}', 0)) for k in ('pose', 'setpoint', 'trajectory'))
        answered = r['warmup']['answered'] + r['measured']['answered']
        reasons = ', '.join(f'{k[9:]}={v}' for k, v in d.items()
                            if k.startswith('rejected.') and v not in ('0', ''))
        print(f'{r["label"]:<20} {"on" if r["joint_wrenches"] else "off":<3} {sent:>7} '
              f'{received:>9} {sent - received:>10} {computed:>8} {rejected:>8} '
              f'{d.get("compute_time_mean_ms", "") + "/" + d.get("compute_time_max_ms", ""):>17} '
              f'{computed - answered:>8}  {reasons or "-"}')
    print('node mean/max ms = its compute_time (pose callback entry -> outputs published); '
          'ans-lost = computed but not received by the receiver')

    print()
    print('== inputs used: a sample of answered setpoints recomputed offline; "own" = computed '
          'with its own twist, accel and wrench')
    for r in results:
        chk = r['measured'].get('inputs')
        rc = r.get('node_rc')
        rc_text = 'node exit 0' if rc == 0 else f'NODE EXIT {rc}'
        if chk:
            print(f'{r["label"]:<20} {"on" if r["joint_wrenches"] else "off":<3} own '
                  f'{chk["own"]}/{chk["checked"]} ({100.0 * chk["own"] / chk["checked"]:.0f} %), '
                  f'with another setpoint\'s twist {chk["twist_other"]}; max |df| own '
                  f'{_f(chk["max_df_own"], ".1e")} N, all {_f(chk["max_df"], ".1e")} N; '
                  f'{rc_text}')
        else:
            print(f'{r["label"]:<20} {"on" if r["joint_wrenches"] else "off":<3} (not checked); '
                  f'{rc_text}')

    report_profile(results)
    floods = [r for r in results if r['label'].startswith('flood')]
    if floods:
        print()
        print(f'== flood: bounded and answering afterwards? (OK = RSS grew < {RSS_GROWTH_MB:g} '
              f'MB, every recovery setpoint answered at p50 <= {RECOVERY_SLOWDOWN:g}x the '
              f'warm-up p50 + 1 ms, node exit 0)')
        for r in floods:
            m, rec, warm = r['measured'], r['recovery'], r['warmup']
            growth = r.get('rss_end_mb', math.nan) - r.get('rss_start_mb', math.nan)
            ok = (rec['answered'] == rec['sent'] and r.get('node_rc') == 0
                  and growth < RSS_GROWTH_MB
                  and rec['p50'] <= RECOVERY_SLOWDOWN * warm['p50'] + 1.0)
            print(f'{r["label"]:<20} {"on" if r["joint_wrenches"] else "off":<3} sent '
                  f'{m["sent"]} at {_f(m.get("send_rate"), ".0f")} Hz, answered {m["answered"]} '
                  f'({100.0 * m["answered"] / max(m["sent"], 1):.1f} %), latency of the answered '
                  f'p50/max {_f(m["p50"])}/{_f(m["max"])} ms; RSS {_f(growth, "+.1f")} MB over '
                  f'the flood, peak {_f(r.get("rss_peak_mb"), ".0f")} MB; after it: '
                  f'{rec["answered"]}/{rec["sent"]} answered, p50 {_f(rec["p50"])} ms '
                  f'(warm-up before it: p50 {_f(warm["p50"])} ms)'
                  + ('  OK' if ok else '  NOT OK'))

    pairs = {}
    for r in results:
        pairs.setdefault((r['label'], r['rate']), {})[r['joint_wrenches']] = r
    ratios = [(k, v) for k, v in pairs.items() if len(v) == 2]
    if ratios:
        print()
        print('== joint wrenches on / off')
        for (label, rate), v in ratios:
            on, off = v[True], v[False]
            p50_on, p50_off = on['measured']['p50'], off['measured']['p50']
            cpu_on = on.get('cpu_per_setpoint_ms', math.nan)
            cpu_off = off.get('cpu_per_setpoint_ms', math.nan)
            print(f'{label:<20} {rate:>6.0f} Hz  p50 {_f(p50_on)}/{_f(p50_off)} ms = '
                  f'{_f(p50_on / p50_off)}x   CPU/setpoint {_f(cpu_on, ".3f")}/'
                  f'{_f(cpu_off, ".3f")} ms ({_f(cpu_on - cpu_off, "+.3f")} ms)')


@dataclasses.dataclass
class Case:
    label: str
    form: str            # four | setpoint | trajectory
    rate: float          # setpoints (trajectories) a second
    duration: float
    jw: bool             # publish_joint_wrenches


def parse_cases(text, args) -> list:
    """'setpoint@1000,four@1000,setpoint@1000+jw,trajectory@2,flood,flood-four'."""
    cases = []
    for spec in (part.strip() for part in text.split(',') if part.strip()):
        jw = spec.endswith('+jw')
        spec = spec.removesuffix('+jw')
        if spec in ('flood', 'flood-four'):
            form = 'four' if spec == 'flood-four' else 'setpoint'
            cases.append(Case(spec, form, FLOOD_RATE, args.flood_seconds, jw))
            continue
        form, _, rate = spec.partition('@')
        if form not in ('four', 'setpoint', 'trajectory') or not rate:
            raise SystemExit(f'error: bad case {spec!r} (FORM@RATE[+jw], flood, flood-four)')
        label = f'{form} {float(rate):g} Hz' + (' jw' if jw else '')
        cases.append(Case(label, form, float(rate), args.duration, jw))
    return cases


def main():
    if sys.argv[1:3] == ['--role', 'node']:          # the instrumented node (--profile)
        out = argparse.Namespace(out=sys.argv[4])
        return run_profiled_node(out, sys.argv[sys.argv.index('--') + 1:])
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--cases', default=DEFAULT_CASES,
                        help='comma-separated cases FORM@RATE[+jw] (FORM: setpoint, four, '
                             'trajectory; +jw: joint wrenches on), flood (setpoint form), '
                             f'flood-four (default {DEFAULT_CASES})')
    parser.add_argument('--duration', type=float, default=60.0,
                        help='seconds of each measured rate (default 60)')
    parser.add_argument('--flood-seconds', type=float, default=10.0,
                        help='seconds of the 10 kHz flood (default 10)')
    parser.add_argument('--trajectory-points', type=int, default=1000,
                        help='points of each trajectory of the trajectory case (default 1000)')
    parser.add_argument('--wrench-every', type=int, default=10,
                        help='setpoint form: publish external_wrench with every N-th setpoint '
                             '(default 10: 100 Hz at 1 kHz; the four topics send it with '
                             'every setpoint)')
    parser.add_argument('--profile', action='store_true',
                        help='run the node instrumented (thread CPU of decoding, core, '
                             'publishing, callbacks) and print the split per setpoint')
    parser.add_argument('--joint-states', choices=('on', 'off'), default='on',
                        help='publish_joint_states of the node (default on)')
    parser.add_argument('--sync-policy', choices=('latest', 'exact'), default='latest')
    parser.add_argument('--qos-depth', type=int, default=10,
                        help="the node's qos_depth, also used by the sender (default 10)")
    parser.add_argument('--quick', action='store_true',
                        help='short runs (5 s per case, 2 s flood): a smoke test, not a benchmark')
    parser.add_argument('--domain-id', type=int,
                        default=int(os.environ.get('NODE_LATENCY_DOMAIN_ID', 47)),
                        help='ROS_DOMAIN_ID of all processes (default $NODE_LATENCY_DOMAIN_ID '
                             'or 47)')
    parser.add_argument('--grace', type=float, default=2.0,
                        help='seconds after the measured phase for late answers (default 2; '
                             '>= 2 diagnostics periods)')
    parser.add_argument('--spin-us', type=int, default=60,
                        help='busy-wait this long before each send, sleep before (default 60)')
    parser.add_argument('--node-cmd', default='',
                        help='command that starts the node instead of the console script '
                             '(e.g. a profiling wrapper); --ros-args ... are appended')
    parser.add_argument('--node-arg', action='append', default=[],
                        help='extra argument after --ros-args, e.g. --node-arg=-p '
                             '--node-arg=input_timeout:=0.5 (repeatable)')
    parser.add_argument('--check-samples', type=int, default=200,
                        help='recompute this many answered setpoints per case offline and '
                             'count those computed with their own twist/accel/wrench '
                             '(default 200; 0: off; assumes the default model and gravity)')
    parser.add_argument('--keep', metavar='DIR', default='',
                        help='write the raw records and logs to DIR (default: a temporary '
                             'directory, removed)')
    parser.add_argument('--json', metavar='FILE', default='', help='also write results as JSON')
    parser.add_argument('--cpu-dma-latency', metavar='US', type=int, default=None,
                        help='hold /dev/cpu_dma_latency at US µs for the whole run (0: the '
                             'CPUs poll instead of halting when idle; needs root; the '
                             "machine-wide setting that tuned's latency-performance makes)")
    # internal: the child processes
    parser.add_argument('--role', choices=('sender', 'receiver', 'sink'), help=argparse.SUPPRESS)
    parser.add_argument('--out', help=argparse.SUPPRESS)
    parser.add_argument('--rate', type=float, help=argparse.SUPPRESS)
    parser.add_argument('--form', default='four', help=argparse.SUPPRESS)
    parser.add_argument('--points', type=int, default=1000, help=argparse.SUPPRESS)
    parser.add_argument('--ns', default=NAMESPACE, help=argparse.SUPPRESS)
    parser.add_argument('--base-frame', default='base', help=argparse.SUPPRESS)
    args = parser.parse_args()

    if args.role == 'sender':
        return run_sender(args)
    if args.role == 'receiver':
        return run_receiver(args)
    if args.role == 'sink':
        return run_wrench_sink(args)

    if args.cpu_dma_latency is not None and args.cpu_dma_latency < 0:
        parser.error(f'--cpu-dma-latency must be >= 0 µs, got {args.cpu_dma_latency}')
    if args.quick:
        args.duration = min(args.duration, 5.0)
        args.flood_seconds = min(args.flood_seconds, 2.0)
    if any(key in arg for arg in args.node_arg
           for key in ('model_file', 'gravity', 'formulation')):
        args.check_samples = 0      # the offline check assumes the default model
    cases = parse_cases(args.cases, args)
    deviation = check_trajectory()
    if not deviation < 1e-12:
        print(f'error: the periodic spiral deviates {deviation:.3g} from paper_state',
              file=sys.stderr)
        return 1
    try:
        latency_hold = hold_cpu_dma_latency(args.cpu_dma_latency)
    except OSError as err:
        print(f'error: --cpu-dma-latency {args.cpu_dma_latency}: {err}', file=sys.stderr)
        return 2
    load = os.getloadavg()
    print(f'node_latency: domain {args.domain_id}, cases {args.cases}, {args.duration:g} s '
          f'each, flood {args.flood_seconds:g} s, joint states {args.joint_states}, '
          f'sync_policy {args.sync_policy}, qos_depth {args.qos_depth}, wrench every '
          f'{args.wrench_every} setpoints, profile {"on" if args.profile else "off"}; '
          f'{os.cpu_count()} cores, load {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}; '
          f'trajectory check {deviation:.1e}; {idle_state(args.cpu_dma_latency)}')

    # A SIGTERM to this script unwinds like Ctrl-C, so that the children are stopped.
    signal.signal(signal.SIGTERM, lambda *_: (_ for _ in ()).throw(KeyboardInterrupt()))
    results = []
    temp = None
    if args.keep:
        workdir = Path(args.keep)
        workdir.mkdir(parents=True, exist_ok=True)
    else:
        temp = tempfile.TemporaryDirectory(prefix='node_latency_')
        workdir = Path(temp.name)
    try:
        for case in cases:
            print(f'  running {case.label} ({case.duration:g} s) ...', flush=True)
            results.append(run_case(args, workdir, case))
            results[-1]['label'] = case.label
    except KeyboardInterrupt:
        print('interrupted', file=sys.stderr)
        return 130
    except RuntimeError as err:
        print(f'error: {err}', file=sys.stderr)
        if temp is not None:        # the temporary directory goes: show the logs here
            for log in sorted(workdir.glob('*.log')):
                text = log.read_text().strip()
                if text:
                    print(f'--- {log.name}\n{text[-2000:]}', file=sys.stderr)
        return 1
    finally:
        if temp is not None:
            temp.cleanup()
        if latency_hold is not None:      # the kernel drops the request with the descriptor
            os.close(latency_hold)
    report(results, args)
    load = os.getloadavg()
    print(f'\nload at the end: {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} '
          f'({os.cpu_count()} cores)')
    if args.json:
        for r in results:
            r['measured'].pop('latency_ms', None)
        Path(args.json).write_text(json.dumps(results, indent=1, default=float))
    return 0


if __name__ == '__main__':
    sys.exit(main())
