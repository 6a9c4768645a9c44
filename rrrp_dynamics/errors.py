"""
Typed errors of the core.

Every error that a setpoint can cause carries a short machine-readable ``reason`` (what the
node counts rejects by) and a human sentence (``str(err)``).  ``ModelError`` is raised at
start-up only: it names the model file, the key and the reason.

The bottom of the package: imports nothing of it.
"""


class RrrpError(ValueError):
    """Base of every error of this package."""

    reason = 'error'


class ModelError(RrrpError):
    """A model file or mapping that cannot be used: names the file, the key and why."""

    reason = 'bad_model'

    def __init__(self, source: str, key: str, why: str):
        self.source, self.key, self.why = source, key, why
        super().__init__(f'{source}: {key}: {why}' if key else f'{source}: {why}')


class SetpointError(RrrpError):
    """A setpoint that cannot be computed (bad numbers, unreachable pose, solver failure)."""

    def __init__(self, message: str, reason: str | None = None):
        if reason is not None:
            self.reason = reason
        super().__init__(message)


class InputError(SetpointError):
    """Non-finite numbers, a zero or non-unit quaternion, a wrong shape."""

    reason = 'bad_input'


class KinematicsError(SetpointError):
    """
    The pose is outside what the legs can do; ``leg`` is 1-based (None: not leg-specific).

    Reasons: ``ik_not_converged``, ``stroke_limit``, ``leg_singularity``,
    ``platform_singularity``.
    """

    def __init__(self, message: str, reason: str, leg: int | None = None):
        self.leg = leg
        super().__init__(message, reason)


class SolverError(SetpointError):
    """
    The linear system was not solved, or its result is not plausible.

    Reasons: the required residual was not reached (``solver_not_converged``), or the result
    is beyond the plausibility bound (``force_limit``) or a motor torque beyond
    ``max_motor_torque`` (``torque_limit``, with a drive).
    """

    reason = 'solver_not_converged'
