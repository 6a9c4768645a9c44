"""
The forward kinematics' kernels (compiled): Newton on the leg closure, along a stream.

``forward_stream`` solves a stream of actuator positions q4 for the platform's poses (and,
with the rates of q4, its twists and accelerations); ``forward_kinematics.ForwardKinematics``
calls it and turns its status codes into errors (the method: that module's docstring and
doc/forward_kinematics.md).  Each iterate's q4 comes from the one leg IK
(``kinematics.setpoint_kinematics``), refined by one more Newton step of each leg; the
derivative is the actuator Jacobian J from the inverse leg Jacobians; a stream starts each
sample from the extrapolation of the two before.

Core (no ROS): imports ``kernel_cache``, ``kernel_state``, ``kinematics``, ``model``,
``system_layout``; numba.
"""
import math

from numba import njit, types
import numpy as np

from . import kernel_cache
from .kernel_state import fields, leg_geometry, LegGeometry, prototype, signature
from .kinematics import (ACTUATED_JOINT, actuator_jacobian, frobenius_condition,
                         IK_SINGULAR_JACOBIAN, INFO_SIZE, invert, leg_frames, leg_jacobian, OK,
                         pose_error, setpoint_kinematics, SINGULARITY_CONDITION, STROKE_LIMIT,
                         within_extrapolation_limit)
from .model import N_LEGS
from .system_layout import MOTION_SIZE, motion_views

#: Newton stops when every leg's closure residual |q4(p, R) − q4_measured| is at most
#: FK_ROUND_OFF (m: a few units in the last place of q4), or after one more step once it is
#: at most FK_TOLERANCE (that step takes it to round-off).
FK_ROUND_OFF = 1e-15
FK_TOLERANCE = 1e-13
FK_MAX_ITERATIONS = 40
#: A residual that no step lowers any more counts as converged when at most this (m).
FK_FLOOR = 1e-12
#: Largest Newton step (m for the position, rad for the rotation) before it is shortened.
FK_MAX_STEP = (0.01, 0.1)
#: A step is halved at most this often when its pose is unreachable or no better.
FK_MAX_HALVINGS = 12

# Status codes of the kernel (0: success); info = [sample, figure, iterations, leg, the IK's
# status, the IK's info (INFO_SIZE)].
FK_OK = OK
FK_STROKE_LIMIT = 1
FK_NOT_CONVERGED = 2
FK_SINGULAR = 3
FK_OTHER_BRANCH = 4
FK_MOTION_FAILED = 5
FK_START_FAILED = 6
FK_INFO_SIZE = 5 + INFO_SIZE

_COMPILE, _INNER = kernel_cache.COMPILE_OPTIONS, kernel_cache.INNER_OPTIONS


# ----- the kernels ---------------------------------------------------------------------
@njit(**_INNER)
def determinant_sign(matrix, work):
    """Return the sign of det(matrix) (0.0 when singular), by Gaussian elimination."""
    n = matrix.shape[0]
    for r in range(n):
        for c in range(n):
            work[r, c] = matrix[r, c]
    sign = 1.0
    for col in range(n):
        pivot, size = col, abs(work[col, col])
        for r in range(col + 1, n):
            if abs(work[r, col]) > size:
                pivot, size = r, abs(work[r, col])
        if not size > 0.0:
            return 0.0
        if pivot != col:
            sign = -sign
            for c in range(n):
                work[col, c], work[pivot, c] = work[pivot, c], work[col, c]
        if work[col, col] < 0.0:
            sign = -sign
        for r in range(col + 1, n):
            factor = work[r, col] / work[col, col]
            for c in range(col, n):
                work[r, c] -= factor * work[col, c]
    return sign


@njit(**_INNER)
def rotate(rotation, angle, out):
    """Set out = exp([angle]×)·rotation (Rodrigues), angle a rotation vector in B."""
    x, y, z = angle[0], angle[1], angle[2]
    theta2 = x * x + y * y + z * z
    if theta2 < 1e-12:                       # series: exact to round-off below 1e-6 rad
        a, b = 1.0 - theta2 / 6.0, 0.5 - theta2 / 24.0
    else:
        theta = math.sqrt(theta2)
        a, b = math.sin(theta) / theta, (1.0 - math.cos(theta)) / theta2
    # E = I + a·W + b·W², W = [angle]×
    e00, e11, e22 = 1.0 - b * (y * y + z * z), 1.0 - b * (x * x + z * z), 1.0 - b * (x * x + y * y)
    e01, e10 = -a * z + b * x * y, a * z + b * x * y
    e02, e20 = a * y + b * x * z, -a * y + b * x * z
    e12, e21 = -a * x + b * y * z, a * x + b * y * z
    for c in range(3):
        r0, r1, r2 = rotation[0, c], rotation[1, c], rotation[2, c]
        out[0, c] = e00 * r0 + e01 * r1 + e02 * r2
        out[1, c] = e10 * r0 + e11 * r1 + e12 * r2
        out[2, c] = e20 * r0 + e21 * r1 + e22 * r2


@njit(**_INNER)
def refine(position, rotation, q, jac_inv, legs, motion):
    """
    One more Newton step of every leg's IK (paper Eq. 2) at the pose, in place.

    The IK stops as soon as a leg's pose residual is within its tolerance, without a step
    when it starts there; the closure residual needs q4 to round-off (a step of the FK
    moves the pose by less than that tolerance near the end).
    """
    rot, org = motion[3], motion[4]
    legs_points, legs_frames = legs.platform_points, legs.platform_frames
    target_r, target_o, err = np.empty((3, 3)), np.empty(3), np.empty(6)
    for j in range(N_LEGS):
        for a in range(3):                   # P_j in B, as the IK's (Eqs. 29–31)
            target_o[a] = position[a]
            for b in range(3):
                target_o[a] += rotation[a, b] * legs_points[j, b]
                target_r[a, b] = 0.0
                for c in range(3):
                    target_r[a, b] += rotation[a, c] * legs_frames[j, c, b]
        pose_error(rot[j, 5], org[j, 5], target_r, target_o, err)
        for i in range(6):
            for k in range(6):
                q[j, i] += jac_inv[j, i, k] * err[k]
        leg_frames(q[j], legs.base_frames[j], legs.base_points[j], legs.lengths[0],
                   legs.lengths[1], rot[j], org[j])


@njit(**_INNER)
def closure(position, rotation, q, jac_inv, have_inverse, legs, motion, ik_info, q4, residual):
    """
    Solve the leg IK at a pose (q, jac_inv in place) and the closure residual q4(p, R) − q4.

    Returns (the IK's status, the largest |residual|); a pose beyond the stroke still has
    its residual (the measured q4 are inside it: the solution is too).
    """
    zero = np.zeros(6)
    status = setpoint_kinematics(position, rotation, zero, zero, q, jac_inv, have_inverse,
                                 legs, False, motion, ik_info)
    if status == STROKE_LIMIT:
        status = OK
    if status != OK:
        return status, math.inf
    refine(position, rotation, q, jac_inv, legs, motion)
    worst = 0.0
    for j in range(N_LEGS):
        residual[j] = q[j, ACTUATED_JOINT] - q4[j]
        worst = max(worst, abs(residual[j]))
    return OK, worst if math.isfinite(worst) else math.inf


@njit(**_INNER)
def fresh_jacobian(position, motion, jac, jac_inv, work, jacobian, jacobian_inv):
    """J and J⁻¹ at the IK solution in motion (its frames); False when J is singular."""
    rot, org = motion[3], motion[4]
    for j in range(N_LEGS):
        leg_jacobian(rot[j], org[j], jac[j])
        if not invert(jac[j], jac_inv[j], work):
            return False
    actuator_jacobian(jac_inv, org, position, jacobian)
    return invert(jacobian, jacobian_inv, work)


@njit(**_INNER)
def scaled_condition(jacobian, jacobian_inv, twist_scale, work, work_inv):
    """Return J's condition number as the IK's (columns made dimensionless)."""
    for j in range(6):
        for c in range(6):
            work[j, c] = jacobian[j, c] / twist_scale[c]
            work_inv[c, j] = jacobian_inv[c, j] * twist_scale[c]
    ones = np.ones((6, 6))
    return frobenius_condition(work, work_inv, ones, ones)


@njit(**_INNER)
def pose_newton(q4, position, rotation, q, jac_inv, have_inverse, legs, motion, jacobian,
                jacobian_inv, info):
    """
    Newton on the closure from (position, rotation, q) (all updated in place).

    With have_inverse, jac_inv holds the inverse leg Jacobians near q (the last sample's);
    else they are computed at q.  On success motion holds the legs' frames, jac_inv their
    inverse Jacobians, and jacobian, jacobian_inv J and J⁻¹, all at the solution.  Returns
    (status, iterations); info[1], info[4..] say why on failure.
    """
    residual, trial_residual, step = np.empty(N_LEGS), np.empty(N_LEGS), np.empty(6)
    angle = np.empty(3)
    trial_position, trial_rotation = np.empty(3), np.empty((3, 3))
    trial_q, trial_inv = np.empty((N_LEGS, 6)), np.empty((N_LEGS, 6, 6))
    jac, work = np.empty((N_LEGS, 6, 6)), np.empty((6, 6))
    ik_info = info[5:]
    rot, org = motion[3], motion[4]
    if not have_inverse:
        for j in range(N_LEGS):              # the inverse leg Jacobians at the start
            leg_frames(q[j], legs.base_frames[j], legs.base_points[j], legs.lengths[0],
                       legs.lengths[1], rot[j], org[j])
            leg_jacobian(rot[j], org[j], jac[j])
            if not invert(jac[j], jac_inv[j], work):
                info[4] = IK_SINGULAR_JACOBIAN
                return FK_START_FAILED, 0
    status, worst = closure(position, rotation, q, jac_inv, True, legs, motion, ik_info, q4,
                            residual)
    if status != OK:
        info[4] = status
        return FK_START_FAILED, 0
    polished = False
    for iteration in range(FK_MAX_ITERATIONS + 1):
        if not fresh_jacobian(position, motion, jac, jac_inv, work, jacobian, jacobian_inv):
            info[1] = math.inf
            return FK_SINGULAR, iteration
        if polished or worst <= FK_ROUND_OFF:
            return FK_OK, iteration
        if iteration == FK_MAX_ITERATIONS:
            break
        if worst <= FK_TOLERANCE:
            polished = True                  # one more step: down to round-off
        ratio = 1.0
        for i in range(6):                   # [δp; δθ] = −J⁻¹·r
            step[i] = 0.0
            for k in range(N_LEGS):
                step[i] -= jacobian_inv[i, k] * residual[k]
            ratio = max(ratio, abs(step[i]) / FK_MAX_STEP[0 if i < 3 else 1])
        scale = 1.0 / ratio
        for halving in range(FK_MAX_HALVINGS + 1):
            for i in range(3):
                trial_position[i] = position[i] + scale * step[i]
                angle[i] = scale * step[3 + i]
            rotate(rotation, angle, trial_rotation)
            for j in range(N_LEGS):
                for i in range(6):
                    trial_q[j, i] = q[j, i]
                    for k in range(6):
                        trial_inv[j, i, k] = jac_inv[j, i, k]
            status, trial_worst = closure(trial_position, trial_rotation, trial_q, trial_inv,
                                          True, legs, motion, ik_info, q4, trial_residual)
            if status == OK and (trial_worst < worst or polished):
                break
            scale *= 0.5
        else:
            if worst <= FK_FLOOR:            # the IK's round-off: as good as it gets
                return FK_OK, iteration
            # Nothing along the step is better: past the workspace, or a fold of the map.
            info[1] = worst
            info[4] = status
            return FK_NOT_CONVERGED, iteration
        for i in range(3):
            position[i] = trial_position[i]
            for c in range(3):
                rotation[i, c] = trial_rotation[i, c]
        for j in range(N_LEGS):
            residual[j] = trial_residual[j]
            for i in range(6):
                q[j, i] = trial_q[j, i]
        worst = trial_worst
    info[1] = worst
    return FK_NOT_CONVERGED, FK_MAX_ITERATIONS


@njit(**_INNER)
def orthonormalize(rotation):
    """Make a rotation matrix orthonormal again (Gram–Schmidt on its columns), in place."""
    norm = math.sqrt(rotation[0, 0] ** 2 + rotation[1, 0] ** 2 + rotation[2, 0] ** 2)
    for a in range(3):
        rotation[a, 0] /= norm
    dot = rotation[0, 0] * rotation[0, 1] + rotation[1, 0] * rotation[1, 1] \
        + rotation[2, 0] * rotation[2, 1]
    for a in range(3):
        rotation[a, 1] -= dot * rotation[a, 0]
    norm = math.sqrt(rotation[0, 1] ** 2 + rotation[1, 1] ** 2 + rotation[2, 1] ** 2)
    for a in range(3):
        rotation[a, 1] /= norm
    for a in range(3):
        b, c = (a + 1) % 3, (a + 2) % 3
        rotation[a, 2] = rotation[b, 0] * rotation[c, 1] - rotation[c, 0] * rotation[b, 1]


@njit(**_INNER)
def extrapolate(positions, rotations, k, q_last, q_before, position, rotation, q):
    """
    Start of sample k: the linear extrapolation of samples k−1, k−2 (pose and joints).

    The rotation turns on by the rotation vector of R_(k−1)·R_(k−2)ᵀ (a product of the
    matrices themselves would let their round-off away from orthonormal grow).
    """
    relative, angle = np.empty((3, 3)), np.empty(3)
    for a in range(3):                                  # R_(k−1)·R_(k−2)ᵀ
        position[a] = 2.0 * positions[k - 1, a] - positions[k - 2, a]
        for b in range(3):
            relative[a, b] = 0.0
            for c in range(3):
                relative[a, b] += rotations[k - 1, a, c] * rotations[k - 2, b, c]
    sine = 0.0
    for a in range(3):
        b, c = (a + 1) % 3, (a + 2) % 3
        angle[a] = 0.5 * (relative[c, b] - relative[b, c])
        sine += angle[a] * angle[a]
    sine = math.sqrt(sine)
    cosine = 0.5 * (relative[0, 0] + relative[1, 1] + relative[2, 2] - 1.0)
    scale = math.atan2(sine, cosine) / sine if sine > 1e-300 else 1.0
    for a in range(3):
        angle[a] *= scale
    rotate(rotations[k - 1], angle, rotation)
    for j in range(N_LEGS):
        for i in range(6):
            q[j, i] = 2.0 * q_last[j, i] - q_before[j, i]
    if not within_extrapolation_limit(q, q_last):
        for j in range(N_LEGS):
            for i in range(6):
                q[j, i] = q_last[j, i]


_VECTOR, _TABLE, _STACK = np.empty(0), np.empty((0, 0)), np.empty((0, 0, 0))


@kernel_cache.entry(signature(types.int64, _TABLE, _TABLE, _TABLE, False,
                              fields(prototype(LegGeometry)), 0.0, _VECTOR, _TABLE, _TABLE,
                              _TABLE, _STACK, _TABLE, _TABLE, _VECTOR), **_COMPILE)
def forward_stream(q4, qd4, qdd4, rates, legs_fields, home_sign, start_position,
                   start_rotation, start_q, positions, rotations, twists, accels, info):
    """
    Solve the poses (with ``rates`` the twists and accelerations too) of a stream of q4.

    Sample 0 starts from (start_position, start_rotation, start_q); every later one from
    the extrapolation of the two before.  Returns a status (FK_OK: all done); info[0] is the
    sample that failed.
    """
    legs = leg_geometry(legs_fields)
    out = np.zeros(MOTION_SIZE)
    motion = motion_views(out)
    position, rotation = np.empty(3), np.empty((3, 3))
    q, q_last, q_before = np.empty((N_LEGS, 6)), np.empty((N_LEGS, 6)), np.empty((N_LEGS, 6))
    jac_inv = np.empty((N_LEGS, 6, 6))
    jacobian, jacobian_inv = np.empty((6, 6)), np.empty((6, 6))
    work, work_inv = np.empty((6, 6)), np.empty((6, 6))
    low, high = legs.lengths[2], legs.lengths[3]
    zero = np.zeros(6)
    twist, accel, bias = np.empty(6), np.empty(6), np.empty(6)
    for k in range(q4.shape[0]):
        info[0] = k
        for j in range(N_LEGS):
            if not low <= q4[k, j] <= high:
                info[1], info[3] = q4[k, j], j
                return FK_STROKE_LIMIT
        if k == 0:
            for a in range(3):
                position[a] = start_position[a]
                for b in range(3):
                    rotation[a, b] = start_rotation[a, b]
            for j in range(N_LEGS):
                for i in range(6):
                    q[j, i] = start_q[j, i]
        elif k == 1:
            for a in range(3):
                position[a] = positions[0, a]
                for b in range(3):
                    rotation[a, b] = rotations[0, a, b]
            for j in range(N_LEGS):
                for i in range(6):
                    q[j, i] = q_last[j, i]
        else:
            extrapolate(positions, rotations, k, q_last, q_before, position, rotation, q)
        status, iterations = pose_newton(q4[k], position, rotation, q, jac_inv, k > 0, legs,
                                         motion, jacobian, jacobian_inv, info)
        info[2] = iterations
        if status != FK_OK:
            return status
        condition = scaled_condition(jacobian, jacobian_inv, legs.twist_scale, work,
                                     work_inv)
        if not condition <= SINGULARITY_CONDITION:
            info[1] = condition
            return FK_SINGULAR
        if determinant_sign(jacobian, work) != home_sign:
            info[1] = condition
            return FK_OTHER_BRANCH
        orthonormalize(rotation)
        for a in range(3):
            positions[k, a] = position[a]
            for b in range(3):
                rotations[k, a, b] = rotation[a, b]
        for j in range(N_LEGS):
            for i in range(6):
                q_before[j, i] = q_last[j, i] if k else q[j, i]
                q_last[j, i] = q[j, i]
        if not rates:
            continue
        for i in range(6):                                   # twist = J⁻¹·q̇4
            twist[i] = 0.0
            for j in range(N_LEGS):
                twist[i] += jacobian_inv[i, j] * qd4[k, j]
        status = setpoint_kinematics(position, rotation, twist, zero, q, jac_inv, True, legs,
                                     True, motion, info[5:])
        if status != OK:
            info[4] = status
            return FK_MOTION_FAILED
        qdd = motion[2]
        for j in range(N_LEGS):                              # q̈4 − q̈4⁰ = J·a
            bias[j] = qdd4[k, j] - qdd[j, ACTUATED_JOINT]
        for i in range(6):
            accel[i] = 0.0
            for j in range(N_LEGS):
                accel[i] += jacobian_inv[i, j] * bias[j]
            twists[k, i] = twist[i]
            accels[k, i] = accel[i]
    return FK_OK
