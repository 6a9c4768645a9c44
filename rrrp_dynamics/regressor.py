"""
The compiled dynamics regressor: actuator forces = Y·π + f_0, by the linear structure.

The right-hand side b of the Newton–Euler system A·x = b (paper Eq. 21, newton_euler) is
linear in each body's ten parameters π_B = (m, m·c, the elements of I_O), written with the
inertia about the origin O of the body's frame (inertial_parameters).  In that frame, with
a = Rᵀ(a_O − g), ω, ω̇ in it too, a body's terms are::

    G   = m·a + ω̇ × (m c) + ω × (ω × (m c))              (Newton, Eq. 18)
    M_O = I_O ω̇ + ω × (I_O ω) + (m c) × a                 (Euler about O)

and, in B, the Newton rows take R·G, the Euler rows (about B's origin) R·M_O + r_O × R·G,
L3's axial row of ``exact`` (spec §5) Z_3·R·M_O, the last component of M_O.  The actuator
forces are a linear function of b, s = W·b, with W of the geometry alone: A is factorised
once a setpoint by the ``block`` solver's exact elimination (newton_euler.block_factor) and
``reduction`` gives W by the rows of b that a body fills (a leg's 25, the platform's 6; the
forces of a unit value in each).  A column of Y is W times the body's terms; f_0, the forces
of everything else, is W times the b that newton_euler.right_hand_side makes with the
chosen bodies' masses and inertias zero (the other bodies with the model's values, the
applied wrench): it does not depend on Y.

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
from .newton_euler import (block_factor, cross_add, joint_geometry, LEG_UNKNOWNS, lu_solve,
                           OVERFLOW, platform_rows, setpoint_motion)
from .system_layout import (ACCELERATION, ACCELERATION_STOP, ACTUATOR_BLOCK,
                            AXIAL_FROM_BODY, AXIAL_INTO_BODY, AXIAL_LINK, axial_row, euler_row,
                            GRAVITY, GRAVITY_STOP, JOINT_BLOCKS, LEG_BODIES, LEG_LINKS,
                            link_body, motion_views, newton_row, PLATFORM_BLOCK,
                            PLATFORM_EULER_ROWS, PLATFORM_NEWTON_ROWS, POSITION, POSITION_STOP,
                            TWIST_STOP)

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
def body_terms(rot, origin, omega, omega_dot, acceleration, gravity, terms, local, kw, frame):
    """
    Fill terms (BODY_TERMS, BODY_PARAMETERS): one body's terms of b per unit parameter.

    Rows: R·G (3), R·M_O + r_O × R·G (3, about B's origin), the last component of M_O (the
    axial moment about the frame's Z); columns m, mx, my, mz, Ixx, Iyy, Izz, Ixy, Ixz, Iyz
    (module docstring).  rot, origin: the body's frame in B; omega, omega_dot, acceleration
    (of origin), gravity in B; local (6, BODY_PARAMETERS), kw (3, 6), frame (3, 3): work
    arrays (a kernel's allocation costs more than these few products).
    """
    a, w, wd = frame[0], frame[1], frame[2]
    for k in range(3):                      # into the body's frame: Rᵀ·
        a[k] = (rot[0, k] * (acceleration[0] - gravity[0])
                + rot[1, k] * (acceleration[1] - gravity[1])
                + rot[2, k] * (acceleration[2] - gravity[2]))
        w[k] = rot[0, k] * omega[0] + rot[1, k] * omega[1] + rot[2, k] * omega[2]
        wd[k] = rot[0, k] * omega_dot[0] + rot[1, k] * omega_dot[1] + rot[2, k] * omega_dot[2]
    local[:, :] = 0.0                       # G, M_O in the body's frame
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
    kw[:, :] = 0.0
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
def leg_reduction(origins, axes, newton, euler, axial, exact, g, h, rho):
    """
    Set rho = the right-hand side ρ of one leg's reduced system R z = ρ of its rows of b.

    newton, euler (LEG_BODIES, 3): the leg's Newton and Euler rows of b, axial its axial row
    (``exact``); origins, axes: the leg's joint_origins, joint_axes; g, h: work arrays
    (JOINT_BLOCKS, 3), (LEG_BODIES, 3).  newton_euler.block_apply's steps for one leg, up
    to the solve with R (see block_factor there).
    """
    for c in range(3):
        g[PLATFORM_BLOCK, c] = 0.0
    for body in range(LEG_BODIES - 1, -1, -1):   # g_k = Σ_{bodies ≥ k} Newton terms
        for c in range(3):
            g[body, c] = g[body + 1, c] + newton[body, c]
    for body in range(LEG_BODIES):               # h_b = N_b − r_b × g_b + r_(b+1) × g_(b+1)
        for c in range(3):
            h[body, c] = euler[body, c]
        cross_add(origins[body], g[body], -1.0, h[body])
        cross_add(origins[body + 1], g[body + 1], 1.0, h[body])
    if exact:                                    # τ_4jz: −Z_4 τ_4jz in L_s, +Z_4 τ_4jz in L4
        for c in range(3):
            h[AXIAL_FROM_BODY, c] -= axial * axes[ACTUATOR_BLOCK, c, 2]
            h[AXIAL_INTO_BODY, c] += axial * axes[ACTUATOR_BLOCK, c, 2]
    t0 = t1 = 0.0
    for body in range(LEG_BODIES - 1, -1, -1):
        axes_in, axes_out = axes[body], axes[body + 1]
        v0 = h[body, 0] + axes_out[0, 0] * t0 + axes_out[0, 1] * t1
        v1 = h[body, 1] + axes_out[1, 0] * t0 + axes_out[1, 1] * t1
        v2 = h[body, 2] + axes_out[2, 0] * t0 + axes_out[2, 1] * t1
        rho[body] = -(axes_in[0, 2] * v0 + axes_in[1, 2] * v1 + axes_in[2, 2] * v2)
        t0 = axes_in[0, 0] * v0 + axes_in[1, 0] * v1 + axes_in[2, 0] * v2
        t1 = axes_in[0, 1] * v0 + axes_in[1, 1] * v1 + axes_in[2, 1] * v2
    rho[LEG_BODIES] = -(axes[ACTUATOR_BLOCK, 0, 2] * g[ACTUATOR_BLOCK, 0]
                        + axes[ACTUATOR_BLOCK, 1, 2] * g[ACTUATOR_BLOCK, 1]
                        + axes[ACTUATOR_BLOCK, 2, 2] * g[ACTUATOR_BLOCK, 2])


@njit(**_INNER)
def reduction(joint_origins, joint_axes, leg_lu, leg_pivots, leg_n, platform_lu,
              platform_pivots, exact, newton_map, euler_map, axial_map, platform_map):
    """
    Fill the maps from the rows of b to the actuator forces s at a factorised A.

    s = S⁻¹·(b_platform − Σ_j P_j R_j⁻¹ ρ_j) (block_factor): platform_map (6, 6) = S⁻¹ over
    the platform's Newton then Euler rows; for leg j, C_j = −S⁻¹ P_j R_j⁻¹ (6×5) times ρ_j
    of each unit row gives newton_map[j, body, c] (6,), euler_map[j, body, c], axial_map[j]:
    the forces of a unit value in that row.
    """
    unit, column = np.empty(N_LEGS), np.empty(N_LEGS)
    for r in range(N_LEGS):                      # S⁻¹ by columns
        for c in range(N_LEGS):
            unit[c] = 1.0 if c == r else 0.0
        lu_solve(platform_lu, platform_pivots, unit)
        for c in range(N_LEGS):
            platform_map[c, r] = unit[c]
    gain = np.empty((LEG_UNKNOWNS, N_LEGS))      # C_j, by columns
    z = np.empty(LEG_UNKNOWNS)
    newton, euler = np.zeros((LEG_BODIES, 3)), np.zeros((LEG_BODIES, 3))
    g, h, rho = np.empty((JOINT_BLOCKS, 3)), np.empty((LEG_BODIES, 3)), np.empty(LEG_UNKNOWNS)
    for j in range(N_LEGS):
        for i in range(LEG_UNKNOWNS):
            for k in range(LEG_UNKNOWNS):
                z[k] = 1.0 if k == i else 0.0
            lu_solve(leg_lu[j], leg_pivots[j], z)
            column[:] = 0.0
            platform_rows(joint_origins[j, PLATFORM_BLOCK], joint_axes[j, PLATFORM_BLOCK], z,
                          column)
            for out in range(N_LEGS):
                total = 0.0
                for c in range(N_LEGS):
                    total -= platform_map[out, c] * column[c]
                gain[i, out] = total
        origins, axes = joint_origins[j], joint_axes[j]
        for body in range(LEG_BODIES):
            for c in range(3):
                newton[body, c] = 1.0
                leg_reduction(origins, axes, newton, euler, 0.0, exact, g, h, rho)
                apply_gain(gain, rho, newton_map[j, body, c])
                newton[body, c] = 0.0
                euler[body, c] = 1.0
                leg_reduction(origins, axes, newton, euler, 0.0, exact, g, h, rho)
                apply_gain(gain, rho, euler_map[j, body, c])
                euler[body, c] = 0.0
        if exact:
            leg_reduction(origins, axes, newton, euler, 1.0, exact, g, h, rho)
            apply_gain(gain, rho, axial_map[j])
        else:
            axial_map[j, :] = 0.0


@njit(**_INNER)
def apply_gain(gain, rho, out):
    """Set out = C·ρ (gain: C by columns, (LEG_UNKNOWNS, 6))."""
    for c in range(N_LEGS):
        out[c] = 0.0
    for i in range(LEG_UNKNOWNS):
        value = rho[i]
        if value != 0.0:
            for c in range(N_LEGS):
                out[c] += gain[i, c] * value


@njit(**_INNER)
def add_body(matrix, first_row, first_column, newton, euler, axial, terms, with_axial):
    """Add a body's columns: matrix rows += the maps (6 a row of b) times its terms."""
    for out in range(N_LEGS):
        n0, n1, n2 = newton[0, out], newton[1, out], newton[2, out]
        e0, e1, e2 = euler[0, out], euler[1, out], euler[2, out]
        a = axial[out] if with_axial else 0.0
        row = matrix[first_row + out]
        for k in range(BODY_PARAMETERS):
            row[first_column + k] += (n0 * terms[0, k] + n1 * terms[1, k] + n2 * terms[2, k]
                                      + e0 * terms[3, k] + e1 * terms[4, k]
                                      + e2 * terms[5, k] + a * terms[AXIAL_TERM, k])


@njit(**_INNER)
def setpoint_regressor(inputs, orientation_kind, model, stream, payload_column, links_column,
                       out, motion, work, matrix, first_row, offset, info):
    """
    Fill one setpoint's rows of the regressor and f_0; returns a status code.

    ``setpoint_motion`` with the model of the unchosen bodies (the chosen ones massless)
    validates the inputs, solves the IK and the link motion and leaves that model's b; the
    block elimination of A, factorised once, gives the maps from
    the rows of b to the forces (``reduction``), which give f_0 of that b and the columns of
    the bodies' terms (module docstring).  matrix rows first_row…first_row + 5, columns from
    payload_column (MP's 10) and links_column (L1…L5's 50), NO_COLUMNS: not wanted; they
    are added to (zeros before).  work: the maps and body_terms' arrays (``regressor_rows``).
    """
    newton_map, euler_map, axial_map, platform_map, local, kw, frame, rotation = work
    status = setpoint_motion(inputs, orientation_kind, model, stream, out, motion, rotation,
                             info)
    if status != OK:
        return status
    rot, org, body_twist, body_twist_rate = motion[3], motion[4], motion[5], motion[6]
    exact, rhs = model.exact, stream.rhs
    joint_geometry(rot, org, stream.joint_origins, stream.joint_axes)
    status = block_factor(stream.joint_origins, stream.joint_axes, stream.leg_lu,
                          stream.leg_pivots, stream.leg_n, stream.platform_lu,
                          stream.platform_pivots)
    if status != OK:
        return status
    reduction(stream.joint_origins, stream.joint_axes, stream.leg_lu, stream.leg_pivots,
              stream.leg_n, stream.platform_lu, stream.platform_pivots, exact, newton_map,
              euler_map, axial_map, platform_map)
    for i in range(N_LEGS):                       # f_0 = the maps · b of the rest
        total = 0.0
        for c in range(3):
            total += (platform_map[i, c] * rhs[PLATFORM_NEWTON_ROWS + c]
                      + platform_map[i, 3 + c] * rhs[PLATFORM_EULER_ROWS + c])
        for j in range(N_LEGS):
            for body in range(LEG_BODIES):
                for c in range(3):
                    total += (newton_map[j, body, c, i] * rhs[newton_row(body, j, c)]
                              + euler_map[j, body, c, i] * rhs[euler_row(body, j, c)])
            if exact:
                total += axial_map[j, i] * rhs[axial_row(j)]
        if not math.isfinite(total):
            return OVERFLOW
        offset[i] = total
    gravity = inputs[GRAVITY:GRAVITY_STOP]
    terms = np.empty((BODY_TERMS, BODY_PARAMETERS))
    if payload_column != NO_COLUMNS:
        angular = TWIST_STOP - ANGULAR                     # (v, ω), (a, α): ω, α last
        body_terms(rotation, inputs[POSITION:POSITION_STOP], inputs[angular:TWIST_STOP],
                   inputs[ACCELERATION_STOP - ANGULAR:ACCELERATION_STOP],
                   inputs[ACCELERATION:ACCELERATION_STOP - ANGULAR], gravity, terms, local,
                   kw, frame)
        add_body(matrix, first_row, payload_column, platform_map[:, :3].T,
                 platform_map[:, 3:].T, axial_map[0], terms, False)
    if links_column != NO_COLUMNS:
        acceleration = np.empty(3)
        for j in range(N_LEGS):
            for link in range(LEG_LINKS):
                body = link_body(link)
                point_acceleration(body_twist[j, link], body_twist_rate[j, link], org[j, 5],
                                   org[j, link], acceleration)
                body_terms(rot[j, link], org[j, link], body_twist[j, link, 3:],
                           body_twist_rate[j, link, 3:], acceleration, gravity, terms, local,
                           kw, frame)
                add_body(matrix, first_row, links_column + BODY_PARAMETERS * link,
                         newton_map[j, body], euler_map[j, body], axial_map[j], terms,
                         exact and link == AXIAL_LINK)
    for i in range(N_LEGS):                       # a finite b, yet terms too large
        for value in matrix[first_row + i]:
            if not math.isfinite(value):
                return OVERFLOW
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
    q̈4 of every leg: ACTUATOR_Q…); model_fields: the model of the unchosen bodies.
    stats[0] = rows done; stops at the first row that fails and returns its status (figures
    in info), else OK.
    """
    model, stream = model_arrays(model_fields), stream_state(stream_fields)
    motion = motion_views(out)
    q, qd, qdd = motion[0], motion[1], motion[2]
    work = (np.empty((N_LEGS, LEG_BODIES, 3, N_LEGS)), np.empty((N_LEGS, LEG_BODIES, 3, N_LEGS)),
            np.empty((N_LEGS, N_LEGS)), np.empty((N_LEGS, N_LEGS)),
            np.empty((6, BODY_PARAMETERS)), np.empty((3, 6)), np.empty((3, 3)),
            np.empty((3, 3)))
    stats[0] = 0
    for row in range(start, stop):
        status = setpoint_regressor(inputs[row], orientation_kind, model, stream,
                                    payload_column, links_column, out, motion, work,
                                    matrix, N_LEGS * row, offset[row], info)
        if status != OK:
            return status
        for j in range(N_LEGS):
            actuator[row, ACTUATOR_Q, j] = q[j, ACTUATED_JOINT]
            actuator[row, ACTUATOR_QD, j] = qd[j, ACTUATED_JOINT]
            actuator[row, ACTUATOR_QDD, j] = qdd[j, ACTUATED_JOINT]
        stats[0] += 1
    return OK
