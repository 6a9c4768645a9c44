"""
Independent reference inverse dynamics of the 6-RR-RP-RR hexapod (test oracle).

Model: /work/shared/spec/model.md (frames, modified D-H table, joint points, links,
sign conventions, paper trajectory).  numpy + scipy only; it shares no code with the
package ``rrrp_dynamics`` and uses a different formulation:

* Inverse kinematics: each leg's loop closure  T_Bj . T_leg(q) = T_P . T_Pj  is solved
  by a plain Newton iteration, started on the branch of q_home.
* Body motion: the platform is moved along the path
      p(t) = p + v t + a t^2/2,        R(t) = exp([w t + alpha t^2/2]) R ,
  every body pose (L1..L5 of every leg, MP) is obtained from the IK at 7 times, and
  velocities / accelerations come from 7-point central finite differences (O(h^6)).
  No Newton-Euler velocity recursion is used anywhere.
* Dynamics: principle of virtual power with 6 unit virtual platform twists; the
  virtual body velocities and virtual actuator rates are finite differences of the IK
  as well.  Solve the resulting 6x6 linear system for the actuator forces.

All joints are ideal but the actuator joints' friction (below); L3 spins with joint 3, L4
moves with F_4j (same axes as F_3j), so this is the spec's **exact** formulation (equal to
the "paper" one when L3 I_zz = 0).

A link's 'inertia' is [Ixx, Iyy, Izz] (principal, axes of the link's frame) or the six
elements [Ixx, Iyy, Izz, Ixy, Ixz, Iyz] of the full symmetric matrix about the CoM in the
link's frame (Ixy = -integral of x y dm, as URDF's ixy).  The optional parameters
'leg_viscous_friction' F_v (N s/m), 'leg_coulomb_friction' F_c (N) and
'leg_coulomb_velocity' v_c (m/s) (each a number or six) add the friction the actuator must
overcome, F_v q4' + F_c tanh(q4'/v_c) at the finite-difference rate q4', to its force.
Run ``python reference_dynamics.py`` for the self-checks.
"""
import copy

import numpy as np

# ----------------------------------------------------------------------------------
# Parameters (spec sections 2-4)
# ----------------------------------------------------------------------------------
LINK_NAMES = ('L1', 'L2', 'L3', 'L4', 'L5')


#: Spec section 4, transcribed here on its own: link -> (mass, CoM in the link's frame,
#: principal inertias about the CoM).
SPEC_LINKS = (
    ('L1', 0.155, (0.005, 0.0, 0.0), (2.5e-5, 2.6e-5, 2.6e-5)),
    ('L2', 2.0, (0.0, -0.067, 0.0), (3.2e-3, 2.1e-3, 3.2e-3)),
    ('L3', 0.43, (0.0, 0.0, 0.133), (8.8e-4, 8.8e-4, 3.0e-5)),
    ('L4', 0.8, (0.0, 0.0, -0.066), (1.4e-3, 1.4e-3, 3.2e-5)),
    ('L5', 0.155, (-0.005, 0.0, 0.0), (2.5e-5, 2.6e-5, 2.6e-5)),
    ('MP', 3.5, (0.0, 0.0, -0.011), (2.5e-2, 2.5e-2, 4.8e-2)),
)


def spec_parameters():
    """Every parameter of spec sections 2-4, as a fresh (freely modifiable) dict."""
    return {
        'H_h': 0.027, 'H_p': 0.026, 'H': 0.295, 'r_b': 0.160, 'r_p': 0.125,
        'U_b': 0.010, 'U_p': 0.010, 'theta_b_deg': 96.0, 'theta_p_deg': 24.0,
        'links': {name: {'mass': mass, 'com': list(com), 'inertia': list(inertia)}
                  for name, mass, com, inertia in SPEC_LINKS},
    }


# ----------------------------------------------------------------------------------
# Small rotation helpers
# ----------------------------------------------------------------------------------
def skew(x):
    """[x] such that [x] y = x cross y."""
    return np.array([[0.0, -x[2], x[1]], [x[2], 0.0, -x[0]], [-x[1], x[0], 0.0]])


def vee(S):
    """Inverse of skew (of the skew-symmetric part of S)."""
    A = 0.5 * (S - S.T)
    return np.array([A[2, 1], A[0, 2], A[1, 0]])


def exp_so3(phi):
    """Rodrigues: exp([phi]) = I + sin(t)/t [phi] + (1-cos t)/t^2 [phi]^2, t = |phi|."""
    t = np.linalg.norm(phi)
    K = skew(phi)
    if t < 1e-8:                                   # series, exact to double precision
        return np.eye(3) + K + 0.5 * K @ K
    s2 = np.sin(0.5 * t) / (0.5 * t)               # (1 - cos t)/t^2 = s2^2 / 2
    return np.eye(3) + (np.sin(t) / t) * K + 0.5 * s2 * s2 * (K @ K)


def rot_x(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])


def rot_y(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1.0, 0], [-s, 0, c]])


def rot_z(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def homogeneous(R, p):
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, p
    return T


def mdh(alpha, a, theta, d):
    """
    Return the modified D-H transform RotX(alpha) . TransX(a) . RotZ(theta) . TransZ(d).

    Spec section 3.
    """
    ca, sa, ct, st = np.cos(alpha), np.sin(alpha), np.cos(theta), np.sin(theta)
    return np.array([[ct, -st, 0.0, a],
                     [st * ca, ct * ca, -sa, -sa * d],
                     [st * sa, ct * sa, ca, ca * d],
                     [0.0, 0.0, 0.0, 1.0]])


# ----------------------------------------------------------------------------------
# Geometry and kinematics of the legs
# ----------------------------------------------------------------------------------
def leg_geometry(params):
    """Per leg j = 1..6: dict with O_Bj (in B), O_Pj (in P), T_Bj (in B), T_Pj (in P)."""
    legs = []
    ez = np.array([0.0, 0.0, 1.0])
    for j in range(1, 7):
        k, s = (j - 1) // 2, (-1.0 if j % 2 else 1.0)
        phiB = np.radians(120.0 * k + s * params['theta_b_deg'] / 2.0)
        phiP = np.radians(120.0 * k + s * params['theta_p_deg'] / 2.0)
        OB = np.array([params['r_b'] * np.cos(phiB), params['r_b'] * np.sin(phiB), params['H_h']])
        OP = np.array([params['r_p'] * np.cos(phiP), params['r_p'] * np.sin(phiP), -params['H_p']])
        d = OP + np.array([0.0, 0.0, params['H']]) - OB        # O_Pj - O_Bj at home (R = I)
        L_home = np.linalg.norm(d)
        u = d / L_home
        zb = np.cross(ez, u)                                     # B_j: x = u, z = e_z x u
        zb /= np.linalg.norm(zb)
        zp = np.cross(u, ez)                                     # P_j: x = -u, z = u x e_z
        zp /= np.linalg.norm(zp)
        RB = np.column_stack([u, np.cross(zb, u), zb])
        RP = np.column_stack([-u, np.cross(zp, -u), zp])
        legs.append({'O_B': OB, 'O_P': OP, 'L_home': L_home,
                     'T_B': homogeneous(RB, OB), 'T_P': homogeneous(RP, OP)})
    return legs


def q_home(params):
    """q_home = (0, 90 deg, 0, L_home - U_b - U_p, -90 deg, 0) (same for every leg)."""
    L = leg_geometry(params)[0]['L_home']
    return np.array([0.0, np.pi / 2, 0.0, L - params['U_b'] - params['U_p'], -np.pi / 2, 0.0])


def leg_frames(params, T_B, q):
    """Frames F_0 = B_j, F_1 .. F_6 (= P_j) of one leg in B: T_Bj . T_1 ... T_i."""
    alpha = [0.0, np.pi / 2, np.pi / 2, 0.0, np.pi / 2, np.pi / 2]
    a = [0.0, params['U_b'], 0.0, 0.0, 0.0, -params['U_p']]
    theta = [q[0], q[1], q[2], 0.0, q[4], q[5]]
    d = [0.0, 0.0, 0.0, q[3], 0.0, 0.0]
    F = [T_B]
    for i in range(6):
        F.append(F[-1] @ mdh(alpha[i], a[i], theta[i], d[i]))
    return F


def _closure_error(F6, T_target):
    """6-vector (position error, small-angle rotation error) of F_6 relative to target."""
    dp = T_target[:3, 3] - F6[:3, 3]
    dr = vee(T_target[:3, :3] @ F6[:3, :3].T)       # = sin(angle) * axis of R_tgt R^T
    return np.concatenate([dp, dr])


def _solve_leg(params, T_B, T_target, q0, max_iter=60):
    """
    Newton on the loop closure of one leg.

    The Newton matrix is the geometric Jacobian of F_6 w.r.t. q (columns
    [Z_i x (O_6 - O_i); Z_i] for revolutes and [Z_4; 0] for the prismatic joint); it only
    steers the iteration - the converged q is defined by the closure residual alone.
    """
    q = np.array(q0, dtype=float)
    for _ in range(max_iter):
        F = leg_frames(params, T_B, q)
        e = _closure_error(F[6], T_target)
        J = np.zeros((6, 6))
        o6 = F[6][:3, 3]
        for i in range(6):
            z, o = F[i + 1][:3, 2], F[i + 1][:3, 3]
            J[:, i] = np.concatenate([z, np.zeros(3)]) if i == 3 else \
                np.concatenate([np.cross(z, o6 - o), z])
        dq = np.linalg.solve(J, e)
        q += dq
        if np.max(np.abs(dq)) < 1e-14:
            return q
    raise RuntimeError('reference IK did not converge (|dq| = %.3g)' % np.max(np.abs(dq)))


def reference_ik(params, p, R, q_guess=None):
    """
    Joint values q (6 legs x 6 joints: q1, q2, q3, q4, q5, q6) closing every leg loop.

    T_Bj . T_leg(q) = T_P . T_Pj, on the branch continuous with q_home (Newton from
    q_guess, default q_home).
    """
    TP = homogeneous(np.asarray(R, float), np.asarray(p, float))
    q0 = np.tile(q_home(params), (6, 1)) if q_guess is None else np.asarray(q_guess, float)
    return np.array([_solve_leg(params, g['T_B'], TP @ g['T_P'], q0[j])
                     for j, g in enumerate(leg_geometry(params))])


def closure_residual(params, p, R, q):
    """Return max |T_Bj T_leg(q) - T_P T_Pj| over legs and matrix entries."""
    TP = homogeneous(np.asarray(R, float), np.asarray(p, float))
    return max(np.max(np.abs(leg_frames(params, g['T_B'], q[j])[6] - TP @ g['T_P']))
               for j, g in enumerate(leg_geometry(params)))


# ----------------------------------------------------------------------------------
# Bodies: poses, and their motion by finite differences along a platform path
# ----------------------------------------------------------------------------------
BODY_NAMES = [(j, n) for j in range(1, 7) for n in LINK_NAMES] + [(0, 'MP')]


def body_poses(params, p, R, q):
    """
    Rotations (31,3,3) and CoM positions (31,3) in B of the 30 leg links and of MP.

    The order is leg 1 L1..L5, leg 2 L1..L5, ..., MP last.  Link L_ij moves with frame F_ij.
    """
    Rs, cs = [], []
    for j, g in enumerate(leg_geometry(params)):
        F = leg_frames(params, g['T_B'], q[j])
        for i, n in enumerate(LINK_NAMES):
            Ri, oi = F[i + 1][:3, :3], F[i + 1][:3, 3]
            Rs.append(Ri)
            cs.append(oi + Ri @ np.asarray(params['links'][n]['com'], float))   # r_C = O + R c
    Rs.append(np.asarray(R, float))
    cs.append(np.asarray(p, float) + R @ np.asarray(params['links']['MP']['com'], float))
    return np.array(Rs), np.array(cs)


# 7-point central-difference stencils, t = -3h .. 3h (truncation O(h^6))
D1 = np.array([-1.0, 9.0, -45.0, 0.0, 45.0, -9.0, 1.0]) / 60.0            # h   f'(0)
D2 = np.array([2.0, -27.0, 270.0, -490.0, 270.0, -27.0, 2.0]) / 180.0     # h^2 f''(0)


def path_pose(p, R, v, w, a, alpha, t):
    """
    Platform pose on the 2nd-order path through (p, R), velocity (v, w), accel. (a, alpha).

    p(t) = p + v t + a t^2/2,  R(t) = exp([phi(t)]) R with
    phi(t) = w t + alpha t^2/2.  The spatial angular velocity of exp([phi]) is
    J_l(phi) phi', J_l = I + [phi]/2 + O(phi^2), so at t = 0:
        omega = phi'(0) = w,   omega' = phi''(0) + (1/2) phi'(0) x phi'(0) = alpha.
    """
    return (p + v * t + 0.5 * a * t * t,
            exp_so3(w * t + 0.5 * alpha * t * t) @ R)


def body_motions(params, p, R, v, w, a, alpha, h, q_center):
    """
    Motion of all 31 bodies at t = 0 on path_pose(...), by 7-point FD with step h.

    Returns a dict with v_C, a_C, omega, omega_dot (31,3) and qd, qdd (6,6).
    """
    p, R, v, w, a, alpha = (np.asarray(x, float) for x in (p, R, v, w, a, alpha))
    Rs, cs, qs = [], [], []
    for t in h * np.arange(-3, 4):
        pt, Rt = path_pose(p, R, v, w, a, alpha, t)
        q = q_center if t == 0.0 else reference_ik(params, pt, Rt, q_center)
        Rb, cb = body_poses(params, pt, Rt, q)
        Rs.append(Rb)
        cs.append(cb)
        qs.append(q)
    Rs, cs, qs = np.array(Rs), np.array(cs), np.array(qs)

    def d1(X):                                               # first time derivative
        return np.tensordot(D1, X, axes=1) / h

    def d2(X):                                               # second time derivative
        return np.tensordot(D2, X, axes=1) / h ** 2

    R0, Rd, Rdd = Rs[3], d1(Rs), d2(Rs)
    # [omega] = R' R^T ;  d[omega]/dt = R'' R^T + R' R'^T   (both skew-symmetric)
    om = np.array([vee(Rd[b] @ R0[b].T) for b in range(len(R0))])
    omd = np.array([vee(Rdd[b] @ R0[b].T + Rd[b] @ Rd[b].T) for b in range(len(R0))])
    return {'v_C': d1(cs), 'a_C': d2(cs), 'omega': om, 'omega_dot': omd,
            'qd': d1(qs), 'qdd': d2(qs), 'R': R0}


def inertia_tensor(elements):
    """
    Return the 3x3 inertia matrix of a link's 'inertia' (3 principal moments or 6 elements).

    Written as the sum of the diagonal and the symmetric off-diagonal parts, each from its
    own unit matrices (the package builds it by index).
    """
    e = np.zeros(6)
    e[:len(elements)] = np.asarray(elements, float)
    if len(elements) not in (3, 6):
        raise ValueError('inertia: 3 or 6 elements')
    unit = np.eye(3)
    diagonal = sum(e[k] * np.outer(unit[k], unit[k]) for k in range(3))
    products = sum(e[3 + n] * (np.outer(unit[a], unit[b]) + np.outer(unit[b], unit[a]))
                   for n, (a, b) in enumerate(((0, 1), (0, 2), (1, 2))))
    return diagonal + products


def _body_inertial_data(params):
    """Masses (31,) and inertia matrices about the CoM in the body frames (31,3,3)."""
    m = np.array([params['links'][n]['mass'] for _, n in BODY_NAMES], float)
    I_body = np.array([inertia_tensor(params['links'][n]['inertia']) for _, n in BODY_NAMES])
    return m, I_body


def _per_leg(params, key, default):
    return np.broadcast_to(np.asarray(params.get(key, default), float), (6,))


def _tanh(x):
    """Return tanh(x) from exp: sign(x) (1 - e^(-2|x|)) / (1 + e^(-2|x|)) (no overflow)."""
    x = np.asarray(x, float)
    decay = np.exp(-2.0 * np.abs(x))
    return np.sign(x) * (1.0 - decay) / (1.0 + decay)


def leg_friction_forces(params, qd4):
    """Friction the actuators overcome at the joint rates qd4 (6,): F_v q4' + F_c tanh(q4'/v_c)."""
    viscous = _per_leg(params, 'leg_viscous_friction', 0.0)
    coulomb = _per_leg(params, 'leg_coulomb_friction', 0.0)
    velocity = _per_leg(params, 'leg_coulomb_velocity', 1e-3)
    return np.array([viscous[j] * qd4[j] + coulomb[j] * _tanh(qd4[j] / velocity[j])
                     for j in range(6)])


# ----------------------------------------------------------------------------------
# Inverse dynamics by virtual power
# ----------------------------------------------------------------------------------
def reference_actuator_forces(params, p, R, v, w, a, alpha, wrench_on_platform=None,
                              gravity=(0.0, 0.0, -9.8), step=0.02, virtual_step=1e-3,
                              q_guess=None, return_details=False):
    """
    Actuator forces f_4jz (6,) in N, positive pushing the platform away from the base.

    Inputs in B: pose (p, R) of P, velocity v of O_P, angular velocity w, acceleration a
    of O_P, angular acceleration alpha; wrench_on_platform = (force at O_P, moment about
    O_P) applied ON the platform by its surroundings; gravity vector.

    Virtual power, for 6 unit virtual platform twists dxi_k = (dv_k, dw_k):
      sum_j f_j dq4_j(k) = sum_bodies [ m (a_C - g).dv_C(k) + (I w' + w x I w).dw(k) ]
                           - (F_app.dv_k + M_app.dw_k)
    I = R_b I_body R_b^T is the inertia about the CoM in B.  The actuators overcome the
    legs' friction as well: f = f_virtual_power + leg_friction_forces(q4').  Real motion
    (a_C, w, w') from body_motions on the path with step h = step / s, s the motion's own
    rate scale (so the path excursion is ~3*step in relative terms); virtual motion
    (dv_C, dw, dq4) from body_motions on the straight path of each unit twist with step
    virtual_step (seconds at unit speed: metres, resp. radians).
    """
    p, R, v, w, a, alpha = (np.asarray(x, float) for x in (p, R, v, w, a, alpha))
    g = np.asarray(gravity, float)
    W = np.zeros(6) if wrench_on_platform is None else np.asarray(wrench_on_platform, float)
    q0 = reference_ik(params, p, R, q_guess)
    m, I_body = _body_inertial_data(params)

    # --- real motion: time step from the motion's own rate scale s [1/s]
    ell = params['r_p']                                       # characteristic length
    s = max(np.linalg.norm(v) / ell, np.linalg.norm(w),
            np.sqrt(np.linalg.norm(a) / ell), np.sqrt(np.linalg.norm(alpha)))
    h = step / s if s > 0 else 1.0
    mo = body_motions(params, p, R, v, w, a, alpha, h, q0)
    # inertial force m (a_C - g) and inertial moment about the CoM  I w' + w x (I w)
    F_in = m[:, None] * (mo['a_C'] - g)
    M_in = np.zeros_like(F_in)
    for b in range(len(m)):
        I_B = mo['R'][b] @ I_body[b] @ mo['R'][b].T
        M_in[b] = I_B @ mo['omega_dot'][b] + np.cross(mo['omega'][b], I_B @ mo['omega'][b])

    # --- virtual power for the 6 unit twists
    A, rhs = np.zeros((6, 6)), np.zeros(6)
    zero = np.zeros(3)
    for k in range(6):
        xi = np.eye(6)[k]
        vm = body_motions(params, p, R, xi[:3], xi[3:], zero, zero, virtual_step, q0)
        A[k] = vm['qd'][:, 3]                                 # dq4_j(k): actuator rates
        rhs[k] = (np.sum(F_in * vm['v_C']) + np.sum(M_in * vm['omega'])
                  - (W[:3] @ xi[:3] + W[3:] @ xi[3:]))
    friction = leg_friction_forces(params, mo['qd'][:, 3])
    f = np.linalg.solve(A, rhs) + friction
    if return_details:
        return f, {'q': q0, 'motion': mo, 'A': A, 'rhs': rhs, 'h': h, 'friction': friction}
    return f


# ----------------------------------------------------------------------------------
# Paper trajectory (spec section 6) and the closed-form Stewart check
# ----------------------------------------------------------------------------------
RPY_AMPL = np.radians([1.0, 2.0, 5.0])       # amplitudes of phi, theta, psi (rad)


def paper_trajectory(t, params=None):
    """(p, R, v, w, a, alpha) at time t on the paper's spiral (spec section 6)."""
    H = (params or spec_parameters())['H']
    st, ct = np.sin(t), np.cos(t)
    p = np.array([0.005 * st, 0.005 * ct, H + 0.002 * t])
    v = np.array([0.005 * ct, -0.005 * st, 0.002])
    a = np.array([-0.005 * st, -0.005 * ct, 0.0])
    ph, th, ps = RPY_AMPL * st                 # angles
    phd, thd, psd = RPY_AMPL * ct              # rates
    phdd, thdd, psdd = -RPY_AMPL * st          # second derivatives
    Rz, Ry = rot_z(ps), rot_y(th)
    R = Rz @ Ry @ rot_x(ph)
    ex, ey, ez = np.eye(3)
    # omega = psi' e_z + theta' Rz e_y + phi' Rz Ry e_x
    w = psd * ez + thd * Rz @ ey + phd * Rz @ Ry @ ex
    # d/dt: (Rz)' = psi'[e_z] Rz ;  (Rz Ry)' = psi'[e_z] Rz Ry + theta' Rz [e_y] Ry
    dRz = psd * skew(ez) @ Rz
    dRzRy = psd * skew(ez) @ Rz @ Ry + thd * Rz @ skew(ey) @ Ry
    alpha = (psdd * ez + thdd * Rz @ ey + thd * dRz @ ey
             + phdd * Rz @ Ry @ ex + phd * dRzRy @ ex)
    return p, R, v, w, a, alpha


def paper_wrench_on_platform(t, R):
    """
    Wrench ON the platform at O_P for condition 3: (-F_e, -M_e).

    F_e = R F_e^P, M_e = R M_e^P being the load the platform exerts on its surroundings.
    """
    FeP = np.array([10 * np.sin(t), 10 * np.cos(t), -10 * np.sin(t)])
    MeP = np.array([np.sin(t), 2 * np.cos(t), 3 * np.sin(t)])
    return np.concatenate([-R @ FeP, -R @ MeP])


def stewart_closed_form(params, p, R, v, w, a, alpha, wrench_on_platform, gravity):
    """
    Massless straight legs (U_b = U_p = 0): f_j along s_j = unit(O_Pj - O_Bj).

    With
       sum f_j s_j           = m (a_C - g) - F_app
       sum f_j (r_j x s_j)   = I alpha + w x I w + r_c x m (a_C - g) - M_app   (about O_P)
    r_j = R O_Pj^P, r_c = R c, a_C = a + alpha x r_c + w x (w x r_c).
    """
    mp = params['links']['MP']
    m, rc = mp['mass'], R @ np.asarray(mp['com'], float)
    inertia = R @ inertia_tensor(mp['inertia']) @ R.T
    aC = a + np.cross(alpha, rc) + np.cross(w, np.cross(w, rc))
    W = np.asarray(wrench_on_platform, float)
    Fi = m * (aC - np.asarray(gravity, float))
    rhs = np.concatenate([Fi - W[:3], inertia @ alpha + np.cross(w, inertia @ w)
                          + np.cross(rc, Fi) - W[3:]])
    cols = []
    for gj in leg_geometry(params):
        r = R @ gj['O_P']
        s = p + r - gj['O_B']
        s /= np.linalg.norm(s)
        cols.append(np.concatenate([s, np.cross(r, s)]))
    return np.linalg.solve(np.column_stack(cols), rhs)


# ----------------------------------------------------------------------------------
# Self-checks
# ----------------------------------------------------------------------------------
SPEC_Q_T1 = np.array([
    [0.047816637, 1.558733654, 0.079777606, 0.242767828, -1.583975445, 0.055406275],
    [-0.040611403, 1.581716205, 0.060858671, 0.234593799, -1.608896304, -0.059699273],
    [0.010443501, 1.561931105, 0.058780395, 0.246024033, -1.629173623, 0.031636750],
    [-0.024038064, 1.568291755, 0.078841885, 0.243542489, -1.569915956, -0.038634376],
    [0.030452507, 1.587288179, 0.064666427, 0.246315626, -1.589640791, -0.001389351],
    [-0.042583839, 1.549414087, 0.068240410, 0.237196175, -1.618880248, -0.012164299]])


def _self_checks():
    import time
    np.set_printoptions(precision=9, suppress=False, linewidth=130)
    P = spec_parameters()
    G = np.array([0.0, 0.0, -9.8])
    z3 = np.zeros(3)
    home = (np.array([0.0, 0.0, P['H']]), np.eye(3))

    print('1. home pose IK')
    qh = reference_ik(P, *home)
    print('   L_home = %.9f  q4_home = %.9f' % (leg_geometry(P)[0]['L_home'], q_home(P)[3]))
    print('   max |q - q_home| = %.2e, closure residual = %.2e'
          % (np.max(np.abs(qh - q_home(P))), closure_residual(P, *home, qh)))

    print('2. at rest at home, gravity, no load')
    t0 = time.perf_counter()
    f = reference_actuator_forces(P, *home, z3, z3, z3, z3, None, G)
    print('   f =', f, ' (%.2f s)' % (time.perf_counter() - t0))
    print('   max |f - 16.99994| = %.2e' % np.max(np.abs(f - 16.99994)))

    print('3. spec section 7 joint table at t = 1.0 s')
    p1, R1 = paper_trajectory(1.0)[:2]
    q1 = reference_ik(P, p1, R1)
    print('   max |q - table| = %.2e, closure residual = %.2e'
          % (np.max(np.abs(q1 - SPEC_Q_T1)), closure_residual(P, p1, R1, q1)))

    print('   trajectory derivatives vs FD of paper_trajectory (t = 1.0), and FD platform motion:')
    hh = 1e-3
    X = [paper_trajectory(1.0 + k * hh) for k in range(-3, 4)]
    pf = [np.tensordot(D1, np.array([x[0] for x in X]), 1) / hh,
          np.tensordot(D2, np.array([x[0] for x in X]), 1) / hh ** 2]
    Rst = np.array([x[1] for x in X])
    Rd, Rdd = np.tensordot(D1, Rst, 1) / hh, np.tensordot(D2, Rst, 1) / hh ** 2
    _, _, v1, w1, a1, al1 = paper_trajectory(1.0)
    print('   |v|,|a| err %.1e %.1e  |w|,|alpha| err %.1e %.1e' % (
        np.max(np.abs(pf[0] - v1)), np.max(np.abs(pf[1] - a1)),
        np.max(np.abs(vee(Rd @ R1.T) - w1)), np.max(np.abs(vee(Rdd @ R1.T + Rd @ Rd.T) - al1))))
    mo = body_motions(P, p1, R1, v1, w1, a1, al1, 0.06, q1)
    rc = R1 @ np.array(P['links']['MP']['com'])
    aC = a1 + np.cross(al1, rc) + np.cross(w1, np.cross(w1, rc))
    print('   path FD of MP vs rigid-body formulas: omega %.1e, omega_dot %.1e, a_C %.1e' % (
        np.max(np.abs(mo['omega'][-1] - w1)), np.max(np.abs(mo['omega_dot'][-1] - al1)),
        np.max(np.abs(mo['a_C'][-1] - aC))))

    print('4. Stewart special case (U_b = U_p = 0, massless / 1e-9 kg legs)')
    # a fast motion as well (large v, w, a, alpha) and an arbitrary applied wrench
    fast = (np.array([0.01, -0.02, P['H'] + 0.01]), exp_so3(np.array([0.05, -0.1, 0.2])),
            np.array([0.2, -0.1, 0.3]), np.array([1.0, -2.0, 1.5]),
            np.array([2.0, 3.0, -1.0]), np.array([-5.0, 4.0, 10.0]))
    Wf = np.array([1.0, -2.0, 3.0, 0.1, 0.2, -0.3])
    for leg_mass in (0.0, 1e-9):
        S = copy.deepcopy(P)
        S['U_b'] = S['U_p'] = 0.0
        for n in LINK_NAMES:
            S['links'][n]['mass'], S['links'][n]['inertia'] = leg_mass, [0.0, 0.0, 0.0]
        for label, mot, Wp in (('paper t=1.0', paper_trajectory(1.0),
                                paper_wrench_on_platform(1.0, paper_trajectory(1.0)[1])),
                               ('paper t=2.0', paper_trajectory(2.0),
                                paper_wrench_on_platform(2.0, paper_trajectory(2.0)[1])),
                               ('fast motion', fast, Wf)):
            fv = reference_actuator_forces(S, *mot, Wp, G)
            fc = stewart_closed_form(S, *mot, Wp, G)
            print('   leg mass %g, %s: max|f_vp - f_closed| = %.2e (max|f| = %.4f)'
                  % (leg_mass, label, np.max(np.abs(fv - fc)), np.max(np.abs(fc))))

    print('5. paper conditions (forces f_4jz in N, legs 1..6)')
    for t in (0.0, 1.0, 2.0):
        p, R, v, w, a, al = paper_trajectory(t)
        for cond, grav, load in ((1, z3, None), (2, G, None),
                                 (3, G, paper_wrench_on_platform(t, R))):
            t0 = time.perf_counter()
            f = reference_actuator_forces(P, p, R, v, w, a, al, load, grav)
            print('   t=%.1f cond %d: %s (%.2f s)' % (t, cond, np.array2string(f, precision=9),
                                                      time.perf_counter() - t0))

    print('   convergence: (step, virtual_step) = default (0.02, 1e-3) vs half (0.01, 5e-4) '
          'vs double (0.04, 2e-3)')
    cases = [('paper t=1 cond 1', P, paper_trajectory(1.0), None, z3),
             ('paper t=2 cond 3', P, paper_trajectory(2.0),
              paper_wrench_on_platform(2.0, paper_trajectory(2.0)[1]), G),
             ('fast motion, full model', P, fast, Wf, G)]
    for name, prm, mot, load, grav in cases:
        fa = reference_actuator_forces(prm, *mot, load, grav, step=0.02, virtual_step=1e-3)
        fb = reference_actuator_forces(prm, *mot, load, grav, step=0.01, virtual_step=5e-4)
        fc = reference_actuator_forces(prm, *mot, load, grav, step=0.04, virtual_step=2e-3)
        sc = np.max(np.abs(fa))
        print('   %s: f = %s' % (name, np.array2string(fa, precision=12)))
        print('      half steps  %s' % np.array2string(fb, precision=12))
        print('      max|diff| half = %.2e (rel %.1e), double = %.2e (rel %.1e)'
              % (np.max(np.abs(fa - fb)), np.max(np.abs(fa - fb)) / sc,
                 np.max(np.abs(fa - fc)), np.max(np.abs(fa - fc)) / sc))

    print('   exact vs L3 I_zz = 0 (= paper formulation), paper trajectory, cond 3, '
          'max over t = 0..3:')
    P0 = copy.deepcopy(P)
    P0['links']['L3']['inertia'][2] = 0.0
    dmax = 0.0
    for t in np.arange(0.0, 3.01, 0.5):
        mot = paper_trajectory(t)
        Wp = paper_wrench_on_platform(t, mot[1])
        dmax = max(dmax, np.max(np.abs(reference_actuator_forces(P, *mot, Wp, G)
                                       - reference_actuator_forces(P0, *mot, Wp, G))))
    print('   max |f_exact - f_(Izz3=0)| = %.2e N' % dmax)


if __name__ == '__main__':
    _self_checks()
