"""
Inverse dynamics of the whole manipulator: the Python face of the compiled core.

``InverseDynamics.solve`` checks the shapes of one setpoint, copies it into a preallocated
input vector and calls one compiled kernel (``newton_euler.solve_rows`` on that one row:
validation, IK, link motion, the Newton–Euler system A·x = b of paper Eqs. 14–24 and its
solve); errors come back as status codes and are raised here as the typed errors of
``errors``.  ``solve_batch`` runs the same kernel over contiguous parts of a table in
threads of its own (the kernel releases the GIL).  The numbering of the unknowns, the
equations and the input vector is ``system_layout``'s, which also builds the sparsity
pattern of A (CSC); the ``direct`` solver factorises A with scipy's sparse LU.  The kernels
take the model and a stream as named tuples (``kernel_state``).  The results are
``results``'; the argument checks ``input_checks``'.  The actuator forces are the rigid
body's plus the legs' friction at q̇4 (``model.leg_friction``, added by the kernel), and
they are what the drive law and max_actuator_force see; the joint wrenches (x) stay the
rigid body's.

Core (no ROS): imports ``drive``, ``dynamics_regressor`` (``regressor``), ``errors``,
``input_checks``, ``kernel_state``, ``kinematics``, ``model``, ``newton_euler``, ``results``,
``rotation``, ``system_layout``; numba and scipy.
"""
from __future__ import annotations

import time

import numba
import numpy as np

from . import dynamics_regressor
from . import newton_euler as ne
from .batch_threads import check_threads, in_parts, MIN_ROWS
from .drive import check_torque_limit, motor_outputs
from .errors import InputError, KinematicsError, SolverError
from .input_checks import (motor_torque_bound, orientation_of, put_orientation, put_orientations,
                           vector)
from .kernel_state import checked, fields, ModelArrays, StreamState
from .kinematics import INFO_SIZE, LegKinematics, LegMotion, raise_kinematics_error
from .model import default_model, Model, N_LEGS
from .results import batch_fields, BatchResult, DynamicsResult
from .rotation import QUATERNION_NORM_TOLERANCE
from .system_layout import (FINITE_FIELD_NAMES, FINITE_FIELDS, INPUT, INPUT_SIZE, JOINT_BLOCKS,
                            JOINT_FRAMES as _JOINT_FRAMES, JOINT_NUMBERS, OUT_FORCES, out_size,
                            OUT_X, ROW_SIZE, sparsity_pattern, STAT_ITERATIONS, STAT_RESIDUAL,
                            STAT_ROWS, STATS_SIZE, system_size)

__all__ = ['BatchResult', 'DynamicsResult', 'FORMULATIONS', 'InverseDynamics',
           'JOINT_FRAMES', 'JOINT_NUMBERS', 'SOLVERS', 'warm_up']

FORMULATIONS = ('exact', 'paper')
SOLVERS = ('gmres', 'direct', 'block')
#: Frame index (0-based) of the joints that carry unknowns: joints 1, 2, 4, 5, 6.
JOINT_FRAMES = list(_JOINT_FRAMES)
_LEG_LINKS = ('L1', 'L2', 'L3', 'L4', 'L5')
_SOLVER_CODES = {'gmres': ne.GMRES, 'direct': ne.DIRECT, 'block': ne.BLOCK}
#: solve_batch gives each thread a contiguous chunk of at least this many rows (a chunk
#: starts cold: IK from q_home, no GMRES history); a shorter table is one stream, solved
#: exactly as ``solve`` one row after the other would.
BATCH_MIN_ROWS = MIN_ROWS
#: solve_batch's threads by default: NUMBA_NUM_THREADS, else the CPUs numba sees.
BATCH_THREADS = numba.config.NUMBA_NUM_THREADS
_NO_ROWS = np.empty((0, ROW_SIZE))
_POSITION, _TWIST, _ACCELERATION = INPUT['position'], INPUT['twist'], INPUT['acceleration']
_WRENCH, _GRAVITY, _QUATERNION = INPUT['wrench'], INPUT['gravity'], INPUT['quaternion']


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
        self.max_motor_torque = motor_torque_bound(self.model, max_motor_torque)
        self.kinematics = LegKinematics(self.model)
        self.size = system_size(formulation == 'exact')
        links = [self.model.links[name] for name in _LEG_LINKS]
        platform = self.model.links['MP']
        src, sign, indices, indptr = sparsity_pattern(formulation == 'exact')
        self._model_arrays = checked(ModelArrays(
            legs=self.kinematics.geometry,
            mass=np.array([link.mass for link in links], float),
            inertia=np.array([link.inertia for link in links], float),
            platform_mass=float(platform.mass),
            platform_com=np.array(platform.com, float),
            platform_inertia=np.array(platform.inertia, float),
            leg_viscous_friction=np.array(self.model.leg_viscous_friction, float),
            leg_coulomb_friction=np.array(self.model.leg_coulomb_friction, float),
            leg_coulomb_velocity=np.array(self.model.leg_coulomb_velocity, float),
            src=src, sign=sign, indices=indices, indptr=indptr, settings=self._settings,
            solver=_SOLVER_CODES[solver], exact=formulation == 'exact'))
        # The stream's state and work arrays (the kernel fills them in place).
        self._stream = self._new_stream(self.kinematics.warm, self.kinematics.warm_inverse)
        self._stream_fields = fields(self._stream)
        self._out_size = out_size(formulation == 'exact')   # motion, actuator forces, x
        self._inputs = np.zeros((1, INPUT_SIZE))
        self._stats = np.zeros(STATS_SIZE)
        self._info = np.zeros(INFO_SIZE)
        self.reset()

    def _new_stream(self, q_warm, inverse_warm) -> StreamState:
        """Return a new stream's state and work arrays (cold)."""
        unknowns = ne.LEG_UNKNOWNS
        return checked(StreamState(
            q_warm=q_warm, inverse_warm=inverse_warm,
            q_history=np.zeros((3, N_LEGS * 6)),               # the last IK solutions
            counters=np.zeros(ne.COUNTERS, dtype=np.int64), history=np.zeros((3, self.size)),
            joint_origins=np.zeros((N_LEGS, JOINT_BLOCKS, 3)),  # the preconditioner
            joint_axes=np.zeros((N_LEGS, JOINT_BLOCKS, 3, 3)),
            leg_lu=np.zeros((N_LEGS, unknowns, unknowns)),
            leg_pivots=np.zeros((N_LEGS, unknowns), dtype=np.int64),
            leg_n=np.zeros((N_LEGS, unknowns)), platform_lu=np.zeros((N_LEGS, N_LEGS)),
            platform_pivots=np.zeros(N_LEGS, dtype=np.int64),
            data=np.zeros(len(self._model_arrays.src)), rhs=np.zeros(self.size)))

    @property
    def _model_arrays(self) -> ModelArrays:
        """Return the model's arrays that the kernels take (setting it sets their fields)."""
        return self._model

    @_model_arrays.setter
    def _model_arrays(self, model: ModelArrays):
        self._model = checked(model)
        self._model_fields = fields(model)

    @property
    def _counters(self):
        return self._stream.counters

    @property
    def _preconditioner(self):
        """Return the stream's preconditioner arrays (newton_euler.block_factor's order)."""
        return self._stream.preconditioner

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

    def _matrix(self):
        """Return A as a scipy CSC matrix that shares the values the kernel fills."""
        import scipy.sparse as sp
        model = self._model_arrays
        return sp.csc_matrix((self._stream.data, model.indices, model.indptr),
                             shape=(self.size, self.size))

    def linear_system(self):
        """
        Return copies of A (scipy CSC) and b of the last setpoint solved.

        (A, b) of the last setpoint solved: a copy of A (scipy CSC) and of b (the
        benchmark's literal paper pipeline solves them with scipy's GMRES).
        """
        return self._matrix().copy(), self._stream.rhs.copy()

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
        inputs[_POSITION] = vector(position, 3, 'position')
        inputs[_TWIST] = vector(twist, 6, 'twist')
        inputs[_ACCELERATION] = vector(accel, 6, 'acceleration')
        if wrench is None:
            inputs[_WRENCH] = 0.0
        else:
            inputs[_WRENCH] = vector(wrench, 6, 'wrench')
        inputs[_GRAVITY] = self.gravity if gravity is None else vector(gravity, 3, 'gravity')
        kind = put_orientation(inputs, orientation)
        out = np.empty(self._out_size)
        kernel = ne.solve_rows.compiled()
        status = kernel(self._inputs, kind, self._model_fields, self._stream_fields, 0, 1, out,
                        self._stats, self._info, _NO_ROWS)
        if status == ne.NEEDS_FACTORISATION:
            status = self._solve_direct(out)
        if status != ne.OK:
            self._raise(status, self._info, inputs)
        forces, motion = out[OUT_FORCES:OUT_X], LegMotion(out[:OUT_FORCES])
        motor = (None if self.model.drive is None
                 else self._motor(forces, motion.q, motion.qd, motion.qdd))
        return DynamicsResult(forces, motion, out[OUT_X:], int(self._stats[STAT_ITERATIONS]),
                              float(self._stats[STAT_RESIDUAL]), motor)

    def _motor(self, actuator, q, qd, qdd):
        """Apply the drive law to the actuator joint, within max_motor_torque."""
        motor = motor_outputs(self.model.drive, actuator, q[..., 3], qd[..., 3], qdd[..., 3])
        check_torque_limit(motor, self.max_motor_torque)
        return motor

    def _solve_direct(self, out):
        """Solve with scipy's sparse LU of the A the kernel assembled (``direct``)."""
        import scipy.sparse.linalg as spla
        try:
            out[OUT_X:] = spla.splu(self._matrix()).solve(self._stream.rhs)
        except RuntimeError as err:                      # "Factor is exactly singular"
            self._counters[ne.HISTORY] = 0
            raise SolverError(f'the Newton–Euler matrix is singular ({err})') from None
        kernel = ne.complete_setpoint.compiled()
        return kernel(self._model_fields, self._stream_fields, out, self._stats, self._info)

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
        positions = vector(positions, 3, 'position', batch=True)
        count = positions.shape[0]
        inputs = np.empty((count, INPUT_SIZE))
        inputs[:, _POSITION] = positions
        inputs[:, _TWIST] = vector(twists, 6, 'twist', count)
        inputs[:, _ACCELERATION] = vector(accels, 6, 'acceleration', count)
        inputs[:, _WRENCH] = 0.0 if wrenches is None else vector(wrenches, 6, 'wrench', count)
        inputs[:, _GRAVITY] = (self.gravity if gravity is None
                               else vector(gravity, 3, 'gravity'))
        kind = put_orientations(inputs, orientations)
        threads = check_threads(BATCH_THREADS if threads is None else threads)
        if self.solver == 'direct':
            forces, q = np.empty((count, 6)), np.empty((count, N_LEGS, 6))
            qd, qdd = np.empty((count, N_LEGS, 6)), np.empty((count, N_LEGS, 6))
            iterations, residual = np.zeros(count, dtype=np.int64), np.zeros(count)
            self._solve_rows_directly(inputs, kind, forces, q, qd, qdd, iterations, residual)
            return BatchResult(forces, q, iterations, residual, qd, qdd,
                               None if self.model.drive is None
                               else self._motor(forces, q, qd, qdd))
        rows = np.empty((count, ROW_SIZE))
        kernel = ne.solve_rows.compiled()

        def run(start, stop):          # (status, first row not done, info)
            stream = self._new_stream(self.model.q_home.astype(float),
                                      np.empty((N_LEGS, 6, 6)))
            stats, info = np.zeros(STATS_SIZE), np.zeros(INFO_SIZE)
            status = kernel(inputs, kind, self._model_fields, fields(stream), start, stop,
                            np.empty(self._out_size), stats, info, rows)
            return status, start + int(stats[STAT_ROWS]), info

        outcomes = in_parts(count, threads, run, BATCH_MIN_ROWS)
        failed = [outcome for outcome in outcomes if outcome[0] != ne.OK]
        bad = failed[0][1] if failed else count
        forces, q, qd, qdd, iterations, residual = batch_fields(rows)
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
            try:
                result = stream.solve(values[_POSITION], orientation_of(values, kind),
                                      values[_TWIST], values[_ACCELERATION], values[_WRENCH],
                                      values[_GRAVITY])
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
            name = FINITE_FIELD_NAMES[int(info[0])]
            start, stop = FINITE_FIELDS[int(info[0])]
            raise InputError(f'{name} has a non-finite value: {inputs[start:stop].tolist()}',
                             'non_finite')
        if status == ne.NON_FINITE_QUATERNION:
            raise InputError('quaternion has a non-finite value: '
                             f'{inputs[_QUATERNION].tolist()}', 'non_finite')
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

    # ----- the regressor (issue 20) ------------------------------------------------------
    def regressor(self, setpoints, params=('payload',), *, forces=None,
                  threads: int | None = None):
        """
        Return the dynamics regressor of N setpoints: forces = Y·π + f_0 (doc/regressor.md).

        setpoints: an (N, INPUT_SIZE) input table (system_layout.INPUT_FIELDS, the
        orientation a quaternion (x, y, z, w) in the first four of its field), or the
        arguments of ``solve_batch`` (positions, orientations, twists, accels[, wrenches[,
        gravity]]); params: parameter set names (inertial_parameters: payload, links,
        friction, drive; with drive Y gives the motor currents, the power flow's direction
        from ``forces`` (N, 6) or else the model's forces).  Returns a
        ``dynamics_regressor.Regressor``: row 6·i + j is setpoint i, leg j; π =
        inertial_parameters.parameter_vector(model, params).  Threads as solve_batch.
        """
        return dynamics_regressor.regressor(self.model, self._model_arrays, self._new_stream,
                                            self._raise, setpoints, params, self.gravity,
                                            forces=forces, threads=threads)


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
