"""
Leg kinematics of the 6-RR-RP-RR manipulator: compiled kernels, one leg at a time.

A leg is the modified D–H chain of spec §3 (paper Eq. 1): frame F_i = F_(i−1)·T_i with
T_i = RotX(α_i)·TransX(a_i)·RotZ(θ_i)·TransZ(d_i), F_0 = B_j, and the loop closes when
F_6 = P_j (paper Eqs. 29–31).  Arrays are indexed [leg, frame, ...] with frames 0..5 for
joints 1..6; frame i of a leg is attached to link L_(i+1) (F_6 = P_j is fixed in the
platform).

``setpoint_kinematics`` is the whole kinematic front end of the dynamics, compiled with
numba: inverse kinematics by Newton–Raphson (paper Eq. 2), joint rates and accelerations
(Eqs. 3–5) and the motion of every link in B (Eqs. 9–13).  ``LegKinematics`` calls it from
Python (the dynamics kernel calls it directly).

Core (no ROS): imports ``errors``, ``kernel_cache``, ``kernel_state``, ``model``,
``rotation``, ``system_layout``; numba.
"""
from __future__ import annotations

import math

from numba import njit, types
import numpy as np

from . import kernel_cache
from .errors import KinematicsError
from .kernel_state import checked, fields, leg_geometry, LegGeometry, prototype, signature
from .model import Model, N_LEGS
from .rotation import cross
from .system_layout import (IK_ITERATIONS, MOTION_LAYOUT, MOTION_OFFSETS, MOTION_SIZE,
                            motion_views, PLATFORM_CONDITION)

ALPHA = np.deg2rad([0.0, 90.0, 90.0, 0.0, 90.0, 90.0])   # α_i of spec §3
COS_ALPHA, SIN_ALPHA = np.cos(ALPHA), np.sin(ALPHA)
REVOLUTE_WEIGHT = np.array([1.0, 1.0, 1.0, 0.0, 1.0, 1.0])  # joint 4 is prismatic
ACTUATED_JOINT = 3                                          # q4, 0-based

#: Newton–Raphson stops when the largest pose residual (m and rad) is at most this.
IK_TOLERANCE = 1e-12
IK_MAX_ITERATIONS = 30
#: Largest Newton step (rad for revolutes, m for the screw) before the step is shortened.
IK_MAX_STEP = (0.3, 0.03)
#: A stream's IK starts from the extrapolation of its last solutions when that is within
#: this of the last solution in every joint (rad, m), else from the last solution.
IK_EXTRAPOLATION_LIMIT = (0.01, 0.001)
#: A leg (or the platform) whose scaled condition number exceeds this is singular.
SINGULARITY_CONDITION = 1e6

# Status codes of the kernels (0: success); ``raise_kinematics_error`` turns them into
# KinematicsError, with the leg and the figure the kernel left in ``info``.
OK = 0
IK_NOT_CONVERGED = 1
IK_OTHER_BRANCH = 2
STROKE_LIMIT = 3
IK_SINGULAR_JACOBIAN = 4
LEG_SINGULARITY = 5
PLATFORM_SINGULARITY = 6
#: info = [leg (0-based), figure, iterations, q of that leg (6)].
INFO_SIZE = 9

_COMPILE, _INNER = kernel_cache.COMPILE_OPTIONS, kernel_cache.INNER_OPTIONS


def entry(signature, **options):
    """Decorate a kernel that Python calls: kernel_cache's EntryKernel of this signature."""
    return kernel_cache.entry(signature, **{**_COMPILE, **options})


@njit(**_INNER)
def copy_into(dst, src):
    """dst[...] = src for C-contiguous arrays of one size, element by element."""
    # numba compiles every array-to-array slice assignment with a shape-mismatch error
    # function of its own, which lengthens the cold compile.
    flat_dst, flat_src = dst.reshape(dst.size), src.reshape(src.size)
    for k in range(flat_src.size):
        flat_dst[k] = flat_src[k]


# ----- one leg -------------------------------------------------------------------------
@njit(**_INNER)
def leg_frames(q, base_frame, base_point, base_offset, platform_offset, rot, org):
    """Frames F_1..F_6 of one leg (Eq. 1 with the D–H table of spec §3): rot, org."""
    # Element by element: a slice copy within rot would go through a temporary array.
    for i in range(6):
        if i == ACTUATED_JOINT:                           # α_4 = θ_4 = 0: same rotation
            for r in range(3):
                for c in range(3):
                    rot[i, r, c] = rot[i - 1, r, c]
            continue
        c, s = math.cos(q[i]), math.sin(q[i])             # F_(i−1)·RotX(α_i)·RotZ(θ_i)
        ca, sa = COS_ALPHA[i], SIN_ALPHA[i]
        for r in range(3):
            if i == 0:
                p0, p1, p2 = base_frame[r, 0], base_frame[r, 1], base_frame[r, 2]
            else:
                p0, p1, p2 = rot[i - 1, r, 0], rot[i - 1, r, 1], rot[i - 1, r, 2]
            rot[i, r, 0] = p0 * c + (p1 * ca + p2 * sa) * s
            rot[i, r, 1] = -p0 * s + (p1 * ca + p2 * sa) * c
            rot[i, r, 2] = -p1 * sa + p2 * ca
    for c in range(3):
        org[0, c] = base_point[c]                                   # O_1 = O_Bj
        org[1, c] = base_point[c] + base_offset * rot[0, c, 0]      # a_2 = U_b along X_1
        org[2, c] = org[1, c]
        org[3, c] = org[2, c] + q[3] * rot[2, c, 2]                 # d_4 = q4 along Z_3
        org[4, c] = org[3, c]
        org[5, c] = org[4, c] - platform_offset * rot[4, c, 0]      # a_6 = −U_p along X_5


@njit(**_INNER)
def leg_jacobian(rot, org, jac):
    """
    Geometric Jacobian of one leg at O_6 in B (Eq. 3).

    Geometric Jacobian of one leg at O_6 in B, [v_6; ω_6] = J q̇ (Eq. 3): column k is
    the twist of joint k, (Z_k × (O_6 − O_k); Z_k) for a revolute, (Z_k; 0) for the screw.
    """
    for k in range(6):
        z0, z1, z2 = rot[k, 0, 2], rot[k, 1, 2], rot[k, 2, 2]
        if k == ACTUATED_JOINT:
            jac[0, k], jac[1, k], jac[2, k] = z0, z1, z2
            jac[3, k] = jac[4, k] = jac[5, k] = 0.0
        else:
            l0, l1, l2 = org[5, 0] - org[k, 0], org[5, 1] - org[k, 1], org[5, 2] - org[k, 2]
            jac[0, k] = z1 * l2 - z2 * l1
            jac[1, k] = z2 * l0 - z0 * l2
            jac[2, k] = z0 * l1 - z1 * l0
            jac[3, k], jac[4, k], jac[5, k] = z0, z1, z2


@njit(**_INNER)
def invert(matrix, inverse, work):
    """
    Invert a small matrix by Gauss–Jordan elimination with partial pivoting.

    inverse = matrix⁻¹ by Gauss–Jordan elimination with partial pivoting; False (and
    inverse undefined) when a pivot is zero or not finite.
    """
    n = matrix.shape[0]
    for r in range(n):                  # element by element: a slice copy costs more
        for c in range(n):
            work[r, c] = matrix[r, c]
            inverse[r, c] = 1.0 if r == c else 0.0
    for col in range(n):
        pivot, size = col, abs(work[col, col])
        for r in range(col + 1, n):
            if abs(work[r, col]) > size:
                pivot, size = r, abs(work[r, col])
        if not (size > 0.0 and size < math.inf):
            return False
        if pivot != col:
            for c in range(n):
                work[col, c], work[pivot, c] = work[pivot, c], work[col, c]
                inverse[col, c], inverse[pivot, c] = inverse[pivot, c], inverse[col, c]
        scale = 1.0 / work[col, col]
        for c in range(n):
            work[col, c] *= scale
            inverse[col, c] *= scale
        for r in range(n):
            factor = work[r, col]
            if r != col and factor != 0.0:
                for c in range(n):
                    work[r, c] -= factor * work[col, c]
                    inverse[r, c] -= factor * inverse[col, c]
    return True


@njit(**_INNER)
def pose_error(rot6, org6, target_r, target_o, err):
    """
    Pose residual of frame 6 against P_j.

    [position error; rotation error] of frame 6 against P_j in B; returns its largest
    magnitude (inf when not finite).
    """
    for c in range(3):
        err[c] = target_o[c] - org6[c]
    # R_err = R_target·R_6ᵀ; its skew part (R_err − R_errᵀ)/2 as a vector.
    for c in range(3):
        a, b = (c + 2) % 3, (c + 1) % 3                     # (2, 1), (0, 2), (1, 0)
        err[3 + c] = 0.5 * (target_r[a, 0] * rot6[b, 0] + target_r[a, 1] * rot6[b, 1]
                            + target_r[a, 2] * rot6[b, 2] - target_r[b, 0] * rot6[a, 0]
                            - target_r[b, 1] * rot6[a, 1] - target_r[b, 2] * rot6[a, 2])
    worst = 0.0
    for c in range(6):
        worst = max(worst, abs(err[c]))
    return worst if math.isfinite(err.sum()) else math.inf


@njit(**_INNER)
def leg_inverse(q, target_r, target_o, base_frame, base_point, base_offset, platform_offset,
                rot, org, jac, jac_inv, have_inverse, work, err, step):
    """
    Solve one leg's inverse kinematics by Newton–Raphson (paper Eq. 2).

    Newton–Raphson on the 6-D pose residual of one leg (paper Eq. 2, analytic J), from q
    (updated in place); rot, org get its frames (jac, work … step: work arrays).

    With have_inverse, jac_inv is the inverse Jacobian of a nearby solution (the last one)
    and is used for chord steps while the residual falls fast; otherwise, or when it does
    not, the Jacobian is computed and inverted here.  Returns (status, iterations,
    residual).
    """
    leg_frames(q, base_frame, base_point, base_offset, platform_offset, rot, org)
    previous = math.inf
    for iteration in range(IK_MAX_ITERATIONS + 1):
        worst = pose_error(rot[5], org[5], target_r, target_o, err)
        if worst <= IK_TOLERANCE:
            if iteration:             # one more (chord) step: the residual falls far below
                for i in range(6):    # the tolerance, at the cost of one forward pass
                    for k in range(6):
                        q[i] += jac_inv[i, k] * err[k]
                leg_frames(q, base_frame, base_point, base_offset, platform_offset, rot, org)
            return OK, iteration, worst
        if iteration == IK_MAX_ITERATIONS or worst == math.inf:
            return IK_NOT_CONVERGED, iteration, worst
        if not have_inverse or worst > 1e-2 * previous:     # slow: a fresh Jacobian
            leg_jacobian(rot, org, jac)
            if not invert(jac, jac_inv, work):
                return IK_SINGULAR_JACOBIAN, iteration, worst
            have_inverse = True
        previous = worst
        ratio = 1.0
        for i in range(6):                                  # Δq = J⁻¹·e (Eq. 2)
            step[i] = 0.0
            for k in range(6):
                step[i] += jac_inv[i, k] * err[k]
            if worst > 1e-3:          # far away: shorten steps too long to trust
                limit = IK_MAX_STEP[1] if i == ACTUATED_JOINT else IK_MAX_STEP[0]
                ratio = max(ratio, abs(step[i]) / limit)
        for i in range(6):
            q[i] += step[i] / ratio
        leg_frames(q, base_frame, base_point, base_offset, platform_offset, rot, org)
    return IK_NOT_CONVERGED, IK_MAX_ITERATIONS, math.inf


@njit(**_INNER)
def within_extrapolation_limit(q, q_last):
    """Whether every joint of q is within IK_EXTRAPOLATION_LIMIT of q_last."""
    for j in range(q.shape[0]):
        for i in range(6):
            limit = IK_EXTRAPOLATION_LIMIT[1 if i == ACTUATED_JOINT else 0]
            if not abs(q[j, i] - q_last[j, i]) <= limit:
                return False
    return True


@njit(**_INNER)
def frobenius_condition(matrix, inverse, scale, inverse_scale):
    """‖D J‖_F·‖(D J)⁻¹‖_F of the scaled matrix (invariant to rotations of B)."""
    a = b = 0.0
    for i in range(matrix.shape[0]):
        for k in range(matrix.shape[1]):
            a += (matrix[i, k] * scale[i, k]) ** 2
            b += (inverse[i, k] * inverse_scale[i, k]) ** 2
    return math.sqrt(a * b)


@njit(**_INNER)
def motion_cross(twist, other, out):
    """(v, ω) ×̂ (u, w) = (ω × u + v × w, ω × w), added to out."""
    v0, v1, v2, w0, w1, w2 = twist[0], twist[1], twist[2], twist[3], twist[4], twist[5]
    u0, u1, u2, x0, x1, x2 = other[0], other[1], other[2], other[3], other[4], other[5]
    out[0] += w1 * u2 - w2 * u1 + v1 * x2 - v2 * x1
    out[1] += w2 * u0 - w0 * u2 + v2 * x0 - v0 * x2
    out[2] += w0 * u1 - w1 * u0 + v0 * x1 - v1 * x0
    out[3] += w1 * x2 - w2 * x1
    out[4] += w2 * x0 - w0 * x2
    out[5] += w0 * x1 - w1 * x0


@njit(**_INNER)
def leg_rates(jac, jac_inv, lever, twist, accel, com_local, rot, org, qd, qdd, body_twist,
              body_twist_rate, com, com_acceleration, scratch):
    """
    Joint rates, accelerations and link motion of one leg (Eqs. 3–13).

    Joint rates (Eq. 3) and accelerations (Eq. 5), every body's twist and its rate
    (Eqs. 9–12) and the centres of mass (Eq. 13) of one leg.

    Twists are referred to the leg's O_6 (fixed in B at this instant): there the joint
    twists are the columns J_k of the leg Jacobian, a body's twist is the sum of its joints'
    (V_i = Σ_{k≤i} J_k q̇_k) and its rate V̇_i = Σ_{k≤i} (J_k q̈_k + V_k ×̂ J_k q̇_k);
    scratch: a (4, 6) work array.
    """
    end, joint_twist, bias, r = scratch[0], scratch[1], scratch[2], scratch[3]
    v, w = twist[:3], twist[3:]
    a, alpha = accel[:3], accel[3:]
    end[0] = v[0] + w[1] * lever[2] - w[2] * lever[1]     # velocity of O_Pj: v + ω × r
    end[1] = v[1] + w[2] * lever[0] - w[0] * lever[2]
    end[2] = v[2] + w[0] * lever[1] - w[1] * lever[0]
    for c in range(3):              # element by element: a slice copy costs more
        end[3 + c] = w[c]
    for i in range(6):                                      # q̇ = J⁻¹·V_6 (Eq. 3)
        qd[i] = 0.0
        for k in range(6):
            qd[i] += jac_inv[i, k] * end[k]
    bias[:] = 0.0                                           # Σ V_k ×̂ J_k q̇_k
    for i in range(6):
        for c in range(6):
            joint_twist[c] = jac[c, i] * qd[i]
            body_twist[i, c] = joint_twist[c] + (body_twist[i - 1, c] if i else 0.0)
        motion_cross(body_twist[i], joint_twist, bias)
        for c in range(6):
            body_twist_rate[i, c] = bias[c]                 # V̇_i at q̈ = 0
    # The platform's twist rate at O_6: (a − ω × v + α × r, α), less the bias (Eq. 5).
    end[0] = a[0] - (w[1] * v[2] - w[2] * v[1]) + alpha[1] * lever[2] - alpha[2] * lever[1]
    end[1] = a[1] - (w[2] * v[0] - w[0] * v[2]) + alpha[2] * lever[0] - alpha[0] * lever[2]
    end[2] = a[2] - (w[0] * v[1] - w[1] * v[0]) + alpha[0] * lever[1] - alpha[1] * lever[0]
    for c in range(3):
        end[3 + c] = alpha[c]
    for c in range(6):
        end[c] -= bias[c]
    for i in range(6):                                      # q̈ = J⁻¹·(V̇_6 − bias) (Eq. 5)
        qdd[i] = 0.0
        for k in range(6):
            qdd[i] += jac_inv[i, k] * end[k]
    for c in range(6):                                      # V̇_i += Σ_{k≤i} J_k q̈_k
        total = 0.0
        for i in range(6):
            total += jac[c, i] * qdd[i]
            body_twist_rate[i, c] += total
    for i in range(5):                                      # centres of mass (Eq. 13)
        for c in range(3):
            com[i, c] = org[i, c] + (rot[i, c, 0] * com_local[i, 0]
                                     + rot[i, c, 1] * com_local[i, 1]
                                     + rot[i, c, 2] * com_local[i, 2])
            r[c] = com[i, c] - org[5, c]
        vel, wd, om = body_twist[i, :3], body_twist_rate[i, 3:], body_twist[i, 3:]
        # v_C = v + ω × r;  a_C = v̇ + ω̇ × r + ω × v_C
        vc0 = vel[0] + om[1] * r[2] - om[2] * r[1]
        vc1 = vel[1] + om[2] * r[0] - om[0] * r[2]
        vc2 = vel[2] + om[0] * r[1] - om[1] * r[0]
        com_acceleration[i, 0] = (body_twist_rate[i, 0] + wd[1] * r[2] - wd[2] * r[1]
                                  + om[1] * vc2 - om[2] * vc1)
        com_acceleration[i, 1] = (body_twist_rate[i, 1] + wd[2] * r[0] - wd[0] * r[2]
                                  + om[2] * vc0 - om[0] * vc2)
        com_acceleration[i, 2] = (body_twist_rate[i, 2] + wd[0] * r[1] - wd[1] * r[0]
                                  + om[0] * vc1 - om[1] * vc0)


# ----- all legs ------------------------------------------------------------------------
@njit(**_INNER)
def actuator_jacobian(jac_inv, org, position, jacobian):
    """
    Fill the actuator Jacobian J, q̇4 = J·[v; ω] (v of O_P, ω; in B).

    Row j is (a, r_j × a + b) with (a, b) row 4 of leg j's inverse Jacobian (the leg's
    q̇4 for a twist of its O_6 = O_Pj) and r_j from O_P to O_Pj.  ``setpoint_kinematics``
    checks its condition; the forward kinematics steps with it.
    """
    for j in range(N_LEGS):
        a0, a1, a2 = (jac_inv[j, ACTUATED_JOINT, 0], jac_inv[j, ACTUATED_JOINT, 1],
                      jac_inv[j, ACTUATED_JOINT, 2])
        r0, r1, r2 = (org[j, 5, 0] - position[0], org[j, 5, 1] - position[1],
                      org[j, 5, 2] - position[2])
        jacobian[j, 0], jacobian[j, 1], jacobian[j, 2] = a0, a1, a2
        jacobian[j, 3] = r1 * a2 - r2 * a1 + jac_inv[j, ACTUATED_JOINT, 3]
        jacobian[j, 4] = r2 * a0 - r0 * a2 + jac_inv[j, ACTUATED_JOINT, 4]
        jacobian[j, 5] = r0 * a1 - r1 * a0 + jac_inv[j, ACTUATED_JOINT, 5]


@njit(**_INNER)
def setpoint_kinematics(position, rotation, twist, accel, q, jac_inv, have_inverse, legs,
                        motion_wanted, motion, info):
    """
    Inverse kinematics and link motion of all legs for one platform state.

    IK of every leg from q (in place; with have_inverse, jac_inv holds the inverse leg
    Jacobians there), then, if motion_wanted, conditioning checks and the motion of every
    link into motion, the views of a flat motion buffer (``motion_views``, made once by the
    caller: ten reshapes a setpoint would cost as much as an IK step; jac_inv: the inverse
    Jacobians at the solution); legs: the model's LegGeometry.  Returns a status code (info
    says which leg).
    """
    (_, qd, qdd, rot, org, body_twist, body_twist_rate, com, com_acceleration,
     conditions) = motion
    base_frames, base_points = legs.base_frames, legs.base_points
    platform_frames, platform_points = legs.platform_frames, legs.platform_points
    q_home, com_local, lengths = legs.q_home, legs.com_local, legs.lengths
    jacobian_scale, inverse_scale = legs.jacobian_scale, legs.inverse_scale
    twist_scale = legs.twist_scale
    u_b, u_p = lengths[0], lengths[1]
    target_r, target_o = np.empty((3, 3)), np.empty(3)
    jac, work = np.empty((N_LEGS, 6, 6)), np.empty((6, 6))
    scratch = np.empty((4, 6))
    worst_status, worst_leg, worst_residual, iterations = OK, -1, -1.0, 0
    for j in range(N_LEGS):
        # P_j in B: R·R_Pj and p + R·O_Pj (the loop closure, Eqs. 29–31).
        for a in range(3):
            target_o[a] = position[a]
            for b in range(3):
                target_o[a] += rotation[a, b] * platform_points[j, b]
                target_r[a, b] = 0.0
                for c in range(3):
                    target_r[a, b] += rotation[a, c] * platform_frames[j, c, b]
        status, steps, residual = leg_inverse(q[j], target_r, target_o, base_frames[j],
                                              base_points[j], u_b, u_p, rot[j], org[j], jac[j],
                                              jac_inv[j], have_inverse, work, scratch[0],
                                              scratch[1])
        iterations = max(iterations, steps)
        if status == IK_SINGULAR_JACOBIAN:
            info[0], info[1], info[2] = j, residual, steps
            return status
        if status != OK and not residual <= worst_residual:
            worst_status, worst_leg, worst_residual = status, j, residual
    conditions[IK_ITERATIONS] = iterations
    if worst_status != OK:
        info[0], info[1], info[2] = worst_leg, worst_residual, iterations
        return worst_status
    # The solution must be the branch continuous with q_home, inside the stroke.
    for j in range(N_LEGS):
        for i in range(6):
            offset = (q[j, i] - q_home[j, i]) * REVOLUTE_WEIGHT[i]
            wrapped = offset - 2 * math.pi * math.floor((offset + math.pi) / (2 * math.pi))
            if abs(wrapped) >= math.pi / 2:
                info[0] = j
                for i in range(6):
                    info[3 + i] = q[j, i]
                return IK_OTHER_BRANCH
    for j in range(N_LEGS):
        if not lengths[2] <= q[j, ACTUATED_JOINT] <= lengths[3]:
            info[0], info[1] = j, q[j, ACTUATED_JOINT]
            return STROKE_LIMIT
    if not motion_wanted:
        return OK
    for j in range(N_LEGS):
        leg_jacobian(rot[j], org[j], jac[j])
        if invert(jac[j], jac_inv[j], work):
            conditions[j] = frobenius_condition(jac[j], jac_inv[j], jacobian_scale,
                                                inverse_scale)
        else:
            conditions[j] = math.inf
    for j in range(N_LEGS):
        if not conditions[j] <= SINGULARITY_CONDITION:
            info[0], info[1] = j, conditions[j]
            return LEG_SINGULARITY
    # The actuator Jacobian q̇4 = J_a·[v; ω]: row j is (a, r_j × a + b) with (a, b) row 4
    # of leg j's J⁻¹ and r_j from O_P to O_Pj, scaled to the leg length.
    levers = np.empty((N_LEGS, 3))
    actuator, actuator_inv = np.empty((6, 6)), np.empty((6, 6))
    actuator_jacobian(jac_inv, org, position, actuator)
    for j in range(N_LEGS):
        for c in range(3):
            levers[j, c] = org[j, 5, c] - position[c]
        for c in range(6):
            actuator[j, c] /= twist_scale[c]
    ones = np.ones((6, 6))
    if invert(actuator, actuator_inv, work):
        conditions[PLATFORM_CONDITION] = frobenius_condition(actuator, actuator_inv, ones,
                                                             ones)
    else:
        conditions[PLATFORM_CONDITION] = math.inf
    if not conditions[PLATFORM_CONDITION] <= SINGULARITY_CONDITION:
        info[1] = conditions[PLATFORM_CONDITION]
        return PLATFORM_SINGULARITY
    for j in range(N_LEGS):
        leg_rates(jac[j], jac_inv[j], levers[j], twist, accel, com_local, rot[j], org[j],
                  qd[j], qdd[j], body_twist[j], body_twist_rate[j], com[j],
                  com_acceleration[j], scratch)
    return OK


_VECTOR, _TABLE, _STACK = np.empty(0), np.empty((0, 0)), np.empty((0, 0, 0))


@entry(signature(types.int64, _VECTOR, _TABLE, _VECTOR, _VECTOR, _TABLE, _STACK, False,
                 fields(prototype(LegGeometry)), False, _VECTOR, _VECTOR))
def kinematics_kernel(position, rotation, twist, accel, q, jac_inv, have_inverse,
                      legs_fields, motion_wanted, out, info):
    """setpoint_kinematics compiled for the calls from Python (LegKinematics)."""
    return setpoint_kinematics(position, rotation, twist, accel, q, jac_inv, have_inverse,
                               leg_geometry(legs_fields), motion_wanted, motion_views(out),
                               info)


def raise_kinematics_error(status, info, model: Model):
    """Raise the KinematicsError of a kernel's status code (the kernel filled info)."""
    leg = int(info[0]) + 1
    if status == IK_NOT_CONVERGED:
        raise KinematicsError(f'leg {leg}: inverse kinematics did not converge (pose residual '
                              f'{info[1]:.3g} after {int(info[2])} iterations)',
                              'ik_not_converged', leg)
    if status == IK_SINGULAR_JACOBIAN:
        raise KinematicsError('inverse kinematics met a singular leg Jacobian',
                              'leg_singularity')
    if status == IK_OTHER_BRANCH:
        raise KinematicsError(f'leg {leg}: inverse kinematics reached another solution branch '
                              f'(q = {np.round(info[3:9], 4).tolist()})', 'ik_not_converged',
                              leg)
    if status == STROKE_LIMIT:
        low, high = model.stroke
        raise KinematicsError(f'leg {leg}: actuator stroke q4 = {info[1]:.6f} m outside '
                              f'[{low}, {high}] m', 'stroke_limit', leg)
    if status == LEG_SINGULARITY:
        raise KinematicsError(f'leg {leg}: at a leg singularity (condition number '
                              f'{info[1]:.3g})', 'leg_singularity', leg)
    if status == PLATFORM_SINGULARITY:
        raise KinematicsError(f'platform at a singular configuration (actuator Jacobian '
                              f'condition number {info[1]:.3g})', 'platform_singularity')
    raise AssertionError(f'unknown kinematics status {status}')


def _motion_field(name, doc):
    """Make a LegMotion property: the named MOTION_LAYOUT part of the values, shaped."""
    index = [field for field, _ in MOTION_LAYOUT].index(name)
    start, stop = MOTION_OFFSETS[index], MOTION_OFFSETS[index + 1]
    shape = MOTION_LAYOUT[index][1]

    def field(self):
        return self.values[..., start:stop].reshape(self.values.shape[:-1] + shape)
    return property(field, doc=doc)


class LegMotion:
    """
    Kinematic state of all legs for one platform state (all vectors in B).

    Per-frame arrays are indexed [..., leg, frame]; frame i (0..5) is F_(i+1), carried by
    link L_(i+1) for i < 5 and by the platform for i = 5.  Body velocities are kept as
    twists (v, ω) referred to a point fixed in B at this instant — each leg's O_6 — so that
    a chain of joints is a plain sum of joint twists (Eqs. 9–12 in that form).  The fields
    are views of one flat array ``values`` (MOTION_LAYOUT; leading axes for a batch).
    """

    __slots__ = ('values',)

    def __init__(self, values):
        self.values = values

    q = _motion_field('q', '(6, 6) joint values q1..q6 (rad, q4 in m).')
    qd = _motion_field('qd', '(6, 6) joint rates (paper Eq. 3).')
    qdd = _motion_field('qdd', '(6, 6) joint accelerations (paper Eq. 5).')
    rotation = _motion_field('rotation', '(6, 6, 3, 3) frames F_1..F_6 (columns X, Y, Z).')
    origin = _motion_field('origin', '(6, 6, 3) O_1..O_6.')
    twist = _motion_field('twist', '(6, 6, 6) (v at the reference point, ω) of the body of '
                          'F_i (Eqs. 9–10).')
    twist_rate = _motion_field('twist_rate', '(6, 6, 6) its time derivative (v̇ there, ω̇) '
                               '(Eqs. 11–12).')
    com = _motion_field('com', '(6, 5, 3) centre of mass of L1..L5.')
    com_acceleration = _motion_field('com_acceleration', '(6, 5, 3) their acceleration '
                                     '(Eq. 13).')
    conditions = _motion_field('conditions', "(8,) leg condition numbers, the platform's, "
                               'IK iterations.')

    @property
    def reference(self):
        """(6, 3) each leg's reference point of the twists: O_6 of this instant."""
        return self.origin[..., 5, :]

    @property
    def ik_iterations(self) -> int:
        """Newton steps of the leg that needed the most."""
        return int(self.conditions[..., IK_ITERATIONS].max())

    @property
    def leg_condition(self):
        """(6,) scaled condition number of each leg Jacobian."""
        return self.conditions[..., :PLATFORM_CONDITION]

    @property
    def platform_condition(self):
        """Scaled condition number of the actuator Jacobian."""
        value = self.conditions[..., PLATFORM_CONDITION]
        return float(value) if value.ndim == 0 else value

    @property
    def omega(self):
        """(6, 6, 3) angular velocity of the body carrying F_i (Eq. 9)."""
        return self.twist[..., 3:]

    @property
    def omega_dot(self):
        """(6, 6, 3) its angular acceleration (Eq. 11)."""
        return self.twist_rate[..., 3:]

    def point_velocity(self, points):
        """Velocity of points (…, 6, k, 3) moving with the bodies of frames 0..k−1."""
        k = points.shape[-2]
        lever = points - self.reference[..., None, :]
        return self.twist[..., :k, :3] + cross(self.omega[..., :k, :], lever)

    def point_acceleration(self, points):
        """Acceleration of the same points: v̇ + ω̇ × r + ω × v_point (Eqs. 12–13)."""
        k = points.shape[-2]
        lever = points - self.reference[..., None, :]
        return (self.twist_rate[..., :k, :3] + cross(self.omega_dot[..., :k, :], lever)
                + cross(self.omega[..., :k, :], self.point_velocity(points)))

    @property
    def velocity(self):
        """(6, 6, 3) velocity of O_i (Eq. 10)."""
        return self.point_velocity(self.origin)

    @property
    def acceleration(self):
        """(6, 6, 3) acceleration of O_i (Eq. 12)."""
        return self.point_acceleration(self.origin)

    @property
    def com_velocity(self):
        """(6, 5, 3) velocity of the centres of mass."""
        return self.point_velocity(self.com)


class LegKinematics:
    """
    The six legs of one model, called from Python.

    The six legs of one model; keeps the last IK solution as the warm start of the next
    call.  ``geometry``: the model's arrays that the kernels take (LegGeometry).
    """

    def __init__(self, model: Model):
        self.model = model
        com_local = np.array([model.links[name].com for name in ('L1', 'L2', 'L3', 'L4', 'L5')])
        length = float(np.mean(model.leg_length_home))
        # Jacobians are compared dimensionless: lengths in units of the leg length.
        row_scale = np.array([1 / length] * 3 + [1.0] * 3)
        col_scale = np.where(REVOLUTE_WEIGHT > 0, 1.0, length)
        jacobian_scale = row_scale[:, None] * col_scale              # D_r J D_c
        inverse_scale = 1.0 / jacobian_scale.T                       # D_c⁻¹ J⁻¹ D_r⁻¹
        twist_scale = np.array([1.0] * 3 + [1 / length] * 3)
        lengths = np.array([model.base_offset, model.platform_offset, *model.stroke])
        arrays = {'base_frames': model.base_frames, 'base_points': model.base_points,
                  'platform_frames': model.platform_frames,
                  'platform_points': model.platform_points, 'q_home': model.q_home,
                  'com_local': com_local, 'jacobian_scale': jacobian_scale,
                  'inverse_scale': inverse_scale, 'twist_scale': twist_scale,
                  'lengths': lengths}
        self.geometry = checked(LegGeometry(**{name: np.ascontiguousarray(value, dtype=float)
                                               for name, value in arrays.items()}))
        self._geometry_fields = fields(self.geometry)     # what the kernel takes
        self.warm = np.empty((N_LEGS, 6))              # the last solution
        self.info = np.zeros(INFO_SIZE)
        # The inverse leg Jacobians at home: a leg whose IK needs no step leaves its inverse
        # untouched, so the warm inverse must always hold a valid one (then the last one).
        self.home_inverse = np.empty((N_LEGS, 6, 6))
        self._run(self.model.home_position, np.eye(3), None, None, self.model.q_home.copy(),
                  self.home_inverse, False, True)
        self.warm_inverse = self.home_inverse.copy()
        self.reset()

    def reset(self):
        """Forget the warm start (the next IK starts from q_home)."""
        self.warm[:] = self.model.q_home
        self.warm_inverse[:] = self.home_inverse
        self.have_inverse = False

    def _run(self, position, rotation, twist, accel, q, jac_inv, have_inverse, motion_wanted):
        position = np.ascontiguousarray(position, dtype=float)
        rotation = np.ascontiguousarray(rotation, dtype=float)
        twist = np.zeros(6) if twist is None else np.ascontiguousarray(twist, dtype=float)
        accel = np.zeros(6) if accel is None else np.ascontiguousarray(accel, dtype=float)
        motion = LegMotion(np.zeros(MOTION_SIZE))
        status = kinematics_kernel(position, rotation, twist, accel, q, jac_inv, have_inverse,
                                   self._geometry_fields, motion_wanted, motion.values,
                                   self.info)
        if status != OK:
            raise_kinematics_error(status, self.info, self.model)
        motion.q[:] = q
        return motion

    def inverse(self, position, rotation, q_start=None):
        """
        Solve the inverse kinematics of every leg (paper Eq. 2).

        Newton–Raphson on the pose residual of every leg (paper Eq. 2).

        Starts at q_start, or else at the last solution, or else at q_home; converged when
        every leg's residual is ≤ IK_TOLERANCE (m, rad).  Returns (q, frame rotations, frame
        origins, iterations); raises KinematicsError naming the leg when a leg does not
        converge, converges to another branch or leaves the stroke limits.
        """
        warm = q_start is None
        q = (self.warm if warm else np.asarray(q_start, dtype=float)).copy()
        jac_inv = self.warm_inverse.copy()
        motion = self._run(position, rotation, None, None, q, jac_inv,
                           warm and self.have_inverse, False)
        if warm:
            self.warm[:], self.warm_inverse[:], self.have_inverse = q, jac_inv, True
        return q, motion.rotation, motion.origin, motion.ik_iterations

    def motion(self, position, rotation, twist, accel) -> LegMotion:
        """
        Solve IK, joint rates and accelerations and the link motion.

        IK, joint rates/accelerations and every link's motion for one platform state, or
        for N of them (leading axis N on every argument; each from q_home).

        position: O_P in B (3,); rotation: R of P in B (3, 3); twist: (v of O_P, ω) (6,);
        accel: (a of O_P, α) (6,), all in B.  On success the solution becomes the warm start
        of the next call (single setpoints only).
        """
        position = np.asarray(position, dtype=float)
        if position.ndim == 1:
            q, jac_inv = self.warm.copy(), self.warm_inverse.copy()
            motion = self._run(position, rotation, twist, accel, q, jac_inv,
                               self.have_inverse, True)
            self.warm[:], self.warm_inverse[:], self.have_inverse = q, jac_inv, True
            return motion
        rows = [self._run(position[k], rotation[k], twist[k], accel[k],
                          self.model.q_home.copy(), np.empty((N_LEGS, 6, 6)), False, True)
                for k in range(len(position))]
        return LegMotion(np.stack([row.values for row in rows]))
