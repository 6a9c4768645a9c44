"""
The profile of bench/node_latency.py (--profile): where the node's CPU goes, from its own hook.

The node times its stages itself when ``RRRP_NODE_PROFILE`` names a file in its environment
(``rrrp_dynamics.node_profile``: thread CPU of decoding, the stream and core, publishing,
each input callback, the diagnostics timer and the trajectory worker) and writes the totals
there when it stops; ``profile_environment`` asks a case's node for it, ``report_profile``
prints the split per computed setpoint (a trajectory case: per trajectory).
"""
from __future__ import annotations

from rrrp_dynamics.node_profile import PROFILE_VARIABLE, SLOW_CALLBACK_NS


def profile_environment(env: dict, path) -> dict:
    """Return ``env`` asking the node to write its stage times to ``path``."""
    return {**env, PROFILE_VARIABLE: str(path)}


def report_profile(results):
    """Print the node's CPU per answer, split by where it went (--profile)."""
    rows = [r for r in results if 'profile' in r]
    if not rows:
        return
    print()
    print("== node CPU per computed setpoint (trajectory: per trajectory), from the node's "
          'stage timing, whole run (warm-up + measured + recovery), µs')
    head = (f'{"case":<20} {"count":>7} {"total":>7} {"main":>7} {"executor":>8} {"decode":>7} '
            f'{"stream":>7} {"publish":>7} {"rest":>6} {"diag":>6} {"worker":>7} '
            f'{"other thr":>9}')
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
        rest = t['callbacks'] - t['decode'] - t['core'] - t['publish']
        worker = t.get('trajectory', 0)
        print(f'{r["label"]:<20} {count:>7} {us(p["process_ns"]):>7.0f} {us(p["main_ns"]):>7.0f} '
              f'{us(executor):>8.0f} {us(t["decode"]):>7.1f} {us(t["core"]):>7.0f} '
              f'{us(t["publish"]):>7.1f} {us(rest):>6.1f} {us(t["diagnostics"]):>6.1f} '
              f'{us(worker):>7.0f} {us(p["process_ns"] - p["main_ns"] - worker):>9.0f}')
    print('total = process CPU from spin() on; main = its main thread; executor = main thread '
          'outside the callbacks (rclpy wait sets, taking messages, services, timers); decode '
          '= CDR → values; stream = SetpointStream: checks and InverseDynamics.solve; publish '
          '= writing and publishing the outputs, node bookkeeping; rest = the callback '
          'outside these; worker = the trajectory worker (checks, solve_batch, publishing); '
          'other thr = DDS and rcl threads')
    report_slow_callbacks(rows)


def report_slow_callbacks(rows):
    """Print how many input callbacks took longer than SLOW_CALLBACK_NS, and the worst five."""
    print()
    print(f'input callbacks longer than {SLOW_CALLBACK_NS / 1e6:g} ms: their thread CPU of '
          'the wall time and its split (µs)')
    for r in rows:
        slow = sorted(r['profile'].get('slow_callbacks', []), key=lambda c: -c['wall_us'])
        worst = '; '.join(
            f'CPU {c["cpu_us"]} of {c["wall_us"]} = decode {c["decode_us"]} stream '
            f'{c["core_us"]} publish {c["publish_us"]} rest '
            f'{c["cpu_us"] - c["decode_us"] - c["core_us"] - c["publish_us"]}'
            for c in slow[:5])
        during = {k: sum(c.get(k, 0) for c in slow) for k in ('faults', 'waits', 'preempted',
                                                              'gc')}
        print(f'{r["label"]:<20} {len(slow):>5}  during them: page faults {during["faults"]}, '
              f'waits {during["waits"]}, preemptions {during["preempted"]}, GC runs '
              f'{during["gc"]}; worst: {worst}')
