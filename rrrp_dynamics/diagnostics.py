"""
The node's /diagnostics report without ROS: counts and last values → level, message, values.

``NodeStats`` holds the last values of the setpoints the node answered (times, solver
figures, input ages, last errors); the counts live in the stream's
``counters.StreamCounters``.  ``DiagnosticsReport.make`` turns both into what the node
publishes as one diagnostic_msgs/DiagnosticStatus: a level (OK, WARN, ERROR), a message
and the (key, value) strings of its KeyValues; the node only wraps them into messages.

Core (no ROS): imports nothing of the package.
"""
from __future__ import annotations

import numpy as np

#: The levels of diagnostic_msgs/DiagnosticStatus.
OK, WARN, ERROR = 0, 1, 2
_NS = 1e9


class NodeStats:
    """The last values of the node's setpoints and trajectories (counts: StreamCounters)."""

    def __init__(self):
        self.last_error = ''
        self.last_rejected = False       # the most recent decision was a rejection
        self.solver_iterations = None
        self.residual = None
        self.ik_iterations = None
        self.leg_condition = None
        self.platform_condition = None
        self.time_last = 0               # ns, message entry -> published, of the last setpoint
        self.time_sum = 0
        self.time_max = 0
        self.ages = {'twist': None, 'accel': None, 'wrench': None}
        self.pose_latency = None         # node clock at computation − pose stamp (ns)
        self.last_computed_clock = None  # node clock (ns) of the last computed setpoint
        self.trajectory_last_error = ''
        self.trajectory_points = None    # of the last trajectory computed
        self.trajectory_time = None      # ns, its message entry -> published
        self.last_outcome = None         # the last Computed, read at the next report

    def published(self, outcome, elapsed_ns: int, now_ns: int):
        """Note a setpoint published ``elapsed_ns`` after its message arrived."""
        self.last_rejected = False
        self.time_last = elapsed_ns
        self.time_sum += elapsed_ns
        self.time_max = max(self.time_max, elapsed_ns)
        self.last_outcome = outcome
        self.pose_latency = now_ns - outcome.stamp
        self.last_computed_clock = now_ns

    def rejected(self, reason: str, message: str):
        self.last_rejected = True
        self.last_error = f'{reason}: {message}'

    def settle(self):
        """Fill the last values from the last computed setpoint (kept off the hot path)."""
        outcome, self.last_outcome = self.last_outcome, None
        if outcome is None:
            return
        result, motion = outcome.result, outcome.result.motion
        self.solver_iterations = result.solver_iterations
        self.residual = result.residual
        self.ik_iterations = motion.ik_iterations
        self.leg_condition = float(np.max(motion.leg_condition))
        self.platform_condition = float(motion.platform_condition)
        self.ages.update(outcome.ages)


def _fmt(value, spec='.6g') -> str:
    return '' if value is None else format(value, spec)


def _seconds(ns) -> str:
    return '' if ns is None else format(ns / _NS, '.6g')


def _ms(ns) -> str:
    return '' if ns is None else format(ns / 1e6, '.4f')


def counter_values(snapshot: dict, reject_reasons, trajectory_reasons, received,
                   inputs) -> dict:
    """
    Return the node's counters of a StreamCounters.snapshot(), as /diagnostics names them.

    computed, rejected, rejected.<reason> (every one of ``reject_reasons``, then any other
    counted), received.<input>, malformed.<input>, trajectory_computed, trajectory_rejected,
    trajectory_rejected.<reason> (every one of ``trajectory_reasons``).
    """
    rejected, trajectory_rejected = snapshot['rejected'], snapshot['trajectory_rejected']
    reasons = tuple(reject_reasons) + tuple(r for r in rejected if r not in reject_reasons)
    out = {'computed': snapshot['computed'], 'rejected': sum(rejected.values())}
    out.update({f'rejected.{r}': rejected[r] for r in reasons})
    out.update({f'received.{t}': snapshot['received'][t] for t in received})
    out.update({f'malformed.{t}': snapshot['malformed'][t] for t in inputs})
    out['trajectory_computed'] = snapshot['trajectories']
    out['trajectory_rejected'] = sum(trajectory_rejected.values())
    out.update({f'trajectory_rejected.{r}': trajectory_rejected[r] for r in trajectory_reasons})
    return out


def drive_summary(drive, max_motor_torque) -> str:
    """Return the /diagnostics value ``drive``: off, or on with its ratio and torque bound."""
    if drive is None:
        return 'off'
    bound = max_motor_torque
    return (f'on: k = {drive.ratio:.6g} rad/m, motor currents '
            f'{"on" if drive.torque_constant is not None else "off"}, '
            f'max_motor_torque {"off" if bound is None else format(bound, "g") + " N·m"}')


class DiagnosticsReport:
    """One report a period: what changed since the last one decides WARN."""

    def __init__(self, condition_warn: float, period: float):
        self.condition_warn = condition_warn
        self.period = period
        self._previous = {}            # the counts of the last report

    def make(self, counts: dict, stats: NodeStats, *, now_ns: int, pending: int,
             sync_policy: str, model: str, drive: str):
        """
        Return (level, message, [(key, value), …]) of one report.

        ``counts``: the node's counters (``computed``, ``rejected``, ``rejected.<reason>``,
        ``trajectory_*``, ``received.*``, ``malformed.*``) and ``wrench_dropped``,
        ``motion_zeroed``, ``ignored_inputs``.
        """
        stats.settle()
        period = {key: counts[key] - self._previous.get(key, 0)
                  for key in ('rejected', 'wrench_dropped', 'trajectory_rejected')}
        self._previous = dict(counts)
        computed, rejected = counts['computed'], counts['rejected']
        level, message = OK, f'{computed} setpoints computed'
        warnings = []
        if computed == 0 and rejected == 0:
            message = 'waiting for pose_setpoint'
        worst = max((c for c in (stats.leg_condition, stats.platform_condition)
                     if c is not None), default=None)
        if worst is not None and worst > self.condition_warn:
            warnings.append(f'near a singularity: condition number {worst:.3g} > '
                            f'condition_warn {self.condition_warn:g}')
        if period['rejected']:
            warnings.append(f'{period["rejected"]} setpoints rejected in the last '
                            f'{self.period:g} s')
        if period['wrench_dropped']:
            warnings.append(f'{period["wrench_dropped"]} stale external_wrench dropped')
        if period['trajectory_rejected']:
            warnings.append(f'{period["trajectory_rejected"]} setpoint trajectories rejected '
                            f'in the last {self.period:g} s')
        if warnings:
            level, message = WARN, '; '.join(warnings)
        if stats.last_rejected:
            level, message = ERROR, f'last setpoint rejected: {stats.last_error}'
        mean = stats.time_sum / computed if computed else None
        since = (None if stats.last_computed_clock is None
                 else now_ns - stats.last_computed_clock)
        values = [
            ('computed', str(computed)),
            ('rejected', str(rejected)),
            *((key, str(n)) for key, n in counts.items() if key.startswith('rejected.')),
            ('last_error', stats.last_error),
            *((key, str(n)) for key, n in counts.items() if key.startswith('trajectory_')),
            ('trajectory_last_error', stats.trajectory_last_error),
            ('trajectory_points_last', _fmt(stats.trajectory_points, 'd')),
            ('trajectory_time_last_ms', _ms(stats.trajectory_time)),
            ('solver_iterations', _fmt(stats.solver_iterations, 'd')),
            ('solver_residual', _fmt(stats.residual, '.3e')),
            ('ik_iterations', _fmt(stats.ik_iterations, 'd')),
            ('leg_condition_max', _fmt(stats.leg_condition)),
            ('platform_condition', _fmt(stats.platform_condition)),
            ('condition_warn', format(self.condition_warn, 'g')),
            ('compute_time_last_ms', _ms(stats.time_last if computed else None)),
            ('compute_time_mean_ms', _ms(mean)),
            ('compute_time_max_ms', _ms(stats.time_max if computed else None)),
            ('input_age.twist_s', _seconds(stats.ages['twist'])),
            ('input_age.accel_s', _seconds(stats.ages['accel'])),
            ('input_age.wrench_s', _seconds(stats.ages['wrench'])),
            ('pose_latency_s', _seconds(stats.pose_latency)),
            ('time_since_last_computed_s', _seconds(since)),
            ('wrench_dropped', str(counts['wrench_dropped'])),
            ('motion_zeroed', str(counts['motion_zeroed'])),
            ('ignored_inputs', str(counts['ignored_inputs'])),
            ('pending_setpoints', str(pending)),
            *((key, str(n)) for key, n in counts.items()
              if key.startswith(('received.', 'malformed.'))),
            ('sync_policy', sync_policy),
            ('model', model),
            ('drive', drive),
        ]
        return level, message, values
