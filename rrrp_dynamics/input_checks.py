"""
Checks of InverseDynamics' arguments: shapes and numbers, with a clear InputError.

``vector`` and ``floats`` convert a setpoint's vectors (one, or N of them), naming the
argument that is wrong; ``put_orientation`` copies a quaternion or a rotation matrix into
the input vector (system_layout.INPUT); ``motor_torque_bound`` checks max_motor_torque.

Core (no ROS): imports ``errors``, ``system_layout``; numpy.
"""
from __future__ import annotations

import math

import numpy as np

from .errors import InputError
from .system_layout import INPUT

_QUATERNION, _ORIENTATION = INPUT['quaternion'], INPUT['orientation']
#: Orientation kinds of the kernels: a quaternion, a rotation matrix.
QUATERNION_KIND, MATRIX_KIND = 0, 1


def motor_torque_bound(model, bound):
    """max_motor_torque: None or 0 = no bound; a bound needs a drive in the model."""
    if bound is None or bound == 0:
        return None
    if not (bound > 0 and math.isfinite(bound)):
        raise ValueError(f'max_motor_torque must be finite and ≥ 0, got {bound!r}')
    if model.drive is None:
        raise ValueError(f'max_motor_torque {bound:g} N·m needs a drive: the model '
                         f'{model.source} has no actuator.drive section')
    return float(bound)


def put_orientation(inputs, orientation):
    """Copy a quaternion (kind 0) or a rotation matrix (kind 1) into the inputs."""
    arr = floats(orientation, 'orientation')
    if arr.shape == (4,):
        inputs[_QUATERNION] = arr
        return QUATERNION_KIND
    if arr.shape == (3, 3):
        inputs[_ORIENTATION] = arr.ravel()
        return MATRIX_KIND
    raise InputError(f'orientation must be quaternions (4,) or rotation matrices (3, 3), '
                     f'got shape {arr.shape}')


def put_orientations(inputs, orientations):
    """Copy N quaternions or N rotation matrices into the rows of inputs; return the kind."""
    count = inputs.shape[0]
    orientations = floats(orientations, 'orientation')
    if orientations.shape == (count, 4):
        inputs[:, _QUATERNION] = orientations
        return QUATERNION_KIND
    if orientations.shape == (count, 3, 3):
        inputs[:, _ORIENTATION] = orientations.reshape(count, 9)
        return MATRIX_KIND
    raise InputError(f'orientation must be quaternions {(count, 4)} or rotation '
                     f'matrices {(count, 3, 3)}, got shape {orientations.shape}')


def orientation_of(inputs, kind):
    """Return the quaternion or the rotation matrix of one row of inputs."""
    return inputs[_QUATERNION] if kind == QUATERNION_KIND else inputs[_ORIENTATION].reshape(3, 3)


def vector(value, size, name, batch=None):
    """Return a float array of shape (size,), or (N, size) with batch=N (True: any N)."""
    if (batch is None and type(value) is np.ndarray and value.dtype == np.float64
            and value.shape == (size,)):
        return value                   # the usual case of a stream, without a conversion
    arr = floats(value, name)
    if batch is None:
        expected_ok = arr.shape == (size,)
        expected = f'{size} components'
    else:
        expected_ok = (arr.ndim == 2 and arr.shape[1] == size
                       and (batch is True or arr.shape[0] == batch))
        expected = f'shape (N, {size})' if batch is True else f'shape ({batch}, {size})'
    if not expected_ok:
        raise InputError(f'{name} must have {expected}, got shape {arr.shape}')
    return arr


def floats(value, name):
    """Return value as a float array, or raise an InputError naming it."""
    try:
        return np.asarray(value, dtype=float)
    except (TypeError, ValueError) as err:
        raise InputError(f'{name} must be real numbers ({err})') from None
