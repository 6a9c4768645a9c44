"""
The compiled dynamics regressor: actuator forces = Y·π + f_0, column by column.

The right-hand side b of the Newton–Euler system A·x = b (paper Eq. 21, newton_euler) is
linear in each body's ten parameters π_B = (m, m·c, the elements of I_O), written with the
inertia about the origin O of the body's frame (inertial_parameters).  In that frame, with
a = Rᵀ(a_O − g), ω, ω̇ in it too, a body's terms are::

    G   = m·a + ω̇ × (m c) + ω × (ω × (m c))              (Newton, Eq. 18)
    M_O = I_O ω̇ + ω × (I_O ω) + (m c) × a                 (Euler about O)

and, in B, the Newton rows take R·G, the Euler rows (about B's origin) R·M_O + r_O × R·G,
L3's axial row of ``exact`` (spec §5) Z_3·R·M_O, the last component of M_O.  A's inverse is
linear, so the actuator forces of one unit parameter are those of its column of b: the
``block`` solver's exact elimination of A (newton_euler.block_factor, once a setpoint)
applied to it.  f_0, the forces of everything else, is the same elimination applied to the
b that newton_euler.right_hand_side makes with the chosen bodies' masses and inertias zero
(the other bodies with the model's values, the applied wrench): it does not depend on Y.

The entry ``regressor_rows`` runs over rows of an input table (system_layout's INPUT_FIELDS)
as one stream (the IK warm-started along it, as ``newton_euler.solve_rows``).

Core (no ROS): imports ``kernel_state``, ``kinematics``, ``model``, ``newton_euler``,
``system_layout``; numba.
"""
import math

from numba import njit, types
import numpy as np

from .kernel_cache import INNER_OPTIONS
from .kernel_state import fields, model_arrays, ModelArrays, prototype, signature, \
    stream_state, StreamState
from .kinematics import ACTUATED_JOINT, entry, OK
from .model import N_LEGS
from .newton_euler import (block_apply, block_factor, joint_geometry, NEEDS_FACTORISATION,
                           OVERFLOW, rotation_from_inputs, setpoint)
from .system_layout import (ACCELERATION, ACCELERATION_STOP, ACTUATOR_BLOCK, AXIAL_LINK,
                            axial_row, euler_row, force_column, GRAVITY, GRAVITY_STOP,
                            LEG_LINKS, link_body, motion_views, newton_row,
                            PLATFORM_EULER_ROWS, PLATFORM_NEWTON_ROWS, POSITION, POSITION_STOP,
                            STATS_SIZE, TWIST_STOP)

_INNER = INNER_OPTIONS
#: The parameters of one body (inertial_parameters.BODY_PARAMETERS) and the rows of its
#: terms: G (3), the Euler rows about B's origin (3), the axial moment about Z (1).
BODY_PARAMETERS = 10
BODY_TERMS = 7
AXIAL_TERM = 6
#: ``regressor_rows``' actuator table: q4, q̇4, q̈4 of every leg, a row each.
ACTUATOR_Q, ACTUATOR_QD, ACTUATOR_QDD = 0, 1, 2
ACTUATOR_ROWS = 3
#: The angular part of a twist or its rate: its last three.
ANGULAR = 3
#: A block of columns that is not wanted.
NO_COLUMNS = -1


@njit(**_INNER)
def point_acceleration(twist, twist_rate, reference, point, out):
    """Set out = the acceleration of a point of a body whose twist is referred to reference."""
    # v̇ + ω̇ × r + ω × (v + ω × r), r = point − reference (kinematics.leg_rates' form).
    r0, r1, r2 = point[0] - reference[0], point[1] - reference[1], point[2] - reference[2]
    w0, w1, w2 = twist[3], twist[4], twist[5]
    d0, d1, d2 = twist_rate[3], twist_rate[4], twist_rate[5]
    v0 = twist[0] + w1 * r2 - w2 * r1
    v1 = twist[1] + w2 * r0 - w0 * r2
    v2 = twist[2] + w0 * r1 - w1 * r0
    out[0] = twist_rate[0] + d1 * r2 - d2 * r1 + w1 * v2 - w2 * v1
    out[1] = twist_rate[1] + d2 * r0 - d0 * r2 + w2 * v0 - w0 * v2
    out[2] = twist_rate[2] + d0 * r1 - d1 * r0 + w0 * v1 - w1 * v0


@njit(**_INNER)
def body_terms(rot, origin, omega, omega_dot, acceleration, gravity, terms):
    """
    Fill terms (BODY_TERMS, BODY_PARAMETERS): one body's terms of b per unit parameter.

    Rows: R·G (3), R·M_O + r_O × R·G (3, about B's origin), the last component of M_O (the
    axial moment about the frame's Z); columns m, mx, my, mz, Ixx, Iyy, Izz, Ixy, Ixz, Iyz
    (module docstring).  rot, origin: the body's frame in B; omega, omega_dot, acceleration
    (of origin), gravity in B.
    """
    a, w, wd = np.empty(3), np.empty(3), np.empty(3)
    for k in range(3):                      # into the body's frame: Rᵀ·
        a[k] = (rot[0, k] * (acceleration[0] - gravity[0])
                + rot[1, k] * (acceleration[1] - gravity[1])
                + rot[2, k] * (acceleration[2] - gravity[2]))
        w[k] = rot[0, k] * omega[0] + rot[1, k] * omega[1] + rot[2, k] * omega[2]
        wd[k] = rot[0, k] * omega_dot[0] + rot[1, k] * omega_dot[1] + rot[2, k] * omega_dot[2]
    local = np.zeros((6, BODY_PARAMETERS))  # G, M_O in the body's frame
    ww = w[0] * w[0] + w[1] * w[1] + w[2] * w[2]
    for c in range(3):
        local[c, 0] = a[c]                  # G = m a
    for k in range(3):                      # G += ω̇ × h + ω × (ω × h);  M_O += h × a
        for c in range(3):
            local[c, 1 + k] = w[c] * w[k] - (ww if c == k else 0.0)
        local[(k + 1) % 3, 1 + k] += wd[(k + 2) % 3]          # ω̇ × e_k
        local[(k + 2) % 3, 1 + k] -= wd[(k + 1) % 3]
        local[3 + (k + 1) % 3, 1 + k] -= a[(k + 2) % 3]       # e_k × a
        local[3 + (k + 2) % 3, 1 + k] += a[(k + 1) % 3]
    # M_O += I_O ω̇ + ω × (I_O ω): I v = K(v)·(Ixx, Iyy, Izz, Ixy, Ixz, Iyz).
    kw = np.zeros((3, 6))
    kw[0, 0], kw[1, 1], kw[2, 2] = w[0], w[1], w[2]
    kw[0, 3], kw[1, 3] = w[1], w[0]
    kw[0, 4], kw[2, 4] = w[2], w[0]
    kw[1, 5], kw[2, 5] = w[2], w[1]
    for col in range(6):
        local[3, 4 + col] = w[1] * kw[2, col] - w[2] * kw[1, col]
        local[4, 4 + col] = w[2] * kw[0, col] - w[0] * kw[2, col]
        local[5, 4 + col] = w[0] * kw[1, col] - w[1] * kw[0, col]
    local[3, 4] += wd[0]
    local[4, 5] += wd[1]
    local[5, 6] += wd[2]
    local[3, 7] += wd[1]
    local[4, 7] += wd[0]
    local[3, 8] += wd[2]
    local[5, 8] += wd[0]
    local[4, 9] += wd[2]
    local[5, 9] += wd[1]
    for col in range(BODY_PARAMETERS):
        for c in range(3):                  # back into B
            terms[c, col] = (rot[c, 0] * local[0, col] + rot[c, 1] * local[1, col]
                             + rot[c, 2] * local[2, col])
            terms[3 + c, col] = (rot[c, 0] * local[3, col] + rot[c, 1] * local[4, col]
                                 + rot[c, 2] * local[5, col])
        g0, g1, g2 = terms[0, col], terms[1, col], terms[2, col]
        terms[3, col] += origin[1] * g2 - origin[2] * g1         # r_O × R·G
        terms[4, col] += origin[2] * g0 - origin[0] * g2
        terms[5, col] += origin[0] * g1 - origin[1] * g0
        terms[AXIAL_TERM, col] = local[5, col]


@njit(**_INNER)
def actuator_forces(x, rot, forces):
    """Set forces = f_4jz = f_4j·Z_4j of a solution x (newton_euler.finish's)."""
    for j in range(N_LEGS):
        forces[j] = (x[force_column(ACTUATOR_BLOCK, j, 0)] * rot[j, ACTUATED_JOINT, 0, 2]
                     + x[force_column(ACTUATOR_BLOCK, j, 1)] * rot[j, ACTUATED_JOINT, 1, 2]
                     + x[force_column(ACTUATOR_BLOCK, j, 2)] * rot[j, ACTUATED_JOINT, 2, 2])


@njit(**_INNER)
def setpoint_regressor(inputs, orientation_kind, model, stream, payload_column, links_column,
                       out, motion, matrix, first_row, offset, info):
    """
    Fill one setpoint's rows of the regressor and f_0; returns a status code.

    ``newton_euler.setpoint`` with the model of the unchosen bodies (the chosen ones massless)
    and the ``direct`` solver validates the inputs, solves the IK and the link motion and
    leaves that model's b; the block elimination of A then gives f_0 of it and the forces of
    every column's b (module docstring).  matrix rows first_row…first_row + 5, columns from
    payload_column (MP's 10) and links_column (L1…L5's 50), NO_COLUMNS: not wanted.
    """
    status = setpoint(inputs, orientation_kind, model, stream, out, motion,
                      np.zeros(STATS_SIZE), info)
    if status != OK and status != NEEDS_FACTORISATION:
        return status
    rot, org, body_twist, body_twist_rate = motion[3], motion[4], motion[5], motion[6]
    exact = model.exact
    preconditioner = (stream.joint_origins, stream.joint_axes, stream.leg_lu, stream.leg_pivots,
                      stream.leg_n, stream.platform_lu, stream.platform_pivots)
    joint_geometry(rot, org, stream.joint_origins, stream.joint_axes)
    status = block_factor(*preconditioner)
    if status != OK:
        return status
    size = len(stream.rhs)
    x, column, forces = np.empty(size), np.empty(size), np.empty(N_LEGS)
    block_apply(*preconditioner, exact, stream.rhs, x)
    actuator_forces(x, rot, forces)
    for j in range(N_LEGS):
        offset[j] = forces[j]
        if not math.isfinite(forces[j]):
            return OVERFLOW
    gravity = inputs[GRAVITY:GRAVITY_STOP]
    terms = np.empty((BODY_TERMS, BODY_PARAMETERS))
    acceleration = np.empty(3)
    if payload_column != NO_COLUMNS:
        rotation = np.empty((3, 3))
        rotation_from_inputs(inputs, orientation_kind, rotation, info)
        angular = TWIST_STOP - ANGULAR                     # (v, ω), (a, α): ω, α last
        body_terms(rotation, inputs[POSITION:POSITION_STOP], inputs[angular:TWIST_STOP],
                   inputs[ACCELERATION_STOP - ANGULAR:ACCELERATION_STOP],
                   inputs[ACCELERATION:ACCELERATION_STOP - ANGULAR], gravity, terms)
        for k in range(BODY_PARAMETERS):
            column[:] = 0.0
            for c in range(3):
                column[PLATFORM_NEWTON_ROWS + c] = terms[c, k]
                column[PLATFORM_EULER_ROWS + c] = terms[3 + c, k]
            block_apply(*preconditioner, exact, column, x)
            actuator_forces(x, rot, forces)
            for j in range(N_LEGS):
                matrix[first_row + j, payload_column + k] = forces[j]
    if links_column != NO_COLUMNS:
        leg_terms = np.empty((N_LEGS, BODY_TERMS, BODY_PARAMETERS))
        for link in range(LEG_LINKS):
            body = link_body(link)
            for j in range(N_LEGS):
                point_acceleration(body_twist[j, link], body_twist_rate[j, link], org[j, 5],
                                   org[j, link], acceleration)
                body_terms(rot[j, link], org[j, link], body_twist[j, link, 3:],
                           body_twist_rate[j, link, 3:], acceleration, gravity, leg_terms[j])
            for k in range(BODY_PARAMETERS):
                column[:] = 0.0
                for j in range(N_LEGS):
                    for c in range(3):
                        column[newton_row(body, j, c)] = leg_terms[j, c, k]
                        column[euler_row(body, j, c)] = leg_terms[j, 3 + c, k]
                    if exact and link == AXIAL_LINK:
                        column[axial_row(j)] = leg_terms[j, AXIAL_TERM, k]
                block_apply(*preconditioner, exact, column, x)
                actuator_forces(x, rot, forces)
                for j in range(N_LEGS):
                    matrix[first_row + j, links_column + BODY_PARAMETERS * link + k] = forces[j]
    return OK


_TABLE, _STACK, _VECTOR = np.empty((0, 0)), np.empty((0, 0, 0)), np.empty(0)
_MODEL, _STREAM = fields(prototype(ModelArrays)), fields(prototype(StreamState))


@entry(signature(types.int64, _TABLE, 0, _MODEL, _STREAM, 0, 0, 0, 0, _TABLE, _TABLE, _STACK,
                 _VECTOR, _VECTOR, _VECTOR), nogil=True)
def regressor_rows(inputs, orientation_kind, model_fields, stream_fields, start, stop,
                   payload_column, links_column, matrix, offset, actuator, out, stats, info):
    """
    Run ``setpoint_regressor`` over the rows start:stop of a table, as one stream.

    Row i of inputs fills the rows 6·i … 6·i + 5 of matrix (leg j: 6·i + j) in the columns
    of payload_column and links_column, offset[i] (f_0 of its legs) and actuator[i] (q4, q̇4,
    q̈4 of every leg: ACTUATOR_Q…); model_fields: the model of the unchosen bodies with the
    ``direct`` solver.  stats[0] = rows done; stops at the first row that fails and returns
    its status (figures in info), else OK.
    """
    model, stream = model_arrays(model_fields), stream_state(stream_fields)
    motion = motion_views(out)
    q, qd, qdd = motion[0], motion[1], motion[2]
    stats[0] = 0
    for row in range(start, stop):
        status = setpoint_regressor(inputs[row], orientation_kind, model, stream,
                                    payload_column, links_column, out, motion, matrix,
                                    N_LEGS * row, offset[row], info)
        if status != OK:
            return status
        for j in range(N_LEGS):
            actuator[row, ACTUATOR_Q, j] = q[j, ACTUATED_JOINT]
            actuator[row, ACTUATOR_QD, j] = qd[j, ACTUATED_JOINT]
            actuator[row, ACTUATOR_QDD, j] = qdd[j, ACTUATED_JOINT]
        stats[0] += 1
    return OK
