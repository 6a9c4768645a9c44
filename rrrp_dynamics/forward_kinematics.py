"""
Forward kinematics: measured actuator positions q4 → the platform's pose (and its motion).

The six legs close the loop: a platform pose (p, R) fixes every leg's joints by the leg IK
(``kinematics.setpoint_kinematics``, paper Eq. 2), and so its six actuator positions
q4(p, R).  The forward kinematics inverts that map by Newton's method on the closure
residual r = q4(p, R) − q4_measured, with the actuator Jacobian J (q̇4 = J·[v; ω], v of O_P,
ω, both in B) as its derivative: [δp; δθ] = −J⁻¹·r, p += δp, R = exp([δθ]×)·R.  Each
iterate's q4 comes from the one leg IK (no second one here); J from the inverse leg
Jacobians at that IK solution.  Steps longer than FK_MAX_STEP are shortened, a step whose
pose the IK cannot reach or that does not lower the residual is halved.

A stream of samples is warm-started: each solve starts from the extrapolation of the last
two poses (and leg joints), the first from home (or a given start), so that the solution
stays on the branch (assembly mode) continuous with home; the sign of det J is checked
against home's on every sample.  Rates: twist = J⁻¹·q̇4; acceleration from q̈4 = J·a + q̈4⁰,
where q̈4⁰ is what the IK gives for q̈4 at this pose and twist with zero acceleration (the
J̇ term: ``setpoint_kinematics`` with the motion).

Errors are ``ForwardKinematicsError`` (a ValueError, not a setpoint's) naming the sample,
the reason and the figures: ``stroke_limit`` (a measured q4 outside the stroke),
``fk_not_converged`` (no pose of these leg positions within FK_MAX_ITERATIONS: past the
workspace),
``platform_singularity`` (the actuator Jacobian's condition number beyond
kinematics.SINGULARITY_CONDITION, or another assembly mode than home's), and the IK's own
reasons where the motion of a solved pose fails.

The kernels are ``forward_kernels``' (compiled); this module is their Python face.

Core (no ROS): imports ``errors``, ``forward_kernels``, ``kernel_state``, ``kinematics``,
``model``; numpy, scipy (the quaternions).
"""
from __future__ import annotations

import numpy as np

from .errors import KinematicsError, RrrpError
from .forward_kernels import (FK_INFO_SIZE, FK_MOTION_FAILED, FK_NOT_CONVERGED, FK_OK,
                              FK_OTHER_BRANCH, FK_SINGULAR, FK_START_FAILED, FK_STROKE_LIMIT,
                              forward_stream)
from .kernel_state import fields
from .kinematics import (actuator_jacobian, leg_jacobian, LegKinematics, raise_kinematics_error,
                         SINGULARITY_CONDITION)
from .model import Model, N_LEGS

#: The reasons of ForwardKinematicsError beyond the IK's.
FK_REASONS = ('stroke_limit', 'fk_not_converged', 'platform_singularity')


class ForwardKinematicsError(RrrpError):
    """
    No platform pose for a sample of leg positions; ``sample`` is its 0-based index.

    Like a KinematicsError it has a ``reason`` (FK_REASONS, or the IK's where the motion of
    a solved pose fails) and ``leg`` (1-based, None: not leg-specific); it is an error of
    measured data, never a setpoint's reject reason (not a SetpointError).
    """

    def __init__(self, message: str, reason: str, sample: int, leg: int | None = None):
        self.reason, self.sample, self.leg = reason, sample, leg
        super().__init__(message)


# ----- Python ---------------------------------------------------------------------------
class ForwardKinematics:
    """
    The forward kinematics of one model: leg positions q4 → platform pose.

    ``pose`` solves one sample (from home, or a given start pose); ``solve_stream`` a stream
    of them, warm-started along it, from home; ``motion_stream`` also the twists and
    accelerations from the rates of q4.
    """

    def __init__(self, model: Model):
        self.model = model
        self.legs = LegKinematics(model)
        self._legs_fields = fields(self.legs.geometry)
        self.info = np.zeros(FK_INFO_SIZE)
        home = self.legs.motion(model.home_position, np.eye(3), np.zeros(6), np.zeros(6))
        jacobian = np.empty((6, 6))
        actuator_jacobian.py_func(_inverse_legs(home), home.origin, model.home_position,
                                  jacobian)
        #: J at home: the actuator Jacobian q̇4 = J·[v; ω].
        self.home_jacobian = jacobian
        self.home_sign = float(np.sign(np.linalg.det(jacobian)))
        self.legs.reset()

    # the kernel's arguments
    def _run(self, q4, qd4, qdd4, rates, start):
        q4 = _table(q4, 'q4')
        count = len(q4)
        if start is None:
            start_position, start_rotation = self.model.home_position, np.eye(3)
            start_q = self.model.q_home
        else:
            start_position = np.ascontiguousarray(start[0], dtype=float)
            start_rotation = np.ascontiguousarray(start[1], dtype=float)
            start_q = self.legs.inverse(start_position, start_rotation,
                                        q_start=self.model.q_home)[0]
        positions, rotations = np.empty((count, 3)), np.empty((count, 3, 3))
        twists = np.zeros((count if rates else 0, 6))
        accels = np.zeros((count if rates else 0, 6))
        empty = np.empty((0, 6))
        status = forward_stream(q4, _table(qd4, 'qd4', count) if rates else empty,
                                _table(qdd4, 'qdd4', count) if rates else empty, rates,
                                self._legs_fields, self.home_sign,
                                np.ascontiguousarray(start_position, dtype=float),
                                np.ascontiguousarray(start_rotation, dtype=float),
                                np.ascontiguousarray(start_q, dtype=float), positions,
                                rotations, twists, accels, self.info)
        if status != FK_OK:
            self._raise(status, q4)
        return positions, rotations, twists, accels

    def pose(self, q4, start=None):
        """
        Return (position (3,), rotation (3, 3)) of the platform for one sample q4 (6,).

        Newton from ``start`` = (position, rotation) (default: home).
        """
        q4 = np.asarray(q4, dtype=float)
        if q4.shape != (N_LEGS,):
            raise ValueError(f'q4 must have shape (6,), got {q4.shape}')
        positions, rotations, _, _ = self._run(q4[None], None, None, False, start)
        return positions[0], rotations[0]

    def solve_stream(self, q4):
        """Return (positions (N, 3), quaternions (N, 4) w-first) of a stream q4 (N, 6)."""
        positions, rotations, _, _ = self._run(q4, None, None, False, None)
        return positions, quaternions_w_first(rotations)

    def motion_stream(self, q4, qd4, qdd4):
        """
        Return (positions (N, 3), rotations (N, 3, 3), twists (N, 6), accelerations (N, 6)).

        Twists (v of O_P, ω) = J⁻¹·q̇4 and accelerations (a of O_P, α) = J⁻¹·(q̈4 − q̈4⁰), all
        in B, of a stream q4, q̇4, q̈4 (N, 6) each.
        """
        return self._run(q4, qd4, qdd4, True, None)

    def check_stroke(self, q4):
        """Raise the error of the first sample of q4 (N, 6) outside the stroke, if any."""
        q4 = np.asarray(q4, dtype=float)
        low, high = self.model.stroke
        outside = np.flatnonzero(~np.all((q4 >= low) & (q4 <= high), axis=1))
        if len(outside):
            sample = int(outside[0])
            leg = int(np.flatnonzero(~((q4[sample] >= low) & (q4[sample] <= high)))[0])
            self.info[0], self.info[1], self.info[3] = sample, q4[sample, leg], leg
            self._raise(FK_STROKE_LIMIT, q4)

    def _raise(self, status, q4):
        info = self.info
        sample, figure, iterations = int(info[0]), float(info[1]), int(info[2])
        values = np.round(q4[sample], 6).tolist()
        where = f'sample {sample} (q4 = {values} m)'
        if status == FK_STROKE_LIMIT:
            leg = int(info[3]) + 1
            low, high = self.model.stroke
            raise ForwardKinematicsError(f'{where}: leg {leg}: q4 = {figure:.6f} m outside '
                                         f'the stroke [{low}, {high}] m', 'stroke_limit',
                                         sample, leg)
        if status in (FK_NOT_CONVERGED, FK_START_FAILED):
            raise ForwardKinematicsError(
                f'{where}: no platform pose for these leg positions (past the workspace): '
                f'the closure residual stays at {figure:.3g} m after {iterations} Newton '
                'steps', 'fk_not_converged', sample)
        if status == FK_SINGULAR:
            raise ForwardKinematicsError(
                f"{where}: near a singularity: the actuator Jacobian's condition number is "
                f'{figure:.3g} (limit {SINGULARITY_CONDITION:.3g})', 'platform_singularity',
                sample)
        if status == FK_OTHER_BRANCH:
            raise ForwardKinematicsError(
                f"{where}: the pose found is another assembly mode than home's (det J changed "
                f'sign; condition number {figure:.3g}): the stream jumps too far or crossed '
                'a singularity', 'platform_singularity', sample)
        if status == FK_MOTION_FAILED:
            try:
                raise_kinematics_error(int(info[4]), info[5:], self.model)
            except KinematicsError as err:
                raise ForwardKinematicsError(f'{where}: {err}', err.reason, sample,
                                             err.leg) from None
        raise AssertionError(f'unknown forward kinematics status {status}')


def _inverse_legs(motion):
    """Return the inverse leg Jacobians at a LegMotion's frames (numpy)."""
    jac = np.empty((N_LEGS, 6, 6))
    for j in range(N_LEGS):
        leg_jacobian.py_func(motion.rotation[j], motion.origin[j], jac[j])
    return np.linalg.inv(jac)


def _table(values, name, count=None):
    """Return a C-contiguous (N, 6) float table of finite numbers; else ValueError."""
    table = np.ascontiguousarray(values, dtype=float)
    if (table.ndim != 2 or table.shape[1] != N_LEGS
            or (count is not None and len(table) != count)):
        raise ValueError(f'{name} must have shape (N, 6)'
                         + (f' with N = {count}' if count is not None else '')
                         + f', got {table.shape}')
    bad = np.flatnonzero(~np.isfinite(table).all(axis=1))
    if len(bad):
        raise ValueError(f'{name}: sample {int(bad[0])} is not finite: '
                         f'{table[bad[0]].tolist()}')
    return table


def quaternions_xyzw(rotations):
    """Return the unit quaternions (N, 4) (x, y, z, w), w ≥ 0, of rotations (N, 3, 3)."""
    from scipy.spatial.transform import Rotation
    xyzw = Rotation.from_matrix(np.asarray(rotations, dtype=float).reshape(-1, 3, 3)).as_quat()
    return np.ascontiguousarray(np.where(xyzw[:, 3:] < 0, -xyzw, xyzw))


def quaternions_w_first(rotations):
    """Return the unit quaternions (N, 4) (w, x, y, z), w ≥ 0, of rotations (N, 3, 3)."""
    return np.ascontiguousarray(quaternions_xyzw(rotations)[:, [3, 0, 1, 2]])
