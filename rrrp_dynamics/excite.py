"""
Excitation trajectories for identification (``rrrp-dynamics excite``).

Each pose coordinate c_i of (x, y, z, roll, pitch, yaw) about home is a finite Fourier
series, the standard of identification (Swevers, Ganseman, Tükel, De Schutter and Van
Brussel, IEEE Trans. Robotics and Automation 13(5), 1997):

    c_i(t) = w(t) · Σ_{l=1..L} A_i (a_il sin(2π l f_0 t) + b_il cos(2π l f_0 t)) / l,

with L = ``harmonics`` (DEFAULT_HARMONICS) of the base frequency f_0 (DEFAULT_BASE_FREQUENCY),
A_i = AMPLITUDE_SCALE and coefficients a, b in [−1, 1].  The window w rises from 0 to 1 over
the first ``fade`` seconds and falls back over the last (a quintic smoothstep: w, ẇ, ẅ are
0 at both ends), so that the motion starts and ends at rest at home; the orientation is
RPY (spec §1), with exact twists and accelerations (trajectory.state_from_rpy).

The coefficients are chosen by scipy.optimize (Nelder–Mead from the best of a few random
starts, each scaled into the limits, within ``time_budget`` seconds) to minimise the
condition number of the regressor's base columns, scaled to unit norm
(base_parameters.base_parameters of InverseDynamics.regressor for ``params``), subject to
the limits, checked by the inverse dynamics of the samples (solve_batch): the stroke less
``stroke_margin``, the workspace (the IK of every sample), the actuator force limit (the
model's max_actuator_force unless given), and the leg speed and acceleration limits
(DEFAULT_MAX_LEG_SPEED, DEFAULT_MAX_LEG_ACCELERATION).  The optimisation looks at a coarse
grid (OPTIMISATION_RATE); the trajectory at ``rate`` is checked whole and shrunk (one factor
on every coefficient) until it keeps every limit.

A tool (no ROS): imports ``base_parameters``, ``csv_io``, ``dynamics``, ``errors``,
``model``, ``rotation``, ``trajectory``; numpy, scipy.
"""
from __future__ import annotations

from dataclasses import dataclass
import math
import time

import numpy as np

from .base_parameters import base_parameters
from .csv_io import INPUT_COLUMNS
from .dynamics import InverseDynamics
from .errors import SetpointError
from .model import Model
from .rotation import matrix_to_quaternion
from .trajectory import paper_state, state_from_rpy

DEFAULT_HARMONICS = 4
DEFAULT_BASE_FREQUENCY = 0.25               # Hz: harmonics up to DEFAULT_MAX_FREQUENCY
DEFAULT_MAX_FREQUENCY = DEFAULT_HARMONICS * DEFAULT_BASE_FREQUENCY
#: Largest amplitude of each coordinate's first harmonic (m, m, m, rad, rad, rad).
AMPLITUDE_SCALE = (0.012, 0.012, 0.010, 0.06, 0.06, 0.10)
DEFAULT_FADE = 2.0                          # s, at most a fifth of the duration
DEFAULT_MAX_LEG_SPEED = 0.1                 # m/s of q̇4
DEFAULT_MAX_LEG_ACCELERATION = 2.0          # m/s² of q̈4
DEFAULT_STROKE_MARGIN = 0.002               # m inside each end of the stroke
DEFAULT_TIME_BUDGET = 20.0                  # s of optimisation
DEFAULT_STARTS = 4
#: The optimisation's grid (Hz; at most OPTIMISATION_SAMPLES samples).
OPTIMISATION_RATE = 10.0
OPTIMISATION_SAMPLES = 300
COORDINATES = ('x', 'y', 'z', 'roll', 'pitch', 'yaw')


class ExcitationError(ValueError):
    """An excitation that cannot be made (options, or no trajectory inside the limits)."""


@dataclass(frozen=True)
class Limits:
    """What every sample must keep (m, m/s, m/s², N)."""

    stroke: tuple
    max_leg_speed: float
    max_leg_acceleration: float
    max_force: float


@dataclass(frozen=True)
class Excitation:
    """An optimised excitation: the table and how it was made."""

    table: np.ndarray               # (N, 26) solve's input columns (csv_io.INPUT_COLUMNS)
    coefficients: np.ndarray        # (6, L, 2): a_il, b_il of each coordinate
    condition_number: float         # of the base columns for params, on the whole table
    evaluations: int                # of the optimisation's objective
    peaks: dict                     # the largest |q̇4|, |q̈4|, |f| and the q4 range reached


# ----- the trajectory -------------------------------------------------------------------
def window(t, duration: float, fade: float):
    """Return the fade window and its two derivatives (a quintic smoothstep at each end)."""
    t = np.asarray(t, dtype=float)
    rising = np.clip(t / fade, 0.0, 1.0)
    falling = np.clip((duration - t) / fade, 0.0, 1.0)
    values, rates, accels = [], [], []
    for s, sign in ((rising, 1.0), (falling, -1.0)):
        values.append(s ** 3 * (10 + s * (6 * s - 15)))
        inside = (s > 0) & (s < 1)
        rates.append(np.where(inside, sign * 30 * s * s * (1 - s) ** 2 / fade, 0.0))
        accels.append(np.where(inside, 60 * s * (1 - s) * (1 - 2 * s) / fade ** 2, 0.0))
    (u, v), (du, dv), (ddu, ddv) = values, rates, accels
    return u * v, du * v + u * dv, ddu * v + 2 * du * dv + u * ddv


def coordinates(coefficients, t, duration: float, fade: float, base_frequency: float):
    """Return the six coordinates about home and their two derivatives at t: (3, N, 6)."""
    t = np.asarray(t, dtype=float)
    harmonics = coefficients.shape[1]
    order = np.arange(1, harmonics + 1)
    omega = 2 * np.pi * base_frequency * order                 # (L,)
    angle = omega[None, :] * t[:, None]                        # (N, L)
    sin, cos = np.sin(angle), np.cos(angle)
    a = coefficients[:, :, 0] * np.asarray(AMPLITUDE_SCALE)[:, None] / order   # (6, L)
    b = coefficients[:, :, 1] * np.asarray(AMPLITUDE_SCALE)[:, None] / order
    s = sin @ a.T + cos @ b.T                                  # (N, 6)
    sd = (cos * omega) @ a.T - (sin * omega) @ b.T
    sdd = -(sin * omega ** 2) @ a.T - (cos * omega ** 2) @ b.T
    w, wd, wdd = (value[:, None] for value in window(t, duration, fade))
    return np.stack([s * w, sd * w + s * wd, sdd * w + 2 * sd * wd + s * wdd])


def trajectory_table(model: Model, coefficients, t, duration, fade, base_frequency):
    """Return the setpoint table (solve's input columns) of the coefficients at times t."""
    value, rate, accel = coordinates(coefficients, t, duration, fade, base_frequency)
    table = np.zeros((len(t), len(INPUT_COLUMNS)))
    table[:, 0] = t
    for i in range(len(t)):
        state = state_from_rpy(value[i, :3] + model.home_position, rate[i, :3], accel[i, :3],
                               value[i, 3:], rate[i, 3:], accel[i, 3:])
        table[i, 1:4] = state.position
        table[i, 4:8] = matrix_to_quaternion(state.rotation)
        table[i, 8:14] = state.twist
        table[i, 14:20] = state.accel
    return table


def setpoints(table):
    """Return solve_batch's (positions, quaternions, twists, accels, wrenches) of a table."""
    return (table[:, 1:4], table[:, 4:8], table[:, 8:14], table[:, 14:20], table[:, 20:26])


# ----- the measures -----------------------------------------------------------------------
def condition_number(model: Model, table, params=('payload',),
                     dynamics: InverseDynamics | None = None) -> float:
    """Return the condition number of the regressor's base columns (unit norm) of a table."""
    dynamics = dynamics or InverseDynamics(model)
    regressor = dynamics.regressor(setpoints(np.asarray(table, dtype=float)), tuple(params))
    return base_parameters(regressor.matrix, regressor.names).condition_number


def paper_spiral_table(model: Model, rate: float = 100.0):
    """Return the paper's spiral (spec §6, no load) at ``rate`` as a setpoint table."""
    t = np.arange(0.0, 3.0 + 0.5 / rate, 1.0 / rate)
    table = np.zeros((len(t), len(INPUT_COLUMNS)))
    table[:, 0] = t
    for i, time_ in enumerate(t):
        state = paper_state(float(time_), model.home_height)
        table[i, 1:4], table[i, 4:8] = state.position, matrix_to_quaternion(state.rotation)
        table[i, 8:14], table[i, 14:20] = state.twist, state.accel
    return table


def peaks(dynamics: InverseDynamics, table) -> dict:
    """Return the extremes of a table's inverse dynamics; SetpointError if one fails."""
    result = dynamics.solve_batch(*setpoints(table))
    q4, qd4, qdd4 = result.q[:, :, 3], result.qd[:, :, 3], result.qdd[:, :, 3]
    return {'q4_min': float(q4.min()), 'q4_max': float(q4.max()),
            'leg_speed': float(np.abs(qd4).max()), 'leg_acceleration': float(np.abs(qdd4).max()),
            'force': float(np.abs(result.actuator_forces).max())}


def violation(dynamics: InverseDynamics, table, limits: Limits) -> float:
    """Return how far a table is beyond its limits (0: inside all; inf: the IK fails)."""
    try:
        found = peaks(dynamics, table)
    except SetpointError:
        return math.inf
    low, high = limits.stroke
    half = 0.5 * (high - low)
    return max(0.0, (low - found['q4_min']) / half, (found['q4_max'] - high) / half,
               found['leg_speed'] / limits.max_leg_speed - 1,
               found['leg_acceleration'] / limits.max_leg_acceleration - 1,
               found['force'] / limits.max_force - 1)


# ----- the optimisation -------------------------------------------------------------------
class _OutOfTime(Exception):
    pass


def excitation(model: Model, duration: float, params=('payload',), rate: float = 1000.0, *,
               seed: int = 0, harmonics: int = DEFAULT_HARMONICS,
               base_frequency: float = DEFAULT_BASE_FREQUENCY, fade: float | None = None,
               max_leg_speed: float = DEFAULT_MAX_LEG_SPEED,
               max_leg_acceleration: float = DEFAULT_MAX_LEG_ACCELERATION,
               max_force: float | None = None, stroke_margin: float = DEFAULT_STROKE_MARGIN,
               time_budget: float = DEFAULT_TIME_BUDGET) -> np.ndarray:
    """Return an optimised excitation's setpoint table (``design``'s table)."""
    return design(model, duration, params, rate, seed=seed, harmonics=harmonics,
                  base_frequency=base_frequency, fade=fade, max_leg_speed=max_leg_speed,
                  max_leg_acceleration=max_leg_acceleration, max_force=max_force,
                  stroke_margin=stroke_margin, time_budget=time_budget).table


def design(model: Model, duration: float, params=('payload',), rate: float = 1000.0, *,
           seed: int = 0, harmonics: int = DEFAULT_HARMONICS,
           base_frequency: float = DEFAULT_BASE_FREQUENCY, fade: float | None = None,
           max_leg_speed: float = DEFAULT_MAX_LEG_SPEED,
           max_leg_acceleration: float = DEFAULT_MAX_LEG_ACCELERATION,
           max_force: float | None = None, stroke_margin: float = DEFAULT_STROKE_MARGIN,
           time_budget: float = DEFAULT_TIME_BUDGET) -> Excitation:
    """Optimise an excitation (module docstring); ExcitationError on bad options."""
    from scipy.optimize import minimize
    fade = min(DEFAULT_FADE, duration / 5) if fade is None else fade
    _check_options(duration, rate, harmonics, base_frequency, fade, max_leg_speed,
                   max_leg_acceleration, max_force, stroke_margin, time_budget, model)
    low, high = model.stroke
    limits = Limits((low + stroke_margin, high - stroke_margin), max_leg_speed,
                    max_leg_acceleration,
                    model.max_actuator_force if max_force is None else max_force)
    dynamics = InverseDynamics(model)
    params = tuple(params)
    count = int(min(OPTIMISATION_SAMPLES, max(50, duration * OPTIMISATION_RATE)))
    coarse = np.linspace(0.0, duration, count)
    shape = (6, harmonics, 2)
    deadline = time.monotonic() + time_budget
    best = {'value': math.inf, 'x': None, 'evaluations': 0}

    def table_of(x, t):
        return trajectory_table(model, x.reshape(shape), t, duration, fade, base_frequency)

    def objective(x):
        if time.monotonic() > deadline and best['x'] is not None:
            raise _OutOfTime
        best['evaluations'] += 1
        table = table_of(np.clip(x, -1, 1), coarse)
        beyond = violation(dynamics, table, limits)
        if beyond > 0:
            return 1e3 + (1e3 if math.isinf(beyond) else 100 * beyond)
        value = math.log(condition_number(model, table, params, dynamics))
        if value < best['value']:
            best['value'], best['x'] = value, np.clip(x, -1, 1).copy()
        return value

    rng = np.random.default_rng(seed)
    starts = []
    for _ in range(DEFAULT_STARTS):
        direction = rng.uniform(-1, 1, int(np.prod(shape)))
        scale = _largest_scale(lambda s: violation(dynamics, table_of(s * direction, coarse),
                                                   limits))
        if scale > 0:
            starts.append(scale * direction)
            try:
                objective(scale * direction)
            except _OutOfTime:
                break
    if best['x'] is None:
        raise ExcitationError('no excitation keeps the limits (even small ones): widen the '
                              'stroke margin or the speed, acceleration and force limits')
    try:
        minimize(objective, best['x'], method='Nelder-Mead',
                 options={'maxfev': 100000, 'xatol': 1e-4, 'fatol': 1e-6, 'adaptive': True})
    except _OutOfTime:
        pass
    times = np.arange(int(round(duration * rate)) + 1) / rate     # k / rate: exact ends
    direction = best['x']
    scale = _largest_scale(lambda s: violation(dynamics, table_of(s * direction, times),
                                               limits), steps=8)
    if not scale > 0:
        raise ExcitationError('the optimised excitation breaks a limit between the samples '
                              'of the optimisation and cannot be shrunk into them')
    coefficients = (scale * direction).reshape(shape)
    table = table_of(coefficients.ravel(), times)
    table[0, 8:20] = table[-1, 8:20] = 0.0          # at rest: exactly (round-off of w)
    return Excitation(table, coefficients, condition_number(model, table, params, dynamics),
                      best['evaluations'], peaks(dynamics, table))


def _largest_scale(beyond, steps: int = 6) -> float:
    """Return the largest s in (0, 1] with beyond(s) == 0, by bisection (0: none found)."""
    if beyond(1.0) == 0:
        return 1.0
    inside, outside = 0.0, 1.0
    for _ in range(steps):
        middle = 0.5 * (inside + outside)
        if beyond(middle) == 0:
            inside = middle
        else:
            outside = middle
    return inside


def _check_options(duration, rate, harmonics, base_frequency, fade, max_leg_speed,
                   max_leg_acceleration, max_force, stroke_margin, time_budget, model):
    problems = []
    for name, value in (('duration', duration), ('rate', rate),
                        ('base frequency', base_frequency), ('fade', fade),
                        ('max leg speed', max_leg_speed),
                        ('max leg acceleration', max_leg_acceleration),
                        ('time budget', time_budget)):
        if not (math.isfinite(value) and value > 0):
            problems.append(f'{name} must be a positive number, got {value!r}')
    if max_force is not None and not (math.isfinite(max_force) and max_force > 0):
        problems.append(f'max force must be a positive number, got {max_force!r}')
    if not (isinstance(harmonics, int) and harmonics >= 1):
        problems.append(f'harmonics must be a whole number ≥ 1, got {harmonics!r}')
    low, high = model.stroke
    if not (0 <= stroke_margin < 0.5 * (high - low)):
        problems.append(f'stroke margin must be in [0, {0.5 * (high - low):g}) m, got '
                        f'{stroke_margin!r}')
    if not problems and 2 * fade > duration:
        problems.append(f'fade {fade:g} s twice is longer than the duration {duration:g} s')
    if not problems and duration * rate < 2:
        problems.append('duration × rate gives fewer than 2 samples')
    if problems:
        raise ExcitationError('; '.join(problems))
