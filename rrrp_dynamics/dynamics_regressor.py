"""
The dynamics regressor of a table of setpoints: forces (or motor currents) = Y·π + f_0.

``InverseDynamics.regressor`` calls ``regressor`` here.  The compiled kernel
(``regressor.regressor_rows``) fills the columns of the bodies (``payload``, ``links``) and
f_0 of the unchosen bodies and the applied wrench, in threads over contiguous parts of the
table (each part a stream of its own, as ``solve_batch``); this module adds the columns
that need no Newton–Euler system:

- ``friction``: leg j's actuator force has F_v·q̇4 + F_c·tanh(q̇4/v_c) (v_c the model's), so
  its rows get q̇4_j and tanh(q̇4_j/v_c_j) in leg j's two columns; unfitted, the model's
  friction is part of f_0;
- ``drive``: the motor current i_m = (τ_f + J_m·α_m + b_m·ω_m + τ_c·tanh(ω_m/ω_c))/K_t
  (``drive``) with τ_f = f/(k·η) where the motor drives the load (f·q̇4 ≥ 0) and f·η/k where
  the load back-drives the screw.  That is linear in the other parameters only once the
  direction of the power flow is fixed: it is taken from the forces given (``forces``, e.g.
  the measured ones) or else from the model's predicted forces (Y·π_model + f_0); each row is
  then scaled by its 1/(k·η·K_t) or η/(k·K_t), and the drive's three columns are
  α_m/K_t, ω_m/K_t and tanh(ω_m/ω_c)/K_t.  η, the lead and K_t are the model's, unfitted.

Core (no ROS): imports ``regressor``, ``inertial_parameters``, ``input_checks``,
``kernel_state``, ``kinematics``, ``model``, ``newton_euler``, ``system_layout``; numpy.
"""
from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from . import newton_euler as ne
from . import regressor as kernels
from .batch_threads import in_parts
from .errors import InputError, SetpointError
from .inertial_parameters import parameter_names, parameter_sets, parameter_vector, set_names
from .input_checks import put_orientations, QUATERNION_KIND, vector
from .kernel_state import fields
from .kinematics import INFO_SIZE
from .model import leg_friction, N_LEGS
from .system_layout import INPUT, INPUT_SIZE, out_size

_SETS_OF_BODIES = ('payload', 'links')


@dataclass(frozen=True)
class Regressor:
    """
    The regressor of N setpoints: measured = matrix·π + offset, row 6·i + j (setpoint i, leg j).

    matrix: Y (6N, p); offset: f_0 (6N,); names: π's (p,) (inertial_parameters); measured:
    'force' (N, the actuator forces f_4jz) or 'current' (A, the motor currents: with the
    ``drive`` set); params: the sets; driving: with ``drive`` (6N,) True where the motor was
    taken to drive the load (the power-flow direction of the linearisation), else None.
    """

    matrix: np.ndarray
    offset: np.ndarray
    names: tuple
    measured: str
    params: tuple
    driving: np.ndarray | None = None

    def predict(self, values) -> np.ndarray:
        """Return Y·π + f_0 (6N,) for the parameter values π (p,)."""
        values = np.asarray(values, dtype=float)
        if values.shape != (len(self.names),):
            raise ValueError(f'{len(self.names)} parameter values expected, got shape '
                             f'{values.shape}')
        return self.matrix @ values + self.offset


def input_table(setpoints) -> tuple[np.ndarray, int]:
    """
    Return (the kernels' input table, orientation kind) of ``regressor``'s setpoints.

    Either an (N, INPUT_SIZE) table of system_layout's INPUT_FIELDS with the orientation as
    a quaternion (x, y, z, w) in the first four of its field, or the arguments of
    ``solve_batch``: (positions, orientations, twists, accels[, wrenches[, gravity]]), whose
    gravity (3,) defaults to the model's (``gravity``, filled in by the caller).
    """
    if isinstance(setpoints, np.ndarray):
        if setpoints.ndim != 2 or setpoints.shape[1] != INPUT_SIZE or not len(setpoints):
            raise InputError(f'setpoints must be an (N, {INPUT_SIZE}) input table with N ≥ 1, '
                             f'or the arguments of solve_batch; got shape {setpoints.shape}')
        return np.ascontiguousarray(setpoints, dtype=float), QUATERNION_KIND
    if not isinstance(setpoints, (tuple, list)) or len(setpoints) != 6:
        raise InputError('setpoints must be an input table or (positions, orientations, '
                         'twists, accels, wrenches, gravity) as solve_batch takes them')
    positions, orientations, twists, accels, wrenches, gravity = setpoints
    positions = vector(positions, 3, 'position', batch=True)
    count = positions.shape[0]
    if not count:
        raise InputError('setpoints: no setpoint (N = 0)')
    inputs = np.zeros((count, INPUT_SIZE))
    inputs[:, INPUT['position']] = positions
    inputs[:, INPUT['twist']] = vector(twists, 6, 'twist', count)
    inputs[:, INPUT['acceleration']] = vector(accels, 6, 'acceleration', count)
    if wrenches is not None:
        inputs[:, INPUT['wrench']] = vector(wrenches, 6, 'wrench', count)
    inputs[:, INPUT['gravity']] = vector(gravity, 3, 'gravity')
    return inputs, put_orientations(inputs, orientations)


def regressor(model, model_arrays, new_stream, raise_error, setpoints, params, gravity, *,
              forces=None, threads=None) -> Regressor:
    """
    Return the Regressor of the setpoints for the parameter sets ``params``.

    model, model_arrays: InverseDynamics' model and its kernel arrays; new_stream(q_warm,
    inverse_warm): a new stream's state; raise_error(status, info, inputs): its typed errors
    (the error's ``row`` is the setpoint's index); gravity: the default gravity of solve_batch
    arguments; forces (N, 6): the forces that fix the drive's power-flow direction (default:
    the model's prediction); threads (default NUMBA_NUM_THREADS).
    """
    kinds = parameter_sets(params)
    names = parameter_names(kinds)
    if isinstance(setpoints, (tuple, list)) and 4 <= len(setpoints) <= 6:
        setpoints = list(setpoints) + [None] * (6 - len(setpoints))
        setpoints[5] = gravity if setpoints[5] is None else setpoints[5]
    inputs, kind = input_table(setpoints)
    count = len(inputs)
    if 'drive' in kinds:
        _drive_with_currents(model)
    start, at = {}, 0                                       # each set's first column
    for name in kinds:
        start[name], at = at, at + len(set_names(name))
    matrix = np.zeros((N_LEGS * count, len(names)))
    offset, actuator = np.empty((count, N_LEGS)), np.empty((count, kernels.ACTUATOR_ROWS,
                                                            N_LEGS))
    rest = model_arrays                                     # the unchosen bodies' model
    if 'links' in kinds:
        rest = rest._replace(mass=np.zeros_like(rest.mass), inertia=np.zeros_like(rest.inertia))
    if 'payload' in kinds:
        rest = rest._replace(platform_mass=0.0,
                             platform_inertia=np.zeros_like(rest.platform_inertia))
    _run(rest, new_stream, raise_error, inputs, kind, matrix, offset, actuator,
         start.get('payload', kernels.NO_COLUMNS), start.get('links', kernels.NO_COLUMNS),
         model, threads)
    qd4 = actuator[:, kernels.ACTUATOR_QD]
    if 'friction' in kinds:
        rows = np.arange(N_LEGS * count)
        legs = rows % N_LEGS
        matrix[rows, start['friction'] + legs] = qd4.ravel()
        matrix[rows, start['friction'] + N_LEGS + legs] = np.tanh(
            qd4 / model.leg_coulomb_velocity).ravel()
    else:
        offset += leg_friction(model, qd4)
    offset = offset.ravel()
    if 'drive' not in kinds:
        return Regressor(matrix, offset, names, 'force', kinds)
    return _currents(model, kinds, names, matrix, offset, actuator, start['drive'], forces,
                     count)


def _run(rest, new_stream, raise_error, inputs, kind, matrix, offset, actuator,
         payload_column, links_column, model, threads):
    """Run the kernel over contiguous parts of the table in threads; raise the first error."""
    kernel = kernels.regressor_rows.compiled()
    rest_fields, size = fields(rest), out_size(bool(rest.exact))

    def run(first, stop):          # (status, first row not done, info)
        stream = new_stream(model.q_home.astype(float), np.empty((N_LEGS, 6, 6)))
        stats, info = np.zeros(1), np.zeros(INFO_SIZE)
        status = kernel(inputs, kind, rest_fields, fields(stream), first, stop, payload_column,
                        links_column, matrix, offset, actuator, np.empty(size), stats, info)
        return status, first + int(stats[0]), info

    outcomes = in_parts(len(inputs), numba.config.NUMBA_NUM_THREADS if threads is None
                        else threads, run)
    for status, bad, info in outcomes:
        if status != ne.OK:
            try:
                raise_error(int(status), info, inputs[bad])
            except SetpointError as err:
                err.row = bad
                raise


def _drive_with_currents(model):
    if model.drive is None:
        raise ValueError(f'the parameter set drive needs a drive: the model {model.source} '
                         'has no actuator.drive section')
    if model.drive.torque_constant is None:
        raise ValueError('the parameter set drive fits motor currents: the drive of the model '
                         f'{model.source} has no torque_constant')


def _currents(model, kinds, names, matrix, offset, actuator, drive_column, forces, count):
    """Turn the force regressor into the motor currents' (module docstring)."""
    drive = model.drive
    k, eta, kt = drive.ratio, drive.efficiency, drive.torque_constant
    force_kinds = tuple(name for name in kinds if name != 'drive')
    force_columns = [names.index(name) for name in parameter_names(force_kinds)] \
        if force_kinds else []
    if forces is None:
        predicted = offset.copy()
        if force_kinds:
            predicted += matrix[:, force_columns] @ parameter_vector(model, force_kinds)
    else:
        predicted = np.asarray(forces, dtype=float)
        if predicted.shape != (count, N_LEGS):
            raise InputError(f'forces must have shape ({count}, {N_LEGS}) (the setpoints, '
                             f'legs), got {predicted.shape}')
        predicted = predicted.ravel()
    qd4 = actuator[:, kernels.ACTUATOR_QD].ravel()
    qdd4 = actuator[:, kernels.ACTUATOR_QDD].ravel()
    driving = predicted * qd4 >= 0.0                  # drive.motor_outputs' own rule
    scale = np.where(driving, 1.0 / (k * eta), eta / k) / kt
    matrix *= scale[:, None]
    offset = offset * scale
    assert set_names('drive') == names[drive_column:drive_column + 3]
    matrix[:, drive_column] = k * qdd4 / kt
    matrix[:, drive_column + 1] = k * qd4 / kt
    matrix[:, drive_column + 2] = np.tanh(k * qd4 / drive.coulomb_velocity) / kt
    return Regressor(matrix, offset, names, 'current', kinds, driving)
