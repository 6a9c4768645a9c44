"""
The cases of bench/node_latency.py: what each runs, how it is analysed and reported.

A case (``Case``, parsed from ``--cases``) is one fresh node and its peers through four
phases (warm-up, measured, drain, recovery): ``run_case`` runs it, ``analyse`` joins the
sender's and the receiver's records by stamp (latency, losses, CPU, memory, the node's
/diagnostics counters, a sample recomputed offline), ``report`` prints every case's
figures and its targets.
"""
from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
import sys
import time

from latency_apparatus import (Child, cpu_seconds, memory_kb, node_command, NS,
                               periodic_spiral, RECOVERY, ros_env, STARTUP_TIMEOUT, WARMUP)
from latency_profile import profile_environment, report_profile
import numpy as np

DEFAULT_CASES = 'setpoint@1000,setpoint@2000,four@1000,setpoint@1000+jw,trajectory@2,flood'
TRAJECTORY_TARGET_MS = 20.0  # a 1,000-point trajectory answered end to end
FLOOD_RATE = 10_000.0
P99_TARGET_MS = {('setpoint', 1000.0): 2.0, ('four', 1000.0): 3.0}   # issue #11
ZERO_LOSS_RATES = (1000.0, 2000.0)
PHASES = ('warmup', 'measured', 'recovery')
RSS_GROWTH_MB = 10.0         # flood verdict: RSS growth over the flood
RECOVERY_SLOWDOWN = 3.0      # flood verdict: recovery p50 vs warm-up p50


@dataclasses.dataclass
class Case:
    label: str
    form: str            # four | setpoint | trajectory | under (setpoints among trajectories)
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
        if form not in ('four', 'setpoint', 'trajectory', 'under') or not rate:
            raise SystemExit(f'error: bad case {spec!r} (FORM@RATE[+jw], flood, flood-four)')
        label = (f'{form} {float(rate):g} Hz' if form != 'under'
                 else f'under-traj {float(rate):g} Hz') + (' jw' if jw else '')
        cases.append(Case(label, form, float(rate), args.duration, jw))
    return cases


def run_case(args, workdir: Path, case: Case) -> dict:
    label, rate, duration, joint_wrenches = case.label, case.rate, case.duration, case.jw
    env = ros_env(args)
    tag = label.replace(' ', '_').replace('/', '_')
    me = [sys.executable, str(Path(__file__).resolve().with_name('node_latency.py'))]
    common = ['--ns', args.ns, '--qos-depth', str(args.qos_depth),
              '--base-frame', args.base_frame, '--grace', str(args.grace),
              '--form', case.form,
              '--points', str(args.under_points if case.form == 'under'
                              else args.trajectory_points),
              '--under-every', str(args.under_every),
              '--wrench-every', str(args.wrench_every)]
    profile_path = workdir / f'{tag}.profile.json' if args.profile else None
    node = receiver = sender = sink = None
    samples = {}
    rss_peak = [0]
    try:
        node_env = env if profile_path is None else profile_environment(env, profile_path)
        node = Child(node_command(args, joint_wrenches), node_env,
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
    if len(send['traj_stamp']):              # under: the trajectories among the setpoints
        answers = dict(zip(recv['traj_stamp'].tolist(), recv['traj_recv'].tolist()))
        sent = zip(send['traj_stamp'].tolist(), send['traj_sent'].tolist())
        times = [(answers[s] - t) / 1e6 for s, t in sent if s in answers]
        out['trajectories'] = {'sent': int(len(send['traj_stamp'])), 'answered': len(times),
                               **_percentiles(np.array(times))}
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
    if 'trajectories' in r:
        t = r['trajectories']
        out.append(f'trajectories answered {t["answered"]}/{t["sent"]} '
                   f'{"OK" if t["answered"] == t["sent"] else "MISS"}')
    return out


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

    unders = [r for r in results if 'trajectories' in r]
    if unders:
        print()
        print('== setpoints among trajectories: a trajectory every --under-every s while the '
              'setpoints run; its answer time = feedforward_trajectory received − setpoint '
              'message publish() called (ms)')
        for r in unders:
            m, t = r['measured'], r['trajectories']
            print(f'{r["label"]:<20} setpoints lost {m["lost"]}/{m["sent"]}, p99 '
                  f'{_f(m["p99"])} ms, max {_f(m["max"])} ms; trajectories answered '
                  f'{t["answered"]}/{t["sent"]}, answer time p50 {_f(t["p50"], ".1f")} ms, '
                  f'max {_f(t["max"], ".1f")} ms')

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
