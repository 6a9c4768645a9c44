"""
The node's /diagnostics report, its counters and its trajectory worker, without ROS.

``diagnostics.DiagnosticsReport`` turns counts and last values into a level, a message and
KeyValue strings; ``counters.StreamCounters`` keeps every count, from two threads;
``trajectory_worker.TrajectoryWorker`` computes one trajectory at a time, in order.
"""
from __future__ import annotations

import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from rrrp_dynamics.counters import StreamCounters
from rrrp_dynamics.diagnostics import DiagnosticsReport, ERROR, NodeStats, OK, WARN
from rrrp_dynamics.dynamics import InverseDynamics
from rrrp_dynamics.model import default_model
from rrrp_dynamics.setpoints import Computed
from rrrp_dynamics.trajectory_worker import TrajectoryWorker, WAITING_LIMIT

SEC = 1_000_000_000


def counts(**given) -> dict:
    base = {'computed': 0, 'rejected': 0, 'rejected.non_finite': 0,
            'trajectory_computed': 0, 'trajectory_rejected': 0, 'received.pose': 0,
            'malformed.pose': 0, 'wrench_dropped': 0, 'motion_zeroed': 0, 'ignored_inputs': 0}
    base.update({key.replace('__', '.'): value for key, value in given.items()})
    return base


def make(report, values, stats=None, now_ns=10 * SEC):
    return report.make(values, stats or NodeStats(), now_ns=now_ns, pending=0,
                       sync_policy='latest', model='paper', drive='off')


def test_a_node_that_has_seen_nothing_is_waiting():
    level, message, values = make(DiagnosticsReport(1e4, 1.0), counts())
    assert (level, message) == (OK, 'waiting for pose_setpoint')
    table = dict(values)
    assert [key for key, _ in values[:3]] == ['computed', 'rejected', 'rejected.non_finite']
    assert table['computed'] == '0' and table['compute_time_mean_ms'] == ''
    assert table['condition_warn'] == '10000' and table['drive'] == 'off'
    assert table['time_since_last_computed_s'] == '' and table['pending_setpoints'] == '0'


def _computed_setpoint(stamp):
    result = InverseDynamics(default_model()).solve([0, 0, 0.295], [0, 0, 0, 1], [0] * 6,
                                                    [0] * 6)
    return Computed(stamp, result, {'twist': 1000, 'accel': 2000, 'wrench': None})


def test_times_and_last_values_of_computed_setpoints():
    stats = NodeStats()
    outcome = _computed_setpoint(5 * SEC)
    stats.published(outcome, 2_000_000, 5 * SEC + 3_000_000)       # 2 ms; 3 ms after stamp
    stats.published(outcome, 4_000_000, 6 * SEC)                  # 4 ms
    level, message, values = make(DiagnosticsReport(1e4, 1.0), counts(computed=2), stats,
                                  now_ns=7 * SEC)
    table = dict(values)
    assert (level, message) == (OK, '2 setpoints computed')
    assert table['compute_time_last_ms'] == '4.0000'
    assert table['compute_time_mean_ms'] == '3.0000'
    assert table['compute_time_max_ms'] == '4.0000'
    assert table['pose_latency_s'] == '1' and table['time_since_last_computed_s'] == '1'
    assert table['input_age.twist_s'] == '1e-06' and table['input_age.wrench_s'] == ''
    leg = float(np.max(outcome.result.motion.leg_condition))
    assert table['leg_condition_max'] == format(leg, '.6g')
    assert int(table['solver_iterations']) == outcome.result.solver_iterations


def test_warnings_count_what_happened_since_the_last_report():
    report = DiagnosticsReport(1e4, 0.5)
    level, message, _ = make(report, counts(computed=3, rejected=2, wrench_dropped=1))
    assert level == WARN
    assert message == ('2 setpoints rejected in the last 0.5 s; 1 stale external_wrench '
                       'dropped')
    level, message, _ = make(report, counts(computed=4, rejected=2, wrench_dropped=1))
    assert (level, message) == (OK, '4 setpoints computed')
    level, message, _ = make(report, counts(computed=4, rejected=2, wrench_dropped=1,
                                            trajectory_rejected=3))
    assert (level, message) == (WARN, '3 setpoint trajectories rejected in the last 0.5 s')


def test_near_a_singularity_warns_and_a_last_rejection_is_an_error():
    stats = NodeStats()
    stats.leg_condition, stats.platform_condition = 50.0, 2e4
    level, message, _ = make(DiagnosticsReport(1e4, 1.0), counts(computed=1), stats)
    assert (level, message) == (WARN, 'near a singularity: condition number 2e+04 > '
                                      'condition_warn 10000')
    stats.rejected('stale_motion', 'too old')
    level, message, values = make(DiagnosticsReport(1e4, 1.0), counts(computed=1, rejected=1),
                                  stats)
    assert (level, message) == (ERROR, 'last setpoint rejected: stale_motion: too old')
    assert dict(values)['last_error'] == 'stale_motion: too old'


def test_the_report_loads_no_ros():
    code = ('import sys, rrrp_dynamics.diagnostics, rrrp_dynamics.counters, '
            'rrrp_dynamics.trajectory_worker, rrrp_dynamics.node_profile; '
            'print(sorted(m for m in sys.modules if m.split(".")[0] in '
            '("rclpy", "diagnostic_msgs", "rcl_interfaces")))')
    done = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                          timeout=120, check=True)
    assert done.stdout.strip() == '[]'


# ----- counters ----------------------------------------------------------------------------
def test_counters_from_two_threads_add_up():
    counters = StreamCounters()
    rounds = 20_000

    def setpoints():
        for k in range(rounds):
            counters.receive('pose')
            counters.compute(zeroed=k % 2 == 0)
            counters.reject('internal_error', computed=True)

    def trajectories():
        for _ in range(rounds):
            counters.receive('trajectory')
            counters.compute_trajectory(zeroed_points=3)
            counters.reject_trajectory('superseded')
    threads = [threading.Thread(target=setpoints), threading.Thread(target=trajectories)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    snapshot = counters.snapshot()
    assert snapshot['computed'] == 0 and snapshot['rejected'] == {'internal_error': rounds}
    assert snapshot['received'] == {'pose': rounds, 'trajectory': rounds}
    assert snapshot['motion_zeroed'] == rounds // 2 + 3 * rounds
    assert snapshot['trajectories'] == rounds
    assert snapshot['trajectory_rejected'] == {'superseded': rounds}


# ----- the trajectory worker ---------------------------------------------------------------
def _until_idle(worker):
    deadline = time.monotonic() + 30
    while not worker.idle():
        assert time.monotonic() < deadline, 'the worker did not finish'
        time.sleep(0.01)


def test_the_worker_runs_one_job_at_a_time_in_order():
    release, started, done, running = threading.Event(), threading.Event(), [], []

    def compute(job):
        running.append(job)
        assert len(running) - len(done) == 1          # never two at once
        started.set()
        if job == 0:
            assert release.wait(30)
        done.append(job)
    worker = TrajectoryWorker(compute, lambda job: pytest.fail(f'{job} given up'))
    try:
        worker.submit(0)
        assert started.wait(30)
        for job in range(1, WAITING_LIMIT + 1):          # all wait: within the limit
            worker.submit(job)
        assert not worker.idle()
        release.set()
        _until_idle(worker)
        assert done == list(range(WAITING_LIMIT + 1))
    finally:
        assert worker.stop()


def test_beyond_the_limit_the_oldest_waiting_job_is_given_up():
    release, started, done, superseded = threading.Event(), threading.Event(), [], []

    def compute(job):
        started.set()
        if job == 'first':
            assert release.wait(30)
        done.append(job)
    worker = TrajectoryWorker(compute, superseded.append, limit=2)
    try:
        worker.submit('first')
        assert started.wait(30)
        for job in ('second', 'third', 'fourth'):
            worker.submit(job)
        assert superseded == ['second']
        release.set()
        _until_idle(worker)
        assert done == ['first', 'third', 'fourth']
    finally:
        assert worker.stop()


def test_stopping_the_worker_lets_the_running_job_end_and_drops_the_waiting_one():
    release, started, done = threading.Event(), threading.Event(), []

    def compute(job):
        started.set()
        release.wait(30)
        done.append(job)
    worker = TrajectoryWorker(compute, lambda job: None)
    worker.submit('running')
    assert started.wait(30)
    worker.submit('waiting')
    threading.Timer(0.2, release.set).start()
    assert worker.stop()
    assert done == ['running']
