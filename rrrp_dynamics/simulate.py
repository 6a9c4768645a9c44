"""
The feedforward in a loop, offline: controllers of the legs driving the MuJoCo twin.

``run_simulation`` tracks a trajectory (the paper's, evaluated at every control tick, or a
setpoint CSV stepping by exactly one control period) with each controller asked for:

- ``pd``: leg-space PD on q4 about the leg IK of the setpoint (q4 and q̇4 of
  ``InverseDynamics.solve``), gains from a bandwidth ω = 2π·f and the leg's reflected mass
  m_r (``leg_gains``): k_p = m_r·ω², k_d = 2ζ·m_r·ω, ζ = 1 (``leg_control``: the one
  law, which the ROS loop's controller node runs too);
- ``pd+ff``: that PD plus the actuator forces of ``InverseDynamics.solve`` on the setpoint
  (``delay`` control periods late when asked: the feedforward only);
- ``ff``: the feedforward alone (it drifts: nothing corrects the twin's small errors).

The twin starts on the trajectory (assembled at the first setpoint's pose and twist, every
leg joint from the IK and its rates), or at rest at the first pose (``start='rest'``).  The
command computed at t_k from the encoders (q4, q̇4 of the twin's sensors) is held over
[t_k, t_(k+1)) while the twin steps at its dt; the setpoint's wrench (condition 3's load)
is applied to the platform.  Errors are sampled at every t_k: the platform's position
error (mm), its orientation error (the angle of R_ref^T·R, mrad) and the legs' q4 error
(µm).  ``--speed S`` maps the trajectory's t → t/S (twist × S, acceleration × S²).

Tool (no ROS): imports ``plant``, ``describe``, ``dynamics``, ``csv_io``, ``errors``,
``leg_control``, ``model``, ``rotation``, ``trajectory``; mujoco (``plant``) and
matplotlib (the plot).
"""
from __future__ import annotations

from dataclasses import dataclass
import math
import time

import numpy as np

from .csv_io import read_setpoint_table
from .dynamics import InverseDynamics
from .errors import InputError, KinematicsError, SolverError
from .leg_control import (BANDWIDTH, ControlError, DAMPING_RATIO,  # noqa: F401 (re-exported)
                          leg_command, leg_gains, reflected_mass)
from .model import Model
from .plant import Plant, PlantError
from .rotation import quaternion_to_matrix
from .trajectory import paper_condition

CONTROLLERS = ('pd', 'pd+ff', 'ff')
DEFAULT_CONTROLLERS = ('pd', 'pd+ff')
PAPER_DURATION = 3.0      # s, the paper's trajectory (spec §6)
SUMMARY_KEYS = ('rms_position_mm', 'max_position_mm', 'rms_orientation_mrad',
                'max_orientation_mrad', 'rms_leg_um')


class SimulationError(Exception):
    """A simulation that cannot run as asked: the message says why (and the time)."""


@dataclass
class Setpoints:
    """The control ticks' setpoints, all in B: t (N,), pose, twist, accel, wrench (on P)."""

    t: np.ndarray
    position: np.ndarray     # (N, 3)
    rotation: np.ndarray     # (N, 3, 3)
    twist: np.ndarray        # (N, 6)
    accel: np.ndarray        # (N, 6)
    wrench: np.ndarray       # (N, 6): on the platform, force at O_P, moment about O_P
    gravity: np.ndarray      # (3,)


def paper_setpoints(condition: int, rate: float, speed: float = 1.0,
                    home_height: float = 0.295, gravity=(0.0, 0.0, -9.8)) -> Setpoints:
    """Return the paper's condition at every tick of ``rate`` Hz, ``speed`` times as fast."""
    _check_rate_speed(rate, speed)
    count = int(math.floor(PAPER_DURATION / speed * rate + 1e-9)) + 1
    ticks = np.arange(count) / rate
    rows = list(paper_condition(condition, ticks * speed, home_height, gravity))
    return _scaled(ticks, [r[1] for r in rows], np.array([r[3] for r in rows]), speed,
                   rows[0][2])


def csv_setpoints(path, rate: float, speed: float = 1.0, gravity=(0.0, 0.0, -9.8)
                  ) -> Setpoints:
    """Return the setpoints of a CSV (``solve``'s input columns) stepping by 1/``rate``."""
    _check_rate_speed(rate, speed)
    table, lines = read_setpoint_table(path)
    if len(table) < 2:
        raise SimulationError(f'{path}: needs at least two setpoints, got {len(table)}')
    steps = np.diff(table[:, 0])
    bad = np.flatnonzero(np.abs(steps - 1.0 / rate) > 1e-9 * max(1.0, table[-1, 0]))
    if bad.size:
        k = int(bad[0])
        raise SimulationError(
            f'{path}:{lines[k + 1]}: t steps by {float(steps[k])!r} s from the row before; the '
            f'control rate {rate:g} Hz needs every step to be {1.0 / rate!r} s')
    rotations = np.array([quaternion_to_matrix(q) for q in table[:, 4:8]])
    states = [_State(table[k, 1:4], rotations[k], table[k, 8:14], table[k, 14:20])
              for k in range(len(table))]
    return _scaled((table[:, 0] - table[0, 0]) / speed, states, table[:, 20:26], speed,
                   np.asarray(gravity, float))


def trajectory_setpoints(model: Model, trajectory='paper', condition: int = 3,
                         rate: float = 1000.0, speed: float = 1.0, duration: float = 0.0
                         ) -> Setpoints:
    """
    Return the setpoints of ``simulate`` and of the ROS loop's player.

    The paper's condition or a CSV (``trajectory``), the first ``duration`` s of it (0: all),
    with the model's gravity.
    """
    if trajectory == 'paper':
        if condition not in (1, 2, 3):
            raise SimulationError(f'condition must be 1, 2 or 3, got {condition!r}')
        setpoints = paper_setpoints(condition, rate, speed, model.home_height, model.gravity)
    else:
        setpoints = csv_setpoints(trajectory, rate, speed, model.gravity)
    if not (math.isfinite(duration) and duration >= 0):
        raise SimulationError(f'--duration must be a number of seconds ≥ 0, got {duration!r}')
    if duration > 0:
        count = int(math.floor(duration * rate + 1e-9)) + 1
        setpoints = first_ticks(setpoints, min(count, len(setpoints.t)))
    return setpoints


def first_ticks(setpoints: Setpoints, count: int) -> Setpoints:
    """Return the first ``count`` (≥ 2) ticks of ``setpoints`` (a shorter run)."""
    if count < 2:
        raise SimulationError(f'a run needs at least two ticks, got {count}')
    return Setpoints(setpoints.t[:count], setpoints.position[:count],
                     setpoints.rotation[:count], setpoints.twist[:count],
                     setpoints.accel[:count], setpoints.wrench[:count], setpoints.gravity)


@dataclass
class _State:
    position: np.ndarray
    rotation: np.ndarray
    twist: np.ndarray
    accel: np.ndarray


def _scaled(ticks, states, wrench, speed, gravity) -> Setpoints:
    return Setpoints(np.asarray(ticks, float), np.array([s.position for s in states]),
                     np.array([s.rotation for s in states]),
                     np.array([s.twist for s in states]) * speed,
                     np.array([s.accel for s in states]) * speed ** 2,
                     np.asarray(wrench, float), np.asarray(gravity, float))


def _check_rate_speed(rate, speed):
    if not (math.isfinite(rate) and rate > 0):
        raise SimulationError(f'--rate must be a positive number of Hz, got {rate!r}')
    if not (math.isfinite(speed) and speed > 0):
        raise SimulationError(f'--speed must be a positive number, got {speed!r}')


@dataclass
class Reference:
    """The legs' setpoints (leg IK of every tick) and the feedforward forces."""

    q: np.ndarray         # (N, 6, 6)
    qd: np.ndarray        # (N, 6, 6)
    forces: np.ndarray    # (N, 6)


def reference(dynamics: InverseDynamics, setpoints: Setpoints) -> Reference:
    """Solve every tick's setpoint; a bad one raises SimulationError naming its time."""
    try:
        batch = dynamics.solve_batch(setpoints.position, setpoints.rotation, setpoints.twist,
                                     setpoints.accel, setpoints.wrench, setpoints.gravity)
    except (InputError, KinematicsError, SolverError) as err:
        row = getattr(err, 'row', None)
        when = f' at t = {setpoints.t[row]:.6g} s' if row is not None else ''
        raise SimulationError(f'the trajectory cannot be followed{when}: {err}') from None
    return Reference(batch.q, batch.qd, batch.actuator_forces)


def assemble_at(plant: Plant, dynamics: InverseDynamics, position, rotation, twist=None
                ) -> float:
    """
    Assemble the twin at a pose and twist: every leg joint from the IK, and its rates.

    Return the welds' violation (m); a pose the machine cannot take is a SimulationError.
    """
    twist = np.zeros(6) if twist is None else np.asarray(twist, float)
    try:
        motion = dynamics.solve(position, rotation, twist, np.zeros(6)).motion
    except (InputError, KinematicsError, SolverError) as err:
        raise SimulationError(f'the twin cannot be assembled there: {err}') from None
    return plant.assemble(motion.q, motion.qd, position, rotation, twist)


@dataclass
class Run:
    """One controller's run: the errors at every tick, the commands, the wall time."""

    controller: str
    position_error: np.ndarray      # (N, 3) m
    orientation_error: np.ndarray   # (N,) rad
    leg_error: np.ndarray           # (N, 6) m
    forces: np.ndarray              # (N, 6) N, the commands
    wall_time: float                # s, stepping and control (not the picture)

    def summary(self) -> dict:
        position = np.linalg.norm(self.position_error, axis=1)
        return {'rms_position_mm': 1e3 * _rms(position),
                'max_position_mm': 1e3 * float(position.max()),
                'rms_orientation_mrad': 1e3 * _rms(self.orientation_error),
                'max_orientation_mrad': 1e3 * float(self.orientation_error.max()),
                'rms_leg_um': 1e6 * _rms(self.leg_error)}


def _rms(values) -> float:
    return float(np.sqrt(np.mean(np.square(values))))


def run_controller(plant: Plant, setpoints: Setpoints, ref: Reference, controller: str,
                   gains: tuple[float, float], delay: int = 0, start: str = 'trajectory',
                   picture=None) -> Run:
    """Track the setpoints with one controller (module docstring); ``picture``: a PNG path."""
    if controller not in CONTROLLERS:
        raise SimulationError(f'unknown controller {controller!r} (one of '
                              f'{", ".join(CONTROLLERS)})')
    if not (isinstance(delay, int) and delay >= 0):
        raise SimulationError(f'--delay must be a whole number of control periods ≥ 0, '
                              f'got {delay!r}')
    count = len(setpoints.t)
    period = float(setpoints.t[1] - setpoints.t[0])
    steps = int(round(period / plant.dt))
    if steps < 1 or abs(steps * plant.dt - period) > 1e-9 * period:
        raise SimulationError(f'the control period {period!r} s is not a whole number of the '
                              f"twin's steps of {plant.dt!r} s")
    feedback, feedforward = controller.startswith('pd'), controller.endswith('ff')
    plant.reset()
    qd0 = ref.qd[0] if start == 'trajectory' else np.zeros_like(ref.qd[0])
    twist0 = setpoints.twist[0] if start == 'trajectory' else np.zeros(6)
    plant.assemble(ref.q[0], qd0, setpoints.position[0], setpoints.rotation[0], twist0)
    position_error, orientation_error = np.empty((count, 3)), np.empty(count)
    leg_error, commands = np.empty((count, 6)), np.empty((count, 6))
    began = time.perf_counter()
    for k in range(count):
        q4, q4_rate = plant.leg_positions(), plant.leg_rates()
        position, rotation = plant.pose()
        position_error[k] = position - setpoints.position[k]
        orientation_error[k] = rotation_angle(setpoints.rotation[k].T @ rotation)
        leg_error[k] = q4 - ref.q[k, :, 3]
        force = leg_command(gains, ref.q[k, :, 3], ref.qd[k, :, 3], q4, q4_rate,
                            ref.forces[max(k - delay, 0)] if feedforward else None, feedback)
        commands[k] = force
        if picture is not None and k == count // 2:
            rendering = time.perf_counter()
            _picture(plant, picture)
            began += time.perf_counter() - rendering           # not part of the loop's time
        if k + 1 < count:
            plant.apply(force, setpoints.wrench[k])
            try:
                plant.step(steps)
            except PlantError as err:
                raise SimulationError(f'{controller}: {err}') from None
    return Run(controller, position_error, orientation_error, leg_error, commands,
               time.perf_counter() - began)


def rotation_angle(rotation) -> float:
    """Return the angle of a rotation matrix (rad), accurate for small angles too."""
    skew = np.array([rotation[2, 1] - rotation[1, 2], rotation[0, 2] - rotation[2, 0],
                     rotation[1, 0] - rotation[0, 1]])
    return math.atan2(0.5 * np.linalg.norm(skew), 0.5 * (np.trace(rotation) - 1.0))


def _picture(plant, path):
    try:
        plant.render(path)
    except PlantError as err:
        print(f'rrrp-dynamics: warning: picture skipped: {err}')


def run_simulation(model: Model, setpoints: Setpoints, controllers=DEFAULT_CONTROLLERS, *,
                   delay: int = 0, start: str = 'trajectory', bandwidth: float = BANDWIDTH,
                   dt: float | None = None, integrator: str | None = None, picture=None,
                   formulation: str = 'exact') -> list[Run]:
    """Run every controller on the twin of ``model`` (module docstring); return the runs."""
    if start not in ('trajectory', 'rest'):
        raise SimulationError(f"--start must be 'trajectory' or 'rest', got {start!r}")
    try:
        gains = leg_gains(model, bandwidth)
    except ControlError as err:
        raise SimulationError(str(err)) from None
    dynamics = InverseDynamics(model, formulation=formulation, gravity=setpoints.gravity)
    ref = reference(dynamics, setpoints)
    options = {key: value for key, value in (('dt', dt), ('integrator', integrator))
               if value is not None}
    try:
        plant = Plant(model, gravity=setpoints.gravity, **options)
    except PlantError as err:
        raise SimulationError(str(err)) from None
    runs = []
    for index, controller in enumerate(controllers):
        wanted = picture if index == len(controllers) - 1 else None
        runs.append(run_controller(plant, setpoints, ref, controller, gains, delay, start,
                                   wanted))
    return runs


# ----- the results -------------------------------------------------------------------------
def summaries(runs) -> dict:
    """Return {controller: {rms_position_mm, …}} (SUMMARY_KEYS) of the runs."""
    return {run.controller: run.summary() for run in runs}


def report_lines(runs, setpoints: Setpoints) -> list[str]:
    """Return the error table and the speed against real time, one line each."""
    duration = float(setpoints.t[-1] - setpoints.t[0])
    lines = [f'{"controller":<10} {"rms pos mm":>11} {"max pos mm":>11} {"rms ori mrad":>13} '
             f'{"max ori mrad":>13} {"rms leg um":>11}']
    for run in runs:
        s = run.summary()
        lines.append(f'{run.controller:<10} {s["rms_position_mm"]:>11.4g} '
                     f'{s["max_position_mm"]:>11.4g} {s["rms_orientation_mrad"]:>13.4g} '
                     f'{s["max_orientation_mrad"]:>13.4g} {s["rms_leg_um"]:>11.4g}')
    by_name = {run.controller: run.summary()['rms_position_mm'] for run in runs}
    if 'pd' in by_name and 'pd+ff' in by_name and by_name['pd+ff'] > 0:
        lines.append(f'pd+ff has {by_name["pd+ff"] / by_name["pd"]:.3g} of the RMS position '
                     f'error of pd ({by_name["pd"] / by_name["pd+ff"]:.3g}× smaller)')
    for run in runs:
        lines.append(f'{run.controller}: {duration:.4g} s simulated in {run.wall_time:.3g} s: '
                     f'{duration / run.wall_time:.3g}× real time')
    return lines


def write_csv(path, runs, setpoints: Setpoints):
    """Write t, the setpoint's position, then per controller its errors and commands."""
    columns = ['t', 'px', 'py', 'pz']
    values = [setpoints.t[:, None], setpoints.position]
    for run in runs:
        c = run.controller
        columns += [f'{c}_ex_mm', f'{c}_ey_mm', f'{c}_ez_mm', f'{c}_orientation_mrad',
                    *(f'{c}_leg{j}_um' for j in range(1, 7)),
                    *(f'{c}_f{j}' for j in range(1, 7))]
        values += [1e3 * run.position_error, 1e3 * run.orientation_error[:, None],
                   1e6 * run.leg_error, run.forces]
    np.savetxt(path, np.hstack(values), delimiter=',', header=','.join(columns), comments='',
               fmt='%.12g')


def plot_errors(path, runs, setpoints: Setpoints, title: str = ''):
    """Plot the platform's position and orientation errors of every run against time."""
    import matplotlib
    matplotlib.use('Agg')
    from matplotlib import pyplot

    figure, (top, bottom) = pyplot.subplots(2, 1, sharex=True, figsize=(8, 6))
    for run in runs:
        top.semilogy(setpoints.t[1:], 1e3 * np.linalg.norm(run.position_error[1:], axis=1),
                     label=run.controller)
        bottom.semilogy(setpoints.t[1:], 1e3 * run.orientation_error[1:], label=run.controller)
    top.set_ylabel('position error (mm)')
    bottom.set_ylabel('orientation error (mrad)')
    bottom.set_xlabel('t (s)')
    top.set_title(title or 'tracking errors of the twin')
    for axes in (top, bottom):
        axes.grid(True, which='both', alpha=0.3)
        axes.legend()
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    pyplot.close(figure)
