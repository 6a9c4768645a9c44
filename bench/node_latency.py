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

Setpoints among trajectories (``under@RATE``): the setpoint form at RATE, and during the
measured phase a trajectory of --under-points points (default 10,000) every --under-every
seconds on the same ``setpoint`` topic; the node computes trajectories on a worker thread,
so no setpoint may be lost (target 0) and every trajectory is answered (its answer time =
feedforward_trajectory received − its publish() called).

--profile: the node times its own stages (``RRRP_NODE_PROFILE`` in its environment,
rrrp_dynamics/node_profile.py) and writes them when it stops; the split per setpoint is
printed (latency_profile.py).  The parts of this script: latency_apparatus.py (the node's
process, the receiver and the sink, clocks, CPU and memory), latency_cases.py (the cases,
their analysis and report), latency_profile.py; here the message templates, the sender and
the command line.

Environment: every subprocess gets ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and
ROS_DOMAIN_ID = --domain-id (default $NODE_LATENCY_DOMAIN_ID or 47).  The script always ends
its subprocesses (SIGINT, then SIGKILL after a timeout).
"""
from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import signal
import struct
import sys
import tempfile
import time

from latency_apparatus import (_qos, _say, _set_timer_slack, check_trajectory,
                               hold_cpu_dma_latency, idle_state, monotonic_ns, NAMESPACE, NS,
                               periodic_spiral, RECOVERY, run_receiver, run_wrench_sink,
                               STARTUP_TIMEOUT, TRAJECTORY_WARMUP, WARMUP)
from latency_cases import DEFAULT_CASES, parse_cases, report, run_case
import numpy as np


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
        # 1 ms apart: beyond 4.294 s the seconds carry (nanosec is a uint32 below 1 s)
        point.time_from_start.sec, point.time_from_start.nanosec = divmod(k * 1_000_000, NS)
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
              'setpoint': (MultiDOFJointTrajectory, 'setpoint'),
              'plan': (MultiDOFJointTrajectory, 'setpoint')}
    used = {'four': ('twist', 'accel', 'wrench', 'pose'), 'setpoint': ('wrench', 'setpoint'),
            'trajectory': ('setpoint',),
            # a writer of its own for the trajectories: in the setpoints' keep-last history
            # a large one would be overwritten by the next setpoints before it is delivered
            'under': ('wrench', 'setpoint', 'plan')}[args.form]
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
        if args.form in ('trajectory', 'under') else None

    origin = [None]       # realtime ns of the first setpoint: trajectory time 0
    last_stamp = [0]
    records = {key: [] for key in ('phase', 'stamp', 'sched', 'sent', 'first', 'wrench')}
    # under: the trajectories sent among the measured setpoints (stamp, publish() called)
    under = {'phase': None, 'every': max(1, round(args.rate * args.under_every)),
             'stamp': [], 'sent': []}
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

    def send_trajectory(k, s, rows, topic='setpoint'):
        STAMP.pack_into(trajectory, 4, *divmod(s, NS))
        data = bytes(trajectory)
        sent = monotonic_ns()
        publish[topic](data)
        return sent

    def send_under(k, s, rows):
        sent = send_setpoint(k, s, rows)
        if under['phase'] == 1 and k % under['every'] == 0:
            under['stamp'].append(s)
            under['sent'].append(send_trajectory(k, s, rows, 'plan'))
        return sent

    send = {'four': send_four, 'setpoint': send_setpoint,
            'trajectory': send_trajectory, 'under': send_under}[args.form]

    def phase(index, rate, count, spin_ns):
        under['phase'] = index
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
                 traj_stamp=np.array(under['stamp'], np.int64),
                 traj_sent=np.array(under['sent'], np.int64),
                 **{k: np.concatenate(v) if v else np.empty(0, np.int64)
                    for k, v in records.items()})
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def main():
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--cases', default=DEFAULT_CASES,
                        help='comma-separated cases FORM@RATE[+jw] (FORM: setpoint, four, '
                             'trajectory, under: setpoints with a trajectory of --under-points '
                             'every --under-every s; +jw: joint wrenches on), flood (setpoint '
                             'form), '
                             f'flood-four (default {DEFAULT_CASES})')
    parser.add_argument('--duration', type=float, default=60.0,
                        help='seconds of each measured rate (default 60)')
    parser.add_argument('--flood-seconds', type=float, default=10.0,
                        help='seconds of the 10 kHz flood (default 10)')
    parser.add_argument('--trajectory-points', type=int, default=1000,
                        help='points of each trajectory of the trajectory case (default 1000)')
    parser.add_argument('--under-points', type=int, default=10_000,
                        help='case under@RATE: points of each trajectory sent among the '
                             'setpoints (default 10000)')
    parser.add_argument('--under-every', type=float, default=1.0,
                        help='case under@RATE: seconds between those trajectories (default 1)')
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
