"""
The checks of a setpoint's inputs, in the order the stream runs them (the first names it).

Pure functions of an input and the settings they need, shared by the single setpoints
(``stream``) and the trajectories (``stream_trajectory``, which runs them on the node's
worker thread with the settings taken when the trajectory arrived).

Core (no ROS): imports ``cdr`` (the input types), ``contract``, ``errors``, ``rotation``.
"""
from __future__ import annotations

import math

import numpy as np

from .cdr import Input, MultiDOFInput
from .contract import NS
from .errors import SetpointError
from .rotation import QUATERNION_NORM_TOLERANCE, quaternion_to_matrix


def check_frame(frame_id: str, base_frame: str, what: str):
    if frame_id != base_frame:
        raise SetpointError(f'{what} frame_id {frame_id!r} is not the base frame '
                            f'{base_frame!r}', 'wrong_frame')


def pose_values(values, what: str):
    """Return (position, quaternion) of a pose's 7 values, or raise non_finite/bad_quaternion."""
    if not all(map(math.isfinite, values)):
        raise SetpointError(f'{what} has a non-finite value: {list(values)}', 'non_finite')
    qx, qy, qz, qw = values[3:]
    norm = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
    if abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE:
        raise SetpointError(f'{what} quaternion norm is {norm:.9g}, not 1 '
                            f'(tolerance {QUATERNION_NORM_TOLERANCE:g})', 'bad_quaternion')
    return np.array(values[:3]), np.array(values[3:])     # position, quaternion


def check_message(item: MultiDOFInput, what: str, base_frame: str, platform_joint: str):
    """Frame, joint names and the lengths of every point of a setpoint message."""
    check_frame(item.frame_id, base_frame, what)
    if item.joint_names != (platform_joint,):
        raise SetpointError(f'{what} joint_names {list(item.joint_names)} is not '
                            f'[{platform_joint!r}]', 'wrong_joint')
    counts = item.counts
    bad = (counts[:, 0] != 1) | (counts[:, 1] > 1) | (counts[:, 2] > 1)
    if bad.any():
        k = int(np.argmax(bad))
        transforms, velocities, accelerations = counts[k].tolist()
        raise SetpointError(
            f'{point(item, k)}{transforms} transforms, {velocities} velocities, '
            f'{accelerations} accelerations (one transform, zero or one velocity and '
            'acceleration for the one joint)', 'mismatched_lengths')


def motion_vector(name: str, item: Input | None, stamp: int, timeout: int, base_frame: str,
                  zero: bool, missing: str | None = None):
    """
    Return (v, ω) or (a, α) for the pose of ``stamp``, its age, whether taken as zero.

    The age is in ns (None: no input); ``zero``: a missing or stale input is taken as zero
    (missing_motion zero); ``timeout`` in ns.
    """
    if item is None:
        if zero:
            return np.zeros(6), None, True
        raise SetpointError(missing or f'no {name}_setpoint received yet', 'missing_motion')
    age = stamp - item.stamp
    if abs(age) > timeout:
        if zero:
            return np.zeros(6), age, True
        raise SetpointError(f'{name}_setpoint stamp is {age / NS:.6g} s from the pose '
                            f'stamp (input_timeout {timeout / NS:g} s)', 'stale_motion')
    if item.frame_id != base_frame:
        raise SetpointError(f'{name}_setpoint frame_id {item.frame_id!r} is not the base '
                            f'frame {base_frame!r}', 'wrong_frame')
    if not all(map(math.isfinite, item.values)):
        raise SetpointError(f'{name}_setpoint has a non-finite value: {list(item.values)}',
                            'non_finite')
    return np.array(item.values), age, False


def wrench_vector(item: Input | None, stamp: int, orientation, timeout: int, base_frame: str,
                  platform_frame: str):
    """
    Return (wrench ON the platform in B, its age, stale) for the pose of ``stamp``.

    The wrench is None (no load) without a wrench or with a stale one (``stale``: more than
    ``timeout`` ns from ``stamp``); ``orientation`` is a quaternion, or the rotations
    (N, 3, 3) of a trajectory's poses.
    """
    if item is None:
        return None, None, False
    age = stamp - item.stamp
    if abs(age) > timeout:
        return None, age, True
    if item.frame_id not in (base_frame, platform_frame):
        raise SetpointError(f'external_wrench frame_id {item.frame_id!r} is neither the '
                            f'base frame {base_frame!r} nor the platform frame '
                            f'{platform_frame!r}', 'wrench_frame')
    if not all(map(math.isfinite, item.values)):
        raise SetpointError(f'external_wrench has a non-finite value: {list(item.values)}',
                            'non_finite')
    wrench = np.array(item.values)
    if item.frame_id == platform_frame:                      # into the base frame
        rotation = (quaternion_to_matrix(orientation) if orientation.shape == (4,)
                    else orientation)
        wrench = np.swapaxes(rotation @ wrench.reshape(2, 3).T, -1, -2).reshape(
            rotation.shape[:-2] + (6,))
    return wrench, age, False


def point(item: MultiDOFInput, k: int) -> str:
    """Prefix a message with 'point k: ' for a trajectory, nothing for a single setpoint."""
    return f'point {k}: ' if len(item.counts) != 1 else ''


def non_finite_rows(values) -> np.ndarray:
    return np.flatnonzero(~np.isfinite(values).all(axis=1))


def bad_norms(poses) -> np.ndarray:
    norm = np.sqrt(np.einsum('ij,ij->i', poses[:, 3:], poses[:, 3:]))
    return np.flatnonzero(~(np.abs(norm - 1.0) <= QUATERNION_NORM_TOLERANCE))
