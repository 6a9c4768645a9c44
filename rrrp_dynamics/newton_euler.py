"""
The compiled hot path: Newton–Euler system (paper Eqs. 14–24, spec §5) and its solvers.

The unknowns are the joint forces f_ij and moments τ_ij (all in B) of the joints
i ∈ {1, 2, 4, 5, 6} of every leg (paper Eq. 23), then, in the ``exact`` formulation, the
screw's axial moments τ_4jz; the equations are the Newton and Euler equations of the leg
bodies and of the platform (Eq. 21), in ``exact`` with L3's axial moment balance (spec §5).
Their numbering, and that of the input vector, is ``system_layout``'s.  The kernels take
the model and a stream as named tuples (``kernel_state``).

A·x = b (Eq. 24) has a fixed sparsity pattern (CSC, ``system_layout.sparsity_pattern``); a
setpoint refills its values.  The solvers:

- ``gmres``: left-preconditioned GMRES (Saad, Alg. 9.4) warm-started from the extrapolation
  of the last three solutions; the preconditioner M is the exact inverse of a recent A by
  block elimination (``block_factor``/``block_apply``), refactorised when it has aged.
- ``block``: the same block elimination at this A (exact).
- ``direct``: the kernel stops after the assembly and ``dynamics`` factorises A with
  scipy's sparse LU, then ``complete_setpoint`` finishes.

Errors leave the kernels as status codes (below) with figures in ``info``; ``dynamics``
raises the typed errors from them.

Core (no ROS): imports ``kernel_cache``, ``kernel_state``, ``kinematics``, ``model``,
``rotation``, ``system_layout``; numba.
"""
import math

from numba import njit, types
import numpy as np

from .kernel_cache import INNER_OPTIONS
from .kernel_state import (fields, model_arrays, ModelArrays, prototype, signature,
                           stream_state, StreamState)
from .kinematics import (ACTUATED_JOINT, copy_into, entry, OK, setpoint_kinematics,
                         within_extrapolation_limit)
from .model import N_LEGS
from .rotation import QUATERNION_NORM_TOLERANCE, unit_quaternion_to_matrix
from .system_layout import (ACCELERATION, ACCELERATION_STOP, ACTUATOR_BLOCK, axial_column,
                            AXIAL_FROM_BODY, AXIAL_INTO_BODY, AXIAL_LINK, axial_row, axis_value,
                            euler_row, FINITE_FIELDS, force_column, GRAVITY, GRAVITY_STOP,
                            JOINT_BLOCKS, JOINT_FRAMES, LEG_BODIES, LEG_LINKS, link_body,
                            moment_column, MOTION_Q, MOTION_Q_STOP, motion_views, newton_row,
                            ONE_VALUE, ORIENTATION, ORIENTATION_STOP, origin_value, OUT_FORCES,
                            OUT_X, PLATFORM_BLOCK, PLATFORM_EULER_ROWS, PLATFORM_NEWTON_ROWS,
                            POSITION, POSITION_STOP, ROW_FORCES, ROW_ITERATIONS, ROW_Q, ROW_QD,
                            ROW_QDD, ROW_RESIDUAL, STAT_ITERATIONS, STAT_RESIDUAL, STAT_ROWS,
                            TWIST, TWIST_STOP, VALUE_SIZE, WRENCH, WRENCH_STOP)

# Status codes beyond the kinematics' (1–6).
NON_FINITE = 10                 # info[0]: input field (system_layout.FINITE_FIELDS)
NON_FINITE_QUATERNION = 11
BAD_QUATERNION = 12             # info[1]: its norm
NON_FINITE_MATRIX = 13
BAD_ROTATION = 14
OVERFLOW = 20                   # b is not finite
SOLVER_NOT_CONVERGED = 21       # info[1]: relative residual
LEG_BLOCK_SINGULAR = 22
PLATFORM_BLOCK_SINGULAR = 23
FORCE_LIMIT = 24                # info[0]: leg, info[1]: force
NEEDS_FACTORISATION = 100       # solver ``direct``: A and b are ready for scipy

GMRES, DIRECT, BLOCK = 0, 1, 2
#: Unknowns of a leg left by the block elimination: f_6 and (τ_6x, τ_6y) (block_factor).
LEG_UNKNOWNS = 5
#: The preconditioner is refactorised at the current A once GMRES has needed this many
#: iterations beyond the fewest since the last refactorisation, in total.
PRECONDITIONER_EXCESS_ITERATIONS = 4
GMRES_MAX_ITERATIONS = 60
# counters (int64) of a stream: solutions in the history, preconditioner valid, fewest and
# excess iterations since its factorisation, factorisations so far, warm inverse Jacobians,
# IK solutions in the joint history.
HISTORY, PRECONDITIONED, FEWEST, EXCESS, FACTORISATIONS, HAVE_INVERSE, Q_HISTORY = range(7)
COUNTERS = 8

_INNER = INNER_OPTIONS


# ----- assembly ------------------------------------------------------------------------
@njit(**_INNER)
def rotation_from_inputs(inputs, orientation_kind, rotation, info):
    """Validate the inputs (finite; a unit quaternion or a proper rotation) and fill R."""
    for field in range(len(FINITE_FIELDS)):
        start, stop = FINITE_FIELDS[field]
        for k in range(start, stop):              # each value: a sum of finite ones overflows
            if not math.isfinite(inputs[k]):
                info[0] = field
                return NON_FINITE
    if orientation_kind == 0:
        x, y, z, w = (inputs[ORIENTATION], inputs[ORIENTATION + 1], inputs[ORIENTATION + 2],
                      inputs[ORIENTATION + 3])
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z) and math.isfinite(w)):
            return NON_FINITE_QUATERNION
        norm = math.sqrt(x * x + y * y + z * z + w * w)
        if not abs(norm - 1.0) <= QUATERNION_NORM_TOLERANCE:
            info[1] = norm
            return BAD_QUATERNION
        unit_quaternion_to_matrix(x / norm, y / norm, z / norm, w / norm, rotation)
        return OK
    for k in range(ORIENTATION, ORIENTATION_STOP):
        if not math.isfinite(inputs[k]):
            return NON_FINITE_MATRIX
    for a in range(3):
        for b in range(3):
            rotation[a, b] = inputs[ORIENTATION + 3 * a + b]
    for a in range(3):                                    # RᵀR = I and det R > 0
        for b in range(3):
            gram = (rotation[0, a] * rotation[0, b] + rotation[1, a] * rotation[1, b]
                    + rotation[2, a] * rotation[2, b])
            if abs(gram - (1.0 if a == b else 0.0)) > 1e-6:
                return BAD_ROTATION
    if np.linalg.det(rotation) < 0:
        return BAD_ROTATION
    return OK


@njit(**_INNER)
def euler_term(rot, inertia, omega, omega_dot, out):
    """
    Set out = I ω̇ + ω × I ω in B, I = R I_body Rᵀ (= d/dt(I ω), Eq. 14).

    inertia: I_body, the full symmetric inertia matrix about the centre of mass in the
    body's own frame, whose rotation in B is rot.  Computed in that frame (ω_b = Rᵀω):
    R (I_body ω̇_b + ω_b × I_body ω_b).
    """
    w0 = rot[0, 0] * omega[0] + rot[1, 0] * omega[1] + rot[2, 0] * omega[2]
    w1 = rot[0, 1] * omega[0] + rot[1, 1] * omega[1] + rot[2, 1] * omega[2]
    w2 = rot[0, 2] * omega[0] + rot[1, 2] * omega[1] + rot[2, 2] * omega[2]
    wd0 = rot[0, 0] * omega_dot[0] + rot[1, 0] * omega_dot[1] + rot[2, 0] * omega_dot[2]
    wd1 = rot[0, 1] * omega_dot[0] + rot[1, 1] * omega_dot[1] + rot[2, 1] * omega_dot[2]
    wd2 = rot[0, 2] * omega_dot[0] + rot[1, 2] * omega_dot[1] + rot[2, 2] * omega_dot[2]
    # The six elements of the symmetric matrix, each read once.
    xx, yy, zz = inertia[0, 0], inertia[1, 1], inertia[2, 2]
    xy, xz, yz = inertia[0, 1], inertia[0, 2], inertia[1, 2]
    iw0 = xx * w0 + xy * w1 + xz * w2
    iw1 = xy * w0 + yy * w1 + yz * w2
    iw2 = xz * w0 + yz * w1 + zz * w2
    local0 = xx * wd0 + xy * wd1 + xz * wd2 + w1 * iw2 - w2 * iw1
    local1 = xy * wd0 + yy * wd1 + yz * wd2 + w2 * iw0 - w0 * iw2
    local2 = xz * wd0 + yz * wd1 + zz * wd2 + w0 * iw1 - w1 * iw0
    for a in range(3):
        out[a] = rot[a, 0] * local0 + rot[a, 1] * local1 + rot[a, 2] * local2


@njit(**_INNER)
def cross_add(a, b, scale, out):
    """Add scale·(a × b) to out."""
    out[0] += scale * (a[1] * b[2] - a[2] * b[1])
    out[1] += scale * (a[2] * b[0] - a[0] * b[2])
    out[2] += scale * (a[0] * b[1] - a[1] * b[0])


@njit(**_INNER)
def right_hand_side(position, rotation, twist, accel, wrench, gravity, mass, inertia,
                    platform_mass, platform_com, platform_inertia, rot, org, body_twist,
                    body_twist_rate, com, com_acceleration, exact, b):
    """
    Fill b of Eq. 21: inertial and gravity terms of every body, the applied wrench.

    mass (5,) and inertia (5, 3, 3) of L1…L5 (each matrix about the centre of mass, in the
    link's frame), the platform's mass, centre of mass (3,) and inertia matrix (3, 3) in P.
    """
    inertial, euler, moment = np.empty(3), np.empty(3), np.empty(3)
    lever = np.empty(3)
    for j in range(N_LEGS):
        for body in range(LEG_BODIES):
            for c in range(3):
                b[newton_row(body, j, c)] = 0.0
                b[euler_row(body, j, c)] = 0.0
        for link in range(LEG_LINKS):
            body = link_body(link)                               # L2 and L3 form L_s
            # Newton term G = m (p̈_C − g) (Eq. 18), Euler term N = I ω̇ + ω × I ω (Eq. 14).
            for c in range(3):
                inertial[c] = mass[link] * (com_acceleration[j, link, c] - gravity[c])
            euler_term(rot[j, link], inertia[link], body_twist[j, link, 3:],
                       body_twist_rate[j, link, 3:], euler)
            for c in range(3):                                   # about O_B: N + r̃_B,C·G
                moment[c] = euler[c]
            cross_add(com[j, link], inertial, 1.0, moment)
            for c in range(3):
                b[newton_row(body, j, c)] += inertial[c]
                b[euler_row(body, j, c)] += moment[c]
            if exact and link == AXIAL_LINK:     # L3 alone about O_3, along Z_3 (spec §5)
                for c in range(3):
                    lever[c] = com[j, link, c] - org[j, link, c]
                cross_add(lever, inertial, 1.0, euler)
                b[axial_row(j)] = (rot[j, link, 0, 2] * euler[0] + rot[j, link, 1, 2] * euler[1]
                                   + rot[j, link, 2, 2] * euler[2])
    # Platform (Eqs. 8, 20): p̈_CMP = p̈ + ω̇ × c + ω × (ω × c), c = R·c_MP.
    w, alpha = twist[3:], accel[3:]
    c_mp, w_c, mp_inertial, mp_euler = np.empty(3), np.zeros(3), np.empty(3), np.empty(3)
    for a in range(3):
        c_mp[a] = (rotation[a, 0] * platform_com[0] + rotation[a, 1] * platform_com[1]
                   + rotation[a, 2] * platform_com[2])
    cross_add(w, c_mp, 1.0, w_c)
    for a in range(3):
        mp_inertial[a] = accel[a] - gravity[a]
    cross_add(alpha, c_mp, 1.0, mp_inertial)
    cross_add(w, w_c, 1.0, mp_inertial)
    for a in range(3):
        mp_inertial[a] *= platform_mass
        b[PLATFORM_NEWTON_ROWS + a] = mp_inertial[a] - wrench[a]
    euler_term(rotation, platform_inertia, w, alpha, mp_euler)
    for a in range(3):
        lever[a] = position[a] + c_mp[a]
        mp_euler[a] -= wrench[3 + a]
    cross_add(lever, mp_inertial, 1.0, mp_euler)
    cross_add(position, wrench[:3], -1.0, mp_euler)
    for a in range(3):
        b[PLATFORM_EULER_ROWS + a] = mp_euler[a]


@njit(**_INNER)
def assemble(rot, org, src, sign, data):
    """
    Fill the values of A (Eq. 22) in the CSC order of the pattern.

    The values of A (Eq. 22) in the CSC order of the pattern: data[e] = sign[e]·value
    [src[e]] with the value vector [1, r_ij (6·5·3), R_ij (6·5·9)] of the joints
    (system_layout).
    """
    values = np.empty(VALUE_SIZE)
    values[ONE_VALUE] = 1.0
    for j in range(N_LEGS):
        for k in range(JOINT_BLOCKS):
            frame = JOINT_FRAMES[k]
            for c in range(3):
                values[origin_value(j, k, c)] = org[j, frame, c]
                for axis in range(3):
                    values[axis_value(j, k, c, axis)] = rot[j, frame, c, axis]
    for e in range(len(data)):
        data[e] = sign[e] * values[src[e]]


@njit(**_INNER)
def multiply(indptr, indices, data, x, out):
    """Set out = A·x for A in CSC form."""
    out[:] = 0.0
    for col in range(len(indptr) - 1):
        value = x[col]
        for e in range(indptr[col], indptr[col + 1]):
            out[indices[e]] += data[e] * value


@njit(**_INNER)
def relative_residual(indptr, indices, data, x, rhs, b_norm):
    """‖A·x − b‖ / ‖b‖."""
    product = np.empty(len(rhs))
    multiply(indptr, indices, data, x, product)
    total = 0.0
    for i in range(len(rhs)):
        total += (product[i] - rhs[i]) ** 2
    return math.sqrt(total) / b_norm


# ----- block elimination (the exact solver, and GMRES's preconditioner) ------------------
@njit(**_INNER)
def lu_factor(a, pivots):
    """LU with partial pivoting in place (LAPACK getrf's layout); False if singular."""
    n = a.shape[0]
    for col in range(n):
        pivot, size = col, abs(a[col, col])
        for r in range(col + 1, n):
            if abs(a[r, col]) > size:
                pivot, size = r, abs(a[r, col])
        pivots[col] = pivot
        if not (size > 0.0 and size < math.inf):
            return False
        if pivot != col:
            for c in range(n):
                a[col, c], a[pivot, c] = a[pivot, c], a[col, c]
        inverse = 1.0 / a[col, col]
        for r in range(col + 1, n):
            a[r, col] *= inverse
            factor = a[r, col]
            if factor != 0.0:
                for c in range(col + 1, n):
                    a[r, c] -= factor * a[col, c]
    return True


@njit(**_INNER)
def lu_solve(lu, pivots, v):
    """Set v = A⁻¹·v with the factors of lu_factor."""
    n = lu.shape[0]
    for i in range(n):
        p = pivots[i]
        if p != i:
            v[i], v[p] = v[p], v[i]
    for i in range(n):
        total = v[i]
        for k in range(i):
            total -= lu[i, k] * v[k]
        v[i] = total
    for i in range(n - 1, -1, -1):
        total = v[i]
        for k in range(i + 1, n):
            total -= lu[i, k] * v[k]
        v[i] = total / lu[i, i]


@njit(**_INNER)
def joint_geometry(rot, org, joint_origins, joint_axes):
    """r_k and R_k of the five joints that carry unknowns, for the block elimination."""
    for j in range(N_LEGS):             # element by element: slice copies cost more
        for k in range(JOINT_BLOCKS):
            frame = JOINT_FRAMES[k]
            for c in range(3):
                joint_origins[j, k, c] = org[j, frame, c]
                for axis in range(3):
                    joint_axes[j, k, c, axis] = rot[j, frame, c, axis]


@njit(**_INNER)
def platform_rows(r6, axes6, z, out):
    """
    Add one leg's terms of the platform's six rows.

    out += the platform's six rows of one leg's reduced unknowns z = (f_6, t_6):
    (f_6, r_6 × f_6 + X_6 t_6x + Y_6 t_6y).
    """
    for c in range(3):
        out[c] += z[c]
        out[3 + c] += axes6[c, 0] * z[3] + axes6[c, 1] * z[4]
    out[3] += r6[1] * z[2] - r6[2] * z[1]
    out[4] += r6[2] * z[0] - r6[0] * z[2]
    out[5] += r6[0] * z[1] - r6[1] * z[0]


@njit(**_INNER)
def project(axes, v, axis):
    """Return the component of v along column axis (0: X, 1: Y, 2: Z) of a joint frame."""
    return axes[0, axis] * v[0] + axes[1, axis] * v[1] + axes[2, axis] * v[2]


@njit(**_INNER)
def block_factor(joint_origins, joint_axes, leg_lu, leg_pivots, leg_n, platform_lu,
                 platform_pivots):
    """
    Factorise the block elimination of A at this geometry.

    Factorise the block elimination of A at this geometry; returns a status.

    The Newton rows chain the joint forces of a leg: f_k = f_6 + g_k with g_k the sum of
    the Newton terms of the bodies from joint k to the platform.  Indexing the joints
    k = 0…4 (joints 1, 2, 4, 5, 6) and the bodies b = 0…3 (between joints b and b + 1), the
    Euler rows of body b then read d_b × f_6 + T_b t_b − T_(b+1) t_(b+1) = h_b, with
    d_b = r_b − r_(b+1), T_k = (X_k Y_k) and t_k = (τ_kx, τ_ky).  T_k has orthonormal
    columns and Z_k is normal to both, so body b gives t_b = T_bᵀ v_b and Z_b·v_b = 0 with
    v_b = h_b − d_b × f_6 + T_(b+1) t_(b+1).  Eliminated from the platform joint inwards,
    every t_b is affine in z = (f_6, t_(k=4)); the four rows Z_b·v_b = 0 and the screw's
    Z·f_6 = s − Z·g (Z, g of joint 4) are a 5×5 system R z = ρ (leg_lu: far less to
    factorise than the 13×13 system of the whole leg), solved by u + s·n,
    n = R⁻¹ e_5 (leg_n).  The platform's six rows are then a 6×6 system S for the six
    actuator forces s.
    """
    platform_lu[:, :] = 0.0
    column = np.zeros(6)
    gain = np.empty((3, 5))                    # ∂v_b/∂z
    moment_gain = np.empty((2, 5))             # ∂t_(b+1)/∂z, then ∂t_b/∂z
    for j in range(N_LEGS):
        reduced = leg_lu[j]
        for axis in range(2):                  # t_6 = (z_3, z_4)
            for col in range(LEG_UNKNOWNS):
                moment_gain[axis, col] = 1.0 if col == 3 + axis else 0.0
        for body in range(LEG_BODIES - 1, -1, -1):
            axes_in, axes_out = joint_axes[j, body], joint_axes[j, body + 1]
            for c in range(3):                 # T_(b+1) ∂t_(b+1)/∂z
                for col in range(LEG_UNKNOWNS):
                    gain[c, col] = (axes_out[c, 0] * moment_gain[0, col]
                                    + axes_out[c, 1] * moment_gain[1, col])
            r_in, r_out = joint_origins[j, body], joint_origins[j, body + 1]
            d0, d1, d2 = r_in[0] - r_out[0], r_in[1] - r_out[1], r_in[2] - r_out[2]
            gain[0, 1] += d2                   # − d_b × f_6
            gain[0, 2] -= d1
            gain[1, 0] -= d2
            gain[1, 2] += d0
            gain[2, 0] += d1
            gain[2, 1] -= d0
            for col in range(LEG_UNKNOWNS):
                g0, g1, g2 = gain[0, col], gain[1, col], gain[2, col]
                for axis in range(3):          # Z_b·v_b = 0; t_b = T_bᵀ v_b
                    value = axes_in[0, axis] * g0 + axes_in[1, axis] * g1 + axes_in[2, axis] * g2
                    if axis == 2:
                        reduced[body, col] = value
                    else:
                        moment_gain[axis, col] = value
        for col in range(LEG_UNKNOWNS):        # Z_4·f_6 (= s − Z_4·g_4)
            reduced[4, col] = joint_axes[j, ACTUATOR_BLOCK, col, 2] if col < 3 else 0.0
        if not lu_factor(reduced, leg_pivots[j]):
            return LEG_BLOCK_SINGULAR
        leg_n[j, :] = 0.0
        leg_n[j, 4] = 1.0
        lu_solve(reduced, leg_pivots[j], leg_n[j])
        column[:] = 0.0
        platform_rows(joint_origins[j, PLATFORM_BLOCK], joint_axes[j, PLATFORM_BLOCK],
                      leg_n[j], column)
        for c in range(6):
            platform_lu[c, j] = column[c]
    if not lu_factor(platform_lu, platform_pivots):
        return PLATFORM_BLOCK_SINGULAR
    return OK


@njit(**_INNER)
def block_apply(joint_origins, joint_axes, leg_lu, leg_pivots, leg_n, platform_lu,
                platform_pivots, exact, rhs, x):
    """Set x = A⁻¹·rhs for the A that block_factor factorised (see there)."""
    z = np.empty((N_LEGS, LEG_UNKNOWNS))
    g = np.zeros((N_LEGS, JOINT_BLOCKS, 3))
    h = np.empty((N_LEGS, LEG_BODIES, 3))
    target = np.zeros(6)
    axial = np.zeros(N_LEGS)
    v = np.empty(3)
    for j in range(N_LEGS):
        for body in range(LEG_BODIES - 1, -1, -1):   # g_k = Σ_{bodies ≥ k} Newton terms
            for c in range(3):
                g[j, body, c] = g[j, body + 1, c] + rhs[newton_row(body, j, c)]
        for body in range(LEG_BODIES):         # h_b = N_b − r_b × g_b + r_(b+1) × g_(b+1)
            for c in range(3):
                h[j, body, c] = rhs[euler_row(body, j, c)]
            cross_add(joint_origins[j, body], g[j, body], -1.0, h[j, body])
            cross_add(joint_origins[j, body + 1], g[j, body + 1], 1.0, h[j, body])
        z4 = joint_axes[j, ACTUATOR_BLOCK, :, 2]
        if exact:                              # τ_4jz: −Z_4 τ_4jz in L_s, +Z_4 τ_4jz in L4
            axial[j] = -rhs[axial_row(j)]
            for c in range(3):
                h[j, AXIAL_FROM_BODY, c] += axial[j] * z4[c]
                h[j, AXIAL_INTO_BODY, c] -= axial[j] * z4[c]
        t0 = t1 = 0.0                          # ρ: v_b and t_b at z = 0, inwards
        for body in range(LEG_BODIES - 1, -1, -1):
            axes_in, axes_out = joint_axes[j, body], joint_axes[j, body + 1]
            for c in range(3):
                v[c] = h[j, body, c] + axes_out[c, 0] * t0 + axes_out[c, 1] * t1
            z[j, body] = -project(axes_in, v, 2)
            t0, t1 = project(axes_in, v, 0), project(axes_in, v, 1)
        z[j, 4] = -(z4[0] * g[j, ACTUATOR_BLOCK, 0] + z4[1] * g[j, ACTUATOR_BLOCK, 1]
                    + z4[2] * g[j, ACTUATOR_BLOCK, 2])
        lu_solve(leg_lu[j], leg_pivots[j], z[j])
        platform_rows(joint_origins[j, PLATFORM_BLOCK], joint_axes[j, PLATFORM_BLOCK], z[j],
                      target)
    for c in range(3):                         # S s = b_platform − Σ platform(u_j)
        target[c] = rhs[PLATFORM_NEWTON_ROWS + c] - target[c]
        target[3 + c] = rhs[PLATFORM_EULER_ROWS + c] - target[3 + c]
    lu_solve(platform_lu, platform_pivots, target)
    for j in range(N_LEGS):
        s = target[j]
        for i in range(LEG_UNKNOWNS):          # z = u + s n
            z[j, i] += s * leg_n[j, i]
        for k in range(JOINT_BLOCKS):          # f_k = f_6 + g_k
            for c in range(3):
                x[force_column(k, j, c)] = z[j, c] + g[j, k, c]
        t0, t1 = z[j, 3], z[j, 4]              # t_6, then t_b = T_bᵀ v_b inwards
        x[moment_column(PLATFORM_BLOCK, j, 0)] = t0
        x[moment_column(PLATFORM_BLOCK, j, 1)] = t1
        for body in range(LEG_BODIES - 1, -1, -1):
            axes_in, axes_out = joint_axes[j, body], joint_axes[j, body + 1]
            r_in, r_out = joint_origins[j, body], joint_origins[j, body + 1]
            for c in range(3):
                v[c] = h[j, body, c] + axes_out[c, 0] * t0 + axes_out[c, 1] * t1
            d0, d1, d2 = r_in[0] - r_out[0], r_in[1] - r_out[1], r_in[2] - r_out[2]
            f0, f1, f2 = z[j, 0], z[j, 1], z[j, 2]
            v[0] -= d1 * f2 - d2 * f1          # − d_b × f_6
            v[1] -= d2 * f0 - d0 * f2
            v[2] -= d0 * f1 - d1 * f0
            t0, t1 = project(axes_in, v, 0), project(axes_in, v, 1)
            x[moment_column(body, j, 0)] = t0
            x[moment_column(body, j, 1)] = t1
        if exact:
            x[axial_column(j)] = axial[j]


# ----- GMRES -----------------------------------------------------------------------------


@njit(**_INNER)
def gmres(indptr, indices, data, rhs, x0, joint_origins, joint_axes, leg_lu, leg_pivots,
          leg_n, platform_lu, platform_pivots, exact, rtol, max_iterations, x):
    """
    Left-preconditioned GMRES, one cycle (Saad, Alg. 9.4).

    Left-preconditioned GMRES (Saad, *Iterative Methods*, Alg. 9.4), one cycle of at
    most ``max_iterations``: x = x0 + V·y minimises ‖M(b − A x)‖ over the Krylov space of
    M·A, with M the block elimination that block_factor factorised.  With M ≈ A⁻¹ that
    preconditioned residual estimates the error x − x*, which is what is asked to be small:
    the true residual of this badly scaled A (forces next to moments) says less.  Classical
    Gram–Schmidt with one reorthogonalisation, Givens rotations on the Hessenberg matrix;
    starts from 0 instead when x0 is worse than that.  Returns (iterations, converged:
    ‖M(b − A x)‖ ≤ rtol·‖x0‖ by the Arnoldi estimate, or ≤ rtol·‖M b‖ from 0).

    Vector operations are loops: an array expression allocates a temporary each time.
    """
    n = len(rhs)
    residual, w = np.empty(n), np.empty(n)
    multiply(indptr, indices, data, x0, residual)
    b_norm, r_norm = 0.0, 0.0
    for i in range(n):
        residual[i] = rhs[i] - residual[i]
        b_norm += rhs[i] ** 2
        r_norm += residual[i] ** 2
    from_zero = not r_norm < b_norm                           # x0 is worse than 0
    for i in range(n):
        x[i] = 0.0 if from_zero else x0[i]
        if from_zero:
            residual[i] = rhs[i]
    block_apply(joint_origins, joint_axes, leg_lu, leg_pivots, leg_n, platform_lu,
                platform_pivots, exact, residual, w)
    beta = math.sqrt(np.dot(w, w))
    start_norm = math.sqrt(np.dot(x, x))
    tolerance = rtol * (start_norm if start_norm > 0.0 else beta)
    if beta <= tolerance:
        return 0, True
    basis = np.empty((max_iterations + 1, n))                 # V (rows)
    for i in range(n):
        basis[0, i] = w[i] / beta
    triangle = np.empty((max_iterations, max_iterations))     # R of H = QR, by columns
    cosines, sines = np.empty(max_iterations), np.empty(max_iterations)
    g = np.zeros(max_iterations + 1)                          # Qᵀ·β e_1
    g[0] = beta
    h, correction = np.empty(max_iterations), np.empty(max_iterations)
    k = 0
    converged = False
    while True:
        multiply(indptr, indices, data, basis[k], residual)   # w = M·A·v_k
        block_apply(joint_origins, joint_axes, leg_lu, leg_pivots, leg_n, platform_lu,
                    platform_pivots, exact, residual, w)
        for sweep in range(2):                                # CGS, then reorthogonalise
            coefficients = h if sweep == 0 else correction
            for i in range(k + 1):
                coefficients[i] = np.dot(basis[i], w)
            for i in range(k + 1):
                coefficient = coefficients[i]
                for e in range(n):
                    w[e] -= coefficient * basis[i, e]
        column = triangle[:, k]
        for i in range(k + 1):
            column[i] = h[i] + correction[i]
        h_next = math.sqrt(np.dot(w, w))
        for i in range(k):                                    # earlier Givens rotations
            c, s = cosines[i], sines[i]
            column[i], column[i + 1] = c * column[i] + s * column[i + 1], \
                -s * column[i] + c * column[i + 1]
        radius = math.hypot(column[k], h_next)
        c, s = column[k] / radius, h_next / radius
        cosines[k], sines[k] = c, s
        column[k] = radius
        g[k + 1] = -s * g[k]
        g[k] *= c
        k += 1
        converged = abs(g[k]) <= tolerance or h_next == 0.0
        if converged or k == max_iterations:
            break
        for e in range(n):
            basis[k, e] = w[e] / h_next
    for j in range(k - 1, -1, -1):                            # R y = g: back-substitute
        g[j] /= triangle[j, j]
        for i in range(j):
            g[i] -= triangle[i, j] * g[j]
    for j in range(k):
        for e in range(n):
            x[e] += g[j] * basis[j, e]
    return k, converged


# ----- one setpoint ----------------------------------------------------------------------
@njit(**_INNER)
def warm_start(history, count, x0):
    """
    Extrapolate the last solutions into x0 for GMRES.

    x0 for GMRES: the quadratic extrapolation of the last three solutions (a stream of
    setpoints changes smoothly), else the linear one of two, else the last, else 0.
    """
    for i in range(len(x0)):
        if count == 3:
            x0[i] = 3.0 * (history[2, i] - history[1, i]) + history[0, i]
        elif count == 2:
            x0[i] = 2.0 * history[1, i] - history[0, i]
        elif count == 1:
            x0[i] = history[0, i]
        else:
            x0[i] = 0.0


@njit(**_INNER)
def remember(history, count, values):
    """
    Append values to the last solutions in history.

    Append values to the count last solutions in history (at most three, the oldest
    first; ``warm_start`` extrapolates them); returns the new count.  Element by element: a
    copy within history would need a temporary.
    """
    if count == 3:
        for i in range(len(values)):
            history[0, i], history[1, i], history[2, i] = history[1, i], history[2, i], values[i]
        return 3
    for i in range(len(values)):
        history[count, i] = values[i]
    return count + 1


@njit(**_INNER)
def leg_friction(viscous, coulomb, velocity, qd4):
    """Return a leg's friction force F_v·q̇4 + F_c·tanh(q̇4/v_c) (model.leg_friction's twin)."""
    if coulomb == 0.0:                          # no Coulomb term: no tanh
        return viscous * qd4
    return viscous * qd4 + coulomb * math.tanh(qd4 / velocity)


@njit(**_INNER)
def finish(x, b_norm, residual, iterations, rot, qd, settings, viscous, coulomb, velocity,
           counters, history, forces, stats, info):
    """
    Check the residual, keep x, compute and bound the actuator forces.

    Check the true residual, keep x as a warm start, the actuator forces f_4jz =
    f_4j·Z_4j (paper Eq. 27) plus the legs' friction at q̇4 of the motion (qd, (6, 6);
    viscous, coulomb, velocity: ModelArrays.leg_*), and the plausibility bound on that
    total (settings: rtol, max_actuator_force); returns a status.  Every path of a setpoint
    ends here: the one place the friction is added; x stays the rigid body's.
    """
    rtol, max_force = settings[0], settings[1]
    stats[STAT_ITERATIONS], stats[STAT_RESIDUAL] = iterations, residual
    if not residual <= rtol:
        counters[HISTORY] = 0
        counters[PRECONDITIONED] = 0
        info[1] = residual
        return SOLVER_NOT_CONVERGED
    if b_norm:
        counters[HISTORY] = remember(history, counters[HISTORY], x)
    for j in range(N_LEGS):
        forces[j] = (x[force_column(ACTUATOR_BLOCK, j, 0)] * rot[j, ACTUATED_JOINT, 0, 2]
                     + x[force_column(ACTUATOR_BLOCK, j, 1)] * rot[j, ACTUATED_JOINT, 1, 2]
                     + x[force_column(ACTUATOR_BLOCK, j, 2)] * rot[j, ACTUATED_JOINT, 2, 2]
                     + leg_friction(viscous[j], coulomb[j], velocity[j],
                                    qd[j, ACTUATED_JOINT]))
    for j in range(N_LEGS):
        if not abs(forces[j]) <= max_force:
            info[0], info[1] = j, forces[j]
            return FORCE_LIMIT
    return OK


@njit(**_INNER)
def solve_gmres(indptr, indices, data, rhs, b_norm, exact, rtol, counters, history,
                joint_origins, joint_axes, leg_lu, leg_pivots, leg_n, platform_lu,
                platform_pivots, rot, org, x):
    """
    Solve with GMRES and the lagged block preconditioner.

    GMRES with the lagged block preconditioner: (status, iterations, residual).

    GMRES stops on its error estimate; the true residual is checked too.  The
    preconditioner is refactorised at this A when GMRES did not converge or missed the
    residual (and GMRES continues once), and at the next setpoint's A, before its solve,
    when it has aged: when the iterations beyond the fewest since the last refactorisation
    add up to PRECONDITIONER_EXCESS_ITERATIONS (an M of the A it preconditions leaves GMRES
    one iteration, where one of this A would still leave the next setpoint two or three).
    """
    if not counters[PRECONDITIONED]:
        status = refresh_preconditioner(rot, org, counters, joint_origins, joint_axes,
                                        leg_lu, leg_pivots, leg_n, platform_lu,
                                        platform_pivots)
        if status != OK:
            return status, 0, math.inf
    x0 = np.empty(len(rhs))
    warm_start(history, counters[HISTORY], x0)
    iterations = 0
    for attempt in range(2):                 # at most one refactorisation and retry
        count, converged = gmres(indptr, indices, data, rhs, x0, joint_origins, joint_axes,
                                 leg_lu, leg_pivots, leg_n, platform_lu, platform_pivots,
                                 exact, rtol * 1e-2, GMRES_MAX_ITERATIONS, x)
        iterations += count
        residual = relative_residual(indptr, indices, data, x, rhs, b_norm)
        good = converged and residual <= rtol
        counters[FEWEST] = min(counters[FEWEST], count)
        counters[EXCESS] += count - counters[FEWEST]
        if good:
            if counters[EXCESS] >= PRECONDITIONER_EXCESS_ITERATIONS:
                counters[PRECONDITIONED] = 0      # aged: refactorise at the next A
            break
        status = refresh_preconditioner(rot, org, counters, joint_origins, joint_axes,
                                        leg_lu, leg_pivots, leg_n, platform_lu,
                                        platform_pivots)
        if status != OK:
            return status, iterations, residual
        for i in range(len(x)):
            x0[i] = x[i]
    return OK, iterations, residual


@njit(**_INNER)
def refresh_preconditioner(rot, org, counters, joint_origins, joint_axes, leg_lu,
                           leg_pivots, leg_n, platform_lu, platform_pivots):
    """M = A⁻¹ of this A by block elimination; resets the ageing counters."""
    joint_geometry(rot, org, joint_origins, joint_axes)
    status = block_factor(joint_origins, joint_axes, leg_lu, leg_pivots, leg_n, platform_lu,
                          platform_pivots)
    counters[PRECONDITIONED] = 1 if status == OK else 0
    counters[FEWEST] = GMRES_MAX_ITERATIONS
    counters[EXCESS] = 0
    counters[FACTORISATIONS] += 1
    return status


@njit(**_INNER)
def setpoint_motion(inputs, orientation_kind, model, stream, out, motion, rotation, info):
    """
    Validate a setpoint, solve its IK and link motion, fill b of the model; returns a status.

    ``setpoint``'s steps up to b, also the regressor's (regressor.py): an entry that linked
    ``setpoint`` whole would compile GMRES a second time.  rotation: R of the platform (a
    work array).  The IK warm starts are described at ``setpoint``.
    """
    q_warm, inverse_warm, q_history = stream.q_warm, stream.inverse_warm, stream.q_history
    counters = stream.counters
    status = rotation_from_inputs(inputs, orientation_kind, rotation, info)
    if status != OK:
        return status
    position, twist = inputs[POSITION:POSITION_STOP], inputs[TWIST:TWIST_STOP]
    accel = inputs[ACCELERATION:ACCELERATION_STOP]
    wrench, gravity = inputs[WRENCH:WRENCH_STOP], inputs[GRAVITY:GRAVITY_STOP]
    (q, _, _, rot, org, body_twist, body_twist_rate, com, com_acceleration, _) = motion
    q_flat = out[MOTION_Q:MOTION_Q_STOP]                        # q of the motion, flat
    warm_start(q_history, counters[Q_HISTORY], q_flat)
    if not within_extrapolation_limit(q, q_warm):
        copy_into(q, q_warm)
    jac_inv = inverse_warm.copy()
    status = setpoint_kinematics(position, rotation, twist, accel, q, jac_inv,
                                 counters[HAVE_INVERSE] != 0, model.legs, True, motion, info)
    if status != OK:
        counters[Q_HISTORY] = 0
        return status
    counters[Q_HISTORY] = remember(q_history, counters[Q_HISTORY], q_flat)
    copy_into(q_warm, q)
    copy_into(inverse_warm, jac_inv)
    counters[HAVE_INVERSE] = 1
    right_hand_side(position, rotation, twist, accel, wrench, gravity, model.mass,
                    model.inertia, model.platform_mass, model.platform_com,
                    model.platform_inertia, rot, org, body_twist, body_twist_rate, com,
                    com_acceleration, model.exact, stream.rhs)
    return OK


@njit(**_INNER)
def setpoint(inputs, orientation_kind, model, stream, out, motion, stats, info):
    """
    Run the whole pipeline of one setpoint.

    The whole pipeline of one setpoint: inputs → IK → link motion → A, b → solve →
    actuator forces, into out = [motion (MOTION_LAYOUT), forces (6), x] (system_layout);
    model: ModelArrays, stream: StreamState (its arrays carry the warm starts); motion: the
    views ``motion_views(out)``, made once by the caller.  Returns a status code (OK, or the
    error with figures in info).

    The IK starts from the extrapolation of the last IK solutions (q_history, flat; as
    GMRES's x0) when that stays within IK_EXTRAPOLATION_LIMIT of the last one: along a
    stream it leaves a far smaller pose residual and saves one Newton step a leg; after a
    jump the IK starts from the last solution (q_warm).  A setpoint the kinematics refuses
    empties that history.
    """
    src, sign, indices, indptr = model.src, model.sign, model.indices, model.indptr
    exact, solver, settings = model.exact, model.solver, model.settings
    counters, history, data, rhs = stream.counters, stream.history, stream.data, stream.rhs
    joint_origins, joint_axes = stream.joint_origins, stream.joint_axes
    leg_lu, leg_pivots, leg_n = stream.leg_lu, stream.leg_pivots, stream.leg_n
    platform_lu, platform_pivots = stream.platform_lu, stream.platform_pivots
    status = setpoint_motion(inputs, orientation_kind, model, stream, out, motion,
                             np.empty((3, 3)), info)
    if status != OK:
        return status
    qd, rot, org = motion[1], motion[3], motion[4]
    forces, x = out[OUT_FORCES:OUT_X], out[OUT_X:]
    assemble(rot, org, src, sign, data)
    b_norm = math.sqrt(np.dot(rhs, rhs))
    rtol = settings[0]
    if b_norm == 0.0:
        x[:] = 0.0
        return finish(x, b_norm, 0.0, 0, rot, qd, settings, model.leg_viscous_friction,
                      model.leg_coulomb_friction, model.leg_coulomb_velocity, counters,
                      history, forces, stats, info)
    if not math.isfinite(b_norm):
        return OVERFLOW
    if solver == DIRECT:
        return NEEDS_FACTORISATION
    iterations, residual = 1, math.inf
    if solver == BLOCK:
        joint_geometry(rot, org, joint_origins, joint_axes)
        status = block_factor(joint_origins, joint_axes, leg_lu, leg_pivots, leg_n,
                              platform_lu, platform_pivots)
        counters[PRECONDITIONED] = 0
        if status == OK:
            block_apply(joint_origins, joint_axes, leg_lu, leg_pivots, leg_n, platform_lu,
                        platform_pivots, exact, rhs, x)
            residual = relative_residual(indptr, indices, data, x, rhs, b_norm)
    else:
        status, iterations, residual = solve_gmres(
            indptr, indices, data, rhs, b_norm, exact, rtol, counters, history, joint_origins,
            joint_axes, leg_lu, leg_pivots, leg_n, platform_lu, platform_pivots, rot, org, x)
    if status != OK:
        counters[HISTORY] = 0
        return status
    return finish(x, b_norm, residual, iterations, rot, qd, settings,
                  model.leg_viscous_friction, model.leg_coulomb_friction,
                  model.leg_coulomb_velocity, counters, history, forces, stats, info)


#: The argument types of the entry kernels: a table of rows, a vector, the states' fields.
_TABLE, _VECTOR = np.empty((0, 0)), np.empty(0)
_MODEL, _STREAM = fields(prototype(ModelArrays)), fields(prototype(StreamState))


# The one compiled entry that runs ``setpoint``: solve() calls it on one row, solve_batch on
# contiguous parts of a table from threads of its own (nogil).  A second entry linking
# ``setpoint`` would compile and optimise all of it a second time.
@entry(signature(types.int64, _TABLE, 0, _MODEL, _STREAM, 0, 0, _VECTOR, _VECTOR, _VECTOR,
                 _TABLE), nogil=True)
def solve_rows(inputs, orientation_kind, model_fields, stream_fields, start, stop, out, stats,
               info, rows):
    """
    Run the pipeline over the rows start:stop of a table, as one stream.

    ``setpoint`` on the rows start:stop of inputs in order, each warm-started by the one
    before (the stream's arrays carry the state), into out (the last row's motion, forces
    and x); the model and the stream come as their ``kernel_state.fields``.  When rows has
    rows (ROW_LAYOUT), each row's results are copied into its row there.  stats =
    [iterations, residual of the last row, rows done]; stops at the first row that fails
    and returns its status (its figures in info), else OK.
    """
    model, stream = model_arrays(model_fields), stream_state(stream_fields)
    motion = motion_views(out)
    q, qd, qdd = motion[0], motion[1], motion[2]
    forces = out[OUT_FORCES:OUT_X]
    keep = rows.shape[0] > 0
    stats[STAT_ROWS] = 0
    for row in range(start, stop):
        status = setpoint(inputs[row], orientation_kind, model, stream, out, motion, stats,
                          info)
        if status != OK:
            return status
        if keep:
            results = rows[row]
            copy_into(results[ROW_FORCES:ROW_Q], forces)
            copy_into(results[ROW_Q:ROW_QD], q)
            copy_into(results[ROW_QD:ROW_QDD], qd)
            copy_into(results[ROW_QDD:ROW_ITERATIONS], qdd)
            results[ROW_ITERATIONS] = stats[STAT_ITERATIONS]
            results[ROW_RESIDUAL] = stats[STAT_RESIDUAL]
        stats[STAT_ROWS] += 1
    return OK


@entry(signature(types.int64, _MODEL, _STREAM, _VECTOR, _VECTOR, _VECTOR))
def complete_setpoint(model_fields, stream_fields, out, stats, info):
    """``finish`` for the ``direct`` solver, after scipy's sparse LU put x into out."""
    model, stream = model_arrays(model_fields), stream_state(stream_fields)
    motion = motion_views(out)
    qd, rot = motion[1], motion[3]
    forces, x = out[OUT_FORCES:OUT_X], out[OUT_X:]
    rhs = stream.rhs
    b_norm = math.sqrt(np.dot(rhs, rhs))
    residual = relative_residual(model.indptr, model.indices, stream.data, x, rhs, b_norm)
    return finish(x, b_norm, residual, 1, rot, qd, model.settings, model.leg_viscous_friction,
                  model.leg_coulomb_friction, model.leg_coulomb_velocity, stream.counters,
                  stream.history, forces, stats, info)
