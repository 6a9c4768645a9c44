"""
Rotation helpers: skew, cross products, quaternions (x, y, z, w) and RPY.

RPY follows spec §1: R = Rz(yaw)·Ry(pitch)·Rx(roll), about the fixed axes of B (as ROS).
All functions broadcast over leading axes.

Core (no ROS): imports ``errors``, ``kernel_cache`` and ``kernel_state`` (and numpy,
numba: the quaternion formula is one compiled function, used by the kernels of the core and
by ``quaternion_to_matrix``).
"""
from numba import njit, types
import numpy as np

from .errors import InputError
from .kernel_cache import entry, INNER_OPTIONS
from .kernel_state import signature

#: Quaternions whose norm differs from 1 by more than this are refused (not normalised).
QUATERNION_NORM_TOLERANCE = 1e-6

_LEVI_CIVITA = np.zeros((3, 3, 3))
_LEVI_CIVITA[0, 1, 2] = _LEVI_CIVITA[1, 2, 0] = _LEVI_CIVITA[2, 0, 1] = 1.0
_LEVI_CIVITA[0, 2, 1] = _LEVI_CIVITA[2, 1, 0] = _LEVI_CIVITA[1, 0, 2] = -1.0
#: a @ _SKEW_OF is [a]× flattened: [a]×_ik = Σ_j ε_ijk a_j.
_SKEW_OF = np.ascontiguousarray(_LEVI_CIVITA.transpose(1, 0, 2).reshape(3, 9))


def cross(a, b):
    """
    Return a × b over the last axis, broadcasting.

    On the small arrays of one setpoint [a]×·b with [a]× = a·E (one matmul) is about 4×
    cheaper than np.cross; on batches the component formula is.
    """
    if a.size + b.size <= 256:
        return ((a @ _SKEW_OF).reshape(a.shape[:-1] + (3, 3)) @ b[..., None])[..., 0]
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = a1 * b2 - a2 * b1
    out[..., 1] = a2 * b0 - a0 * b2
    out[..., 2] = a0 * b1 - a1 * b0
    return out


def skew(v):
    """Return the matrix [v]× with [v]× w = v × w, over the last axis of v."""
    v = np.asarray(v, dtype=float)
    s = np.zeros(v.shape[:-1] + (3, 3))
    s[..., 0, 1], s[..., 0, 2] = -v[..., 2], v[..., 1]
    s[..., 1, 0], s[..., 1, 2] = v[..., 2], -v[..., 0]
    s[..., 2, 0], s[..., 2, 1] = -v[..., 1], v[..., 0]
    return s


def rot_x(angle):
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(angle):
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(angle):
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rpy_to_matrix(roll, pitch, yaw):
    """R = Rz(yaw)·Ry(pitch)·Rx(roll)."""
    return rot_z(yaw) @ rot_y(pitch) @ rot_x(roll)


def quaternion_to_matrix(quaternion, tolerance=QUATERNION_NORM_TOLERANCE):
    """
    Rotation matrix of a unit quaternion (x, y, z, w), or of each of (..., 4) of them.

    Refuses a non-unit one (never normalises silently).
    """
    q = np.asarray(quaternion, dtype=float)
    if q.shape[-1:] != (4,):
        raise InputError(f'quaternion must have 4 components (x, y, z, w), got {q.shape}')
    if not np.isfinite(q).all():
        raise InputError(f'quaternion has a non-finite value: {q.tolist()}', 'non_finite')
    norm = np.sqrt(np.einsum('...i,...i->...', q, q))
    if not np.abs(norm - 1.0).max() <= tolerance:
        worst = float(norm.flat[np.argmax(np.abs(norm - 1.0))])
        raise InputError(f'quaternion norm is {worst:.9g}, not 1 (tolerance {tolerance:g})',
                         'bad_quaternion')
    q = q / norm[..., None]
    rows = np.empty(q.shape[:-1] + (3, 3))
    unit_quaternions_to_matrices(np.ascontiguousarray(q.reshape(-1, 4)), rows.reshape(-1, 3, 3))
    return rows


@njit(**INNER_OPTIONS)                   # for the kernels only
def unit_quaternion_to_matrix(x, y, z, w, rotation):
    """Fill the 3×3 ``rotation`` with the matrix of the unit quaternion (x, y, z, w)."""
    rotation[0, 0] = 1 - 2 * (y * y + z * z)
    rotation[0, 1] = 2 * (x * y - z * w)
    rotation[0, 2] = 2 * (x * z + y * w)
    rotation[1, 0] = 2 * (x * y + z * w)
    rotation[1, 1] = 1 - 2 * (x * x + z * z)
    rotation[1, 2] = 2 * (y * z - x * w)
    rotation[2, 0] = 2 * (x * z - y * w)
    rotation[2, 1] = 2 * (y * z + x * w)
    rotation[2, 2] = 1 - 2 * (x * x + y * y)


@entry(signature(types.void, np.empty((0, 0)), np.empty((0, 0, 0))), error_model='numpy')
def unit_quaternions_to_matrices(quaternions, rotations):
    """Fill rotations[k] with the matrix of the unit quaternion quaternions[k] (x, y, z, w)."""
    for k in range(quaternions.shape[0]):
        unit_quaternion_to_matrix(quaternions[k, 0], quaternions[k, 1], quaternions[k, 2],
                                  quaternions[k, 3], rotations[k])


def matrix_to_quaternion(rotation):
    """
    Return the unit quaternion (x, y, z, w), w ≥ 0, of a rotation matrix.

    Shepperd's method.
    """
    m = np.asarray(rotation, dtype=float)
    trace = m[0, 0] + m[1, 1] + m[2, 2]
    candidates = np.array([trace, m[0, 0], m[1, 1], m[2, 2]])
    k = int(np.argmax(candidates))
    if k == 0:
        s = 2.0 * np.sqrt(1.0 + trace)
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, s / 4]
    elif k == 1:
        s = 2.0 * np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [s / 4, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s]
    elif k == 2:
        s = 2.0 * np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 1] + m[1, 0]) / s, s / 4, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, s / 4, (m[1, 0] - m[0, 1]) / s]
    q = np.array(q)
    q /= np.linalg.norm(q)
    return -q if q[3] < 0 else q
