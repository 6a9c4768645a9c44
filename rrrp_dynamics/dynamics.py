"""
Inverse dynamics of the whole manipulator: the Python face of the compiled core.

``InverseDynamics.solve`` checks the shapes of one setpoint, copies it into a preallocated
input vector and calls one compiled kernel (``newton_euler.solve_rows`` on that one row:
validation, IK, link motion, the Newton–Euler system A·x = b of paper Eqs. 14–24 and its
solve); errors come back as status codes and are raised here as the typed errors of
``errors``.  ``solve_batch`` runs the same kernel over contiguous parts of a table in
threads of its own (the kernel releases the GIL).  Numbering of the
unknowns and the equations: see ``newton_euler``.  The sparsity pattern of A (CSC) is built
once, here, with numpy; the ``direct`` solver factorises A with scipy's sparse LU.

Core (no ROS): imports ``errors``, ``model``, ``rotation``, ``kinematics``,
``newton_euler``, ``drive``; numba and scipy.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
import math
import threading
import time

import numba
import numpy as np

from . import newton_euler as ne
from .drive import check_torque_limit, motor_outputs, MotorOutputs
from .errors import InputError, KinematicsError, SolverError
from .kinematics import (INFO_SIZE, LegKinematics, LegMotion, MOTION_SIZE,
                         raise_kinematics_error)
from .model import default_model, Model, N_LEGS
from .rotation import QUATERNION_NORM_TOLERANCE

FORMULATIONS = ('exact', 'paper')
SOLVERS = ('gmres', 'direct', 'block')
#: Frame index (0-based) of the joints that carry unknowns: joints 1, 2, 4, 5, 6.
JOINT_FRAMES = list(ne.JOINT_FRAMES)
JOINT_NUMBERS = (1, 2, 4, 5, 6)
_LEG_LINKS = ('L1', 'L2', 'L3', 'L4', 'L5')
_SOLVER_CODES = {'gmres': ne.GMRES, 'direct': ne.DIRECT, 'block': ne.BLOCK}
#: solve_batch gives each thread a contiguous chunk of at least this many rows (a chunk
#: starts cold: IK from q_home, no GMRES history); a shorter table is one stream, solved
#: exactly as ``solve`` one row after the other would.
BATCH_MIN_ROWS = 256
#: solve_batch's threads by default: NUMBA_NUM_THREADS, else the CPUs numba sees.
BATCH_THREADS = numba.config.NUMBA_NUM_THREADS
_NO_ROWS = np.empty((0, ne.ROW_SIZE))


def force_column(joint_block: int, leg: int, component: int) -> int:
    """Column of f_ij (joint_block 0..4 for joints 1, 2, 4, 5, 6; leg 0..5) in x."""
    return 18 * joint_block + 3 * leg + component


def moment_column(joint_block: int, leg: int, axis: int) -> int:
    """Column of τ_ijx (axis 0) or τ_ijy (axis 1) in x."""
    return 90 + 12 * joint_block + 2 * leg + axis


def axial_moment_column(leg: int) -> int:
    """Column of τ_4jz (exact formulation only)."""
    return 150 + leg


class _MotorResult:
    """The motor outputs of a result with a drive (issue 12); None without one."""

    @property
    def motor_torques(self):
        """τ_m (N·m), legs last."""
        return None if self.motor is None else self.motor.torque

    @property
    def motor_currents(self):
        """i_m (A), legs last; None without a drive or its torque_constant."""
        return None if self.motor is None else self.motor.current


@dataclass(frozen=True)
class DynamicsResult(_MotorResult):
    """
    Everything one setpoint gives.

    Everything one setpoint gives; joints are ordered 1, 2, 4, 5, 6 (JOINT_NUMBERS).
    The joint wrenches are computed from x when first asked for.
    """

    actuator_forces: np.ndarray   # (6,) f_4jz = f_4j·Z_4j (N), positive pushes the platform out
    motion: LegMotion             # joint values, rates, link motion
    x: np.ndarray                 # the raw solution of A·x = b
    solver_iterations: int
    residual: float               # ‖A·x − b‖ / ‖b‖
    motor: MotorOutputs | None = None  # (6,) θ_m, ω_m, τ_m, … with a drive in the model

    @property
    def q(self):
        return self.motion.q

    @cached_property
    def joint_forces(self) -> np.ndarray:
        """(6, 5, 3) f_ij on L_ij by L_(i−1)j at O_ij, in B (N)."""
        return self.x[:90].reshape(5, N_LEGS, 3).transpose(1, 0, 2)

    @cached_property
    def joint_moments(self) -> np.ndarray:
        """(6, 5, 3) τ_ij about O_ij, in B (N·m): τx X + τy Y (+ τ_4jz Z_4j, exact)."""
        components = self.x[90:150].reshape(5, N_LEGS, 2).transpose(1, 0, 2)
        axes = self.motion.rotation[:, JOINT_FRAMES]
        moments = (axes[..., :2] @ components[..., None])[..., 0]
        if len(self.x) > 150:
            moments[:, 2] += self.x[150:, None] * axes[:, 2, :, 2]
        return moments

    @cached_property
    def joint_wrenches(self) -> np.ndarray:
        """(6, 5, 6) (force, moment) of each joint in its own frame F_ij: Rᵀf, Rᵀτ."""
        axes = self.motion.rotation[:, JOINT_FRAMES]
        return np.concatenate([(self.joint_forces[..., None, :] @ axes)[..., 0, :],
                               (self.joint_moments[..., None, :] @ axes)[..., 0, :]], axis=2)


@dataclass(frozen=True)
class BatchResult(_MotorResult):
    """Actuator forces of N setpoints (``InverseDynamics.solve_batch``)."""

    actuator_forces: np.ndarray   # (N, 6) N
    q: np.ndarray                 # (N, 6, 6) joint values
    solver_iterations: np.ndarray  # (N,)
    residual: np.ndarray          # (N,) ‖A·x − b‖ / ‖b‖
    qd: np.ndarray                # (N, 6, 6) joint rates
    qdd: np.ndarray               # (N, 6, 6) joint accelerations
    motor: MotorOutputs | None = None  # (N, 6) θ_m, ω_m, τ_m, … with a drive in the model


def _setting(index, doc):
    """Make a property over InverseDynamics._settings[index], which the kernels read."""
    def get(self):
        return float(self._settings[index])

    def put(self, value):
        self._settings[index] = value
    return property(get, put, doc=doc)


class InverseDynamics:
    """
    Inverse dynamics of one model and one stream of setpoints.

    Inverse dynamics of one model: ``solve(pose, twist, accel, wrench)`` per setpoint.

    Keeps warm starts (IK solution, the last solutions x, the preconditioner) between
    calls, so one instance serves one stream of setpoints; ``reset()`` forgets them.
    """

    def __init__(self, model: Model | None = None, *, formulation: str = 'exact',
                 solver: str = 'gmres', rtol: float = 1e-10, gravity=None,
                 max_actuator_force: float | None = None, max_motor_torque: float | None = None):
        if formulation not in FORMULATIONS:
            raise ValueError(f'formulation must be one of {FORMULATIONS}, got {formulation!r}')
        if solver not in SOLVERS:
            raise ValueError(f'solver must be one of {SOLVERS}, got {solver!r}')
        if not (0 < rtol < 1):
            raise ValueError(f'rtol must be in (0, 1), got {rtol!r}')
        self.model = model if model is not None else default_model()
        self._settings = np.zeros(2)       # rtol, max_actuator_force: the kernels read them
        self.formulation, self.solver, self.rtol = formulation, solver, float(rtol)
        self.gravity = np.array(self.model.gravity if gravity is None else gravity, float)
        if self.gravity.shape != (3,) or not np.all(np.isfinite(self.gravity)):
            raise ValueError(f'gravity must be 3 finite numbers, got {gravity!r}')
        self.max_actuator_force = float(self.model.max_actuator_force
                                        if max_actuator_force is None else max_actuator_force)
        if not self.max_actuator_force > 0:
            raise ValueError(f'max_actuator_force must be > 0, got {max_actuator_force!r}')
        self.max_motor_torque = _motor_torque_bound(self.model, max_motor_torque)
        self.kinematics = LegKinematics(self.model)
        self.size = 156 if formulation == 'exact' else 150
        self._build_pattern()
        links = [self.model.links[name] for name in _LEG_LINKS]
        platform = self.model.links['MP']
        self._model_arrays = self.kinematics.constants + (
            np.array([link.mass for link in links]),                       # (5,)
            np.array([link.inertia for link in links], float),             # (5, 3)
            np.array([platform.mass, *platform.com, *platform.inertia], float),
            self._src, self._sign, self._indices, self._indptr,
            self._settings, _SOLVER_CODES[solver],
            formulation == 'exact')
        # The stream's state and work arrays (the kernel fills them in place).
        self._stream = self._new_stream(self.kinematics.warm, self.kinematics.warm_inverse)
        (_, _, self._q_history, self._counters, self._history, *self._preconditioner,
         self._data, self._rhs) = self._stream
        self._kernel_arguments = self._model_arrays + self._stream
        self._out_size = MOTION_SIZE + 6 + self.size      # motion, actuator forces, x
        self._inputs = np.zeros((1, ne.INPUT_SIZE))
        self._stats = np.zeros(ne.STATS_SIZE)
        self._info = np.zeros(INFO_SIZE)
        self.reset()

    def _new_stream(self, q_warm, inverse_warm):
        """Return a new stream's state and work arrays in the kernel's order (cold)."""
        return ((q_warm, inverse_warm, np.zeros((3, N_LEGS * 6)),    # the last IK solutions
                 np.zeros(ne.COUNTERS, dtype=np.int64), np.zeros((3, self.size)))
                + (np.zeros((N_LEGS, 5, 3)), np.zeros((N_LEGS, 5, 3, 3)),   # preconditioner
                   np.zeros((N_LEGS, ne.LEG_UNKNOWNS, ne.LEG_UNKNOWNS)),
                   np.zeros((N_LEGS, ne.LEG_UNKNOWNS), dtype=np.int64),
                   np.zeros((N_LEGS, ne.LEG_UNKNOWNS)), np.zeros((6, 6)),
                   np.zeros(6, dtype=np.int64))
                + (np.zeros(len(self._src)), np.zeros(self.size)))   # A's values, b

    def reset(self):
        """Forget warm starts: the next setpoint starts IK at q_home and GMRES at x = 0."""
        self.kinematics.reset()
        self._counters[:] = 0          # incl. the warm inverse Jacobians and the IK history

    rtol = _setting(0, 'The required relative residual ‖Ax − b‖/‖b‖ (settable between '
                       'setpoints).')
    max_actuator_force = _setting(1, 'The plausibility bound on |f_4jz| (N; settable between '
                                     'setpoints).')

    @property
    def preconditioner_factorisations(self) -> int:
        """How often GMRES's preconditioner (or ``block``'s elimination) was factorised."""
        return int(self._counters[ne.FACTORISATIONS])

    # ----- the sparsity pattern (built once) ------------------------------------------
    def _build_pattern(self):
        """A's entries as gathers from a value vector [1, r_ij (6·5·3), R_ij (6·5·9)]."""
        one, r0, ax0 = 0, 1, 1 + 90
        r_src = lambda j, k, c: r0 + (j * 5 + k) * 3 + c                       # noqa: E731
        ax_src = lambda j, k, c, axis: ax0 + ((j * 5 + k) * 3 + c) * 3 + axis  # noqa: E731
        # skew(r) entries (row, col, component of r, sign): [r]× f = r × f
        skew = ((0, 1, 2, -1), (0, 2, 1, 1), (1, 0, 2, 1), (1, 2, 0, -1), (2, 0, 1, -1),
                (2, 1, 0, 1))
        rows, cols, src, sign = [], [], [], []

        def add(row, col, source, s):
            rows.append(row), cols.append(col), src.append(source), sign.append(s)

        exact = self.formulation == 'exact'
        for j in range(N_LEGS):
            for body in range(4):                        # L1, L_s, L4, L5: joints body, body+1
                for c in range(3):                       # Eq. 18, Newton: f_in − f_out
                    add(18 * body + 3 * j + c, force_column(body, j, c), one, 1.0)
                    add(18 * body + 3 * j + c, force_column(body + 1, j, c), one, -1.0)
                row = 75 + 18 * body + 3 * j             # Eq. 18, Euler about O_B
                for k, s in ((body, 1.0), (body + 1, -1.0)):
                    for a, b, comp, sg in skew:          # r̃_B,i·f_i
                        add(row + a, force_column(k, j, b), r_src(j, k, comp), s * sg)
                    for c in range(3):                   # τ_i = τ_ix X_i + τ_iy Y_i
                        add(row + c, moment_column(k, j, 0), ax_src(j, k, c, 0), s)
                        add(row + c, moment_column(k, j, 1), ax_src(j, k, c, 1), s)
                if exact and body in (1, 2):             # τ_4jz Z_4j: out of L_s, into L4
                    for c in range(3):
                        add(row + c, axial_moment_column(j), ax_src(j, 2, c, 2),
                            -1.0 if body == 1 else 1.0)
            for c in range(3):                           # Eq. 20, Newton: Σ f_6j
                add(72 + c, force_column(4, j, c), one, 1.0)
            for a, b, comp, sg in skew:                  # Eq. 20, Euler: Σ r̃_B,6j f_6j + τ_6j
                add(147 + a, force_column(4, j, b), r_src(j, 4, comp), sg)
            for c in range(3):
                add(147 + c, moment_column(4, j, 0), ax_src(j, 4, c, 0), 1.0)
                add(147 + c, moment_column(4, j, 1), ax_src(j, 4, c, 1), 1.0)
            if exact:                                    # L3 axial: Z_3·(−τ_4j) = −τ_4jz
                add(150 + j, axial_moment_column(j), one, -1.0)
        rows, cols = np.array(rows), np.array(cols)
        order = np.lexsort((rows, cols))                 # CSC order: by column, then row
        if np.any((np.diff(cols[order]) == 0) & (np.diff(rows[order]) == 0)):
            raise AssertionError('duplicate entries in the sparsity pattern')
        self._src = np.array(src, dtype=np.int64)[order]
        self._sign = np.array(sign)[order]
        indptr = np.searchsorted(cols[order], np.arange(self.size + 1))
        # A in CSC form: the kernel fills the values (scipy is loaded for ``direct`` only).
        self._data = np.zeros(len(order))
        self._indices = rows[order].astype(np.int64)
        self._indptr = indptr.astype(np.int64)

    def _matrix(self):
        """Return A as a scipy CSC matrix that shares the values the kernel fills."""
        import scipy.sparse as sp
        return sp.csc_matrix((self._data, self._indices, self._indptr),
                             shape=(self.size, self.size))

    def linear_system(self):
        """
        Return copies of A (scipy CSC) and b of the last setpoint solved.

        (A, b) of the last setpoint solved: a copy of A (scipy CSC) and of b (the
        benchmark's literal paper pipeline solves them with scipy's GMRES).
        """
        return self._matrix().copy(), self._rhs.copy()

    # ----- one setpoint ----------------------------------------------------------------
    def solve(self, position, orientation, twist, accel, wrench=None, gravity=None
              ) -> DynamicsResult:
        """
        Solve the inverse dynamics of one platform state.

        Inverse dynamics of one platform state (all vectors in B).

        position: O_P (3,); orientation: unit quaternion (x, y, z, w) or rotation matrix;
        twist: (v of O_P, ω); accel: (a of O_P, α); wrench: (force at O_P, moment about
        O_P) that the surroundings apply ON the platform (default none); gravity: override
        of the instance's gravity.  Raises InputError, KinematicsError or SolverError.
        """
        inputs = self._inputs[0]
        inputs[0:3] = _vector(position, 3, 'position')
        inputs[12:18] = _vector(twist, 6, 'twist')
        inputs[18:24] = _vector(accel, 6, 'acceleration')
        if wrench is None:
            inputs[24:30] = 0.0
        else:
            inputs[24:30] = _vector(wrench, 6, 'wrench')
        inputs[30:33] = self.gravity if gravity is None else _vector(gravity, 3, 'gravity')
        kind = _put_orientation(inputs, orientation)
        out = np.empty(self._out_size)
        kernel = ne.solve_rows.compiled()
        status = kernel(self._inputs, kind, *self._kernel_arguments, 0, 1, out, self._stats,
                        self._info, _NO_ROWS)
        if status == ne.NEEDS_FACTORISATION:
            status = self._solve_direct(out)
        if status != ne.OK:
            self._raise(status, self._info, inputs)
        forces, motion = out[MOTION_SIZE:MOTION_SIZE + 6], LegMotion(out[:MOTION_SIZE])
        motor = (None if self.model.drive is None
                 else self._motor(forces, motion.q, motion.qd, motion.qdd))
        return DynamicsResult(forces, motion, out[MOTION_SIZE + 6:], int(self._stats[0]),
                              float(self._stats[1]), motor)

    def _motor(self, actuator, q, qd, qdd):
        """Apply the drive law to the actuator joint (issue 12), within max_motor_torque."""
        motor = motor_outputs(self.model.drive, actuator, q[..., 3], qd[..., 3], qdd[..., 3])
        check_torque_limit(motor, self.max_motor_torque)
        return motor

    def _solve_direct(self, out):
        """Solve with scipy's sparse LU of the A the kernel assembled (``direct``)."""
        import scipy.sparse.linalg as spla
        try:
            out[MOTION_SIZE + 6:] = spla.splu(self._matrix()).solve(self._rhs)
        except RuntimeError as err:                      # "Factor is exactly singular"
            self._counters[ne.HISTORY] = 0
            raise SolverError(f'the Newton–Euler matrix is singular ({err})') from None
        kernel = ne.complete_setpoint.compiled()
        return kernel(out, self._rhs, self._indptr, self._indices, self._data, self._settings,
                      self._counters, self._history, self._stats, self._info)

    def solve_batch(self, positions, orientations, twists, accels, wrenches=None,
                    gravity=None, *, threads: int | None = None) -> BatchResult:
        """
        Solve the inverse dynamics of N setpoints in parallel.

        Inverse dynamics of N setpoints (leading axis N on every argument; orientations
        as quaternions (N, 4) or matrices (N, 3, 3)), in parallel over contiguous chunks of
        rows, one chunk a thread (``threads``, default BATCH_THREADS: NUMBA_NUM_THREADS or
        the CPUs), each chunk a stream of its own, warm-started along its rows; the
        instance's own stream is not touched, so threads may call this at once.  ``direct``
        solves one row after the other.  Raises the error of the first bad row in row
        order; the error's ``row`` attribute is that row's index.
        """
        positions = _vector(positions, 3, 'position', batch=True)
        count = positions.shape[0]
        inputs = np.empty((count, ne.INPUT_SIZE))
        inputs[:, 0:3] = positions
        inputs[:, 12:18] = _vector(twists, 6, 'twist', count)
        inputs[:, 18:24] = _vector(accels, 6, 'acceleration', count)
        inputs[:, 24:30] = 0.0 if wrenches is None else _vector(wrenches, 6, 'wrench', count)
        inputs[:, 30:33] = self.gravity if gravity is None else _vector(gravity, 3, 'gravity')
        orientations = _floats(orientations, 'orientation')
        if orientations.shape == (count, 4):
            kind = 0
            inputs[:, 3:7] = orientations
        elif orientations.shape == (count, 3, 3):
            kind = 1
            inputs[:, 3:12] = orientations.reshape(count, 9)
        else:
            raise InputError(f'orientation must be quaternions {(count, 4)} or rotation '
                             f'matrices {(count, 3, 3)}, got shape {orientations.shape}')
        threads = BATCH_THREADS if threads is None else int(threads)
        if threads < 1:
            raise ValueError(f'threads must be ≥ 1, got {threads}')
        if self.solver == 'direct':
            forces, q = np.empty((count, 6)), np.empty((count, N_LEGS, 6))
            qd, qdd = np.empty((count, N_LEGS, 6)), np.empty((count, N_LEGS, 6))
            iterations, residual = np.zeros(count, dtype=np.int64), np.zeros(count)
            self._solve_rows_directly(inputs, kind, forces, q, qd, qdd, iterations, residual)
            return BatchResult(forces, q, iterations, residual, qd, qdd,
                               None if self.model.drive is None
                               else self._motor(forces, q, qd, qdd))
        rows = np.empty((count, ne.ROW_SIZE))
        chunks = max(1, min(count // BATCH_MIN_ROWS, threads))
        bounds = np.linspace(0, count, chunks + 1).round().astype(np.int64)
        outcomes = [None] * chunks      # (status, first row not done, info) or an exception
        kernel = ne.solve_rows.compiled()

        def run(chunk):
            start, stop = int(bounds[chunk]), int(bounds[chunk + 1])
            try:
                stream = self._new_stream(self.model.q_home.astype(float),
                                          np.empty((N_LEGS, 6, 6)))
                stats, info = np.zeros(ne.STATS_SIZE), np.zeros(INFO_SIZE)
                status = kernel(inputs, kind, *self._model_arrays, *stream, start, stop,
                                np.empty(self._out_size), stats, info, rows)
                outcomes[chunk] = (status, start + int(stats[2]), info)
            except BaseException as err:    # noqa: B036 — re-raised in the calling thread
                outcomes[chunk] = err

        workers = [threading.Thread(target=run, args=(chunk,), daemon=True)
                   for chunk in range(1, chunks)]
        for worker in workers:
            worker.start()
        try:
            run(0)
        finally:
            for worker in workers:
                worker.join()
        for outcome in outcomes:
            if isinstance(outcome, BaseException):
                raise outcome
        failed = [outcome for outcome in outcomes if outcome[0] != ne.OK]
        bad = failed[0][1] if failed else count
        fields = [rows[:, a:b] for a, b in zip(ne.ROW_OFFSETS, ne.ROW_OFFSETS[1:])]
        forces = np.ascontiguousarray(fields[0])
        q, qd, qdd = (np.ascontiguousarray(f).reshape(count, N_LEGS, 6) for f in fields[1:4])
        iterations = fields[4][:, 0].astype(np.int64)
        residual = np.ascontiguousarray(fields[5][:, 0])
        motor = None
        if self.model.drive is not None:     # the rows before the first failure, in order
            motor = motor_outputs(self.model.drive, forces[:bad], q[:bad, :, 3],
                                  qd[:bad, :, 3], qdd[:bad, :, 3])
            limit = self.max_motor_torque
            beyond = (np.flatnonzero(np.any(~(np.abs(motor.torque) <= limit), axis=1))
                      if limit is not None else ())
            if len(beyond):
                row = int(beyond[0])
                try:                         # the error of that row alone
                    self._motor(forces[row], q[row], qd[row], qdd[row])
                except SolverError as err:
                    err.row = row
                    raise
        if bad < count:
            try:
                self._raise(int(failed[0][0]), failed[0][2], inputs[bad])
            except (InputError, KinematicsError, SolverError) as err:
                err.row = bad
                raise
        return BatchResult(forces, q, iterations, residual, qd, qdd, motor)

    def _solve_rows_directly(self, inputs, kind, forces, q, qd, qdd, iterations, residual):
        stream = InverseDynamics(self.model, formulation=self.formulation, solver='direct',
                                 rtol=self.rtol, gravity=self.gravity,
                                 max_actuator_force=self.max_actuator_force,
                                 max_motor_torque=self.max_motor_torque)
        for row, values in enumerate(inputs):
            orientation = values[3:7] if kind == 0 else values[3:12].reshape(3, 3)
            try:
                result = stream.solve(values[0:3], orientation, values[12:18],
                                      values[18:24], values[24:30], values[30:33])
            except (InputError, KinematicsError, SolverError) as err:
                err.row = row
                raise
            forces[row], q[row] = result.actuator_forces, result.q
            qd[row], qdd[row] = result.motion.qd, result.motion.qdd
            iterations[row], residual[row] = result.solver_iterations, result.residual

    # ----- errors ----------------------------------------------------------------------
    def _raise(self, status, info, inputs):
        """Raise the typed error of a kernel's status code (info and inputs say more)."""
        if status == ne.NON_FINITE:
            name = ('position', 'twist', 'acceleration', 'wrench', 'gravity')[int(info[0])]
            start, stop = ne.FINITE_FIELDS[int(info[0])]
            raise InputError(f'{name} has a non-finite value: {inputs[start:stop].tolist()}',
                             'non_finite')
        if status == ne.NON_FINITE_QUATERNION:
            raise InputError(f'quaternion has a non-finite value: {inputs[3:7].tolist()}',
                             'non_finite')
        if status == ne.BAD_QUATERNION:
            raise InputError(f'quaternion norm is {info[1]:.9g}, not 1 (tolerance '
                             f'{QUATERNION_NORM_TOLERANCE:g})', 'bad_quaternion')
        if status == ne.NON_FINITE_MATRIX:
            raise InputError('rotation matrix has a non-finite value', 'non_finite')
        if status == ne.BAD_ROTATION:
            raise InputError('rotation matrix is not a proper rotation (RᵀR ≠ I or det < 0)',
                             'bad_rotation')
        if status == ne.OVERFLOW:
            raise SolverError('the dynamics overflows: an input is too large to be plausible '
                              '(the right-hand side is not finite)')
        if status == ne.SOLVER_NOT_CONVERGED:
            raise SolverError(f'{self.solver} did not reach the relative residual '
                              f'{self.rtol:g} (got {info[1]:.3g})')
        if status == ne.LEG_BLOCK_SINGULAR:
            raise SolverError('a leg block of the Newton–Euler matrix is singular')
        if status == ne.PLATFORM_BLOCK_SINGULAR:
            raise SolverError('the platform block of the Newton–Euler matrix is singular')
        if status == ne.FORCE_LIMIT:
            raise SolverError(f'leg {int(info[0]) + 1}: actuator force {info[1]:.6g} N beyond '
                              f'the plausibility bound ±{self.max_actuator_force:g} N',
                              'force_limit')
        raise_kinematics_error(status, info, self.model)


def warm_up(model: Model | None = None):
    """
    Load (or compile) the kernels and run each once.

    Make the first real setpoint fast: every kernel has an explicit signature and is compiled,
    or loaded from numba's on-disk cache, when first called; this runs one setpoint through
    every solver and a small batch (which also loads scipy's LU and starts numba's threads).
    The node calls it before it subscribes.  Returns the seconds it took.
    """
    start = time.perf_counter()
    model = model if model is not None else default_model()
    home = model.home_position
    for solver in SOLVERS:
        dynamics = InverseDynamics(model, solver=solver)
        dynamics.solve(home, (0.0, 0.0, 0.0, 1.0), np.zeros(6), np.zeros(6))
        dynamics.solve_batch(np.tile(home, (2, 1)), np.tile([0.0, 0.0, 0.0, 1.0], (2, 1)),
                             np.zeros((2, 6)), np.zeros((2, 6)))
    return time.perf_counter() - start


def _motor_torque_bound(model, bound):
    """max_motor_torque: None or 0 = no bound; a bound needs a drive in the model."""
    if bound is None or bound == 0:
        return None
    if not (bound > 0 and math.isfinite(bound)):
        raise ValueError(f'max_motor_torque must be finite and ≥ 0, got {bound!r}')
    if model.drive is None:
        raise ValueError(f'max_motor_torque {bound:g} N·m needs a drive: the model '
                         f'{model.source} has no actuator.drive section')
    return float(bound)


def _put_orientation(inputs, orientation):
    """Copy a quaternion (kind 0) or a rotation matrix (kind 1) into the inputs."""
    arr = _floats(orientation, 'orientation')
    if arr.shape == (4,):
        inputs[3:7] = arr
        return 0
    if arr.shape == (3, 3):
        inputs[3:12] = arr.ravel()
        return 1
    raise InputError(f'orientation must be quaternions (4,) or rotation matrices (3, 3), '
                     f'got shape {arr.shape}')


def _vector(value, size, name, batch=None):
    """Return a float array of shape (size,), or (N, size) with batch=N (True: any N)."""
    if (batch is None and type(value) is np.ndarray and value.dtype == np.float64
            and value.shape == (size,)):
        return value                   # the usual case of a stream, without a conversion
    arr = _floats(value, name)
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


def _floats(value, name):
    try:
        return np.asarray(value, dtype=float)
    except (TypeError, ValueError) as err:
        raise InputError(f'{name} must be real numbers ({err})') from None
