"""
The node's parameters: their table (defaults, types, descriptions, ranges) and their checks.

``PARAMETERS`` is what ``inverse_dynamics_node`` declares (config/inverse_dynamics_node.yaml
lists the same, doc/node.md describes them); ``parameter_problem`` says what a range or
type descriptor cannot (one of a list, finite, a frame id), at start-up and when set.

Beside the node: imports rcl_interfaces (its descriptors), rclpy's ParameterException and the
core's names of policies, formulations and solvers (``contract``, ``dynamics``).
"""
from __future__ import annotations

import math
import re

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType, SetParametersResult)
from rclpy.exceptions import ParameterException

from .contract import (BASE_FRAME, DEFAULT_INPUT_TIMEOUT, DEFAULT_MAX_TRAJECTORY_POINTS,
                       MISSING_MOTION_POLICIES, PLATFORM_FRAME, PLATFORM_JOINT, SYNC_POLICIES)
from .dynamics import FORMULATIONS, SOLVERS
from .kinematics import SINGULARITY_CONDITION


class StartupError(Exception):
    """A parameter or model file that cannot be used: one line naming it."""


def _range(low, high):
    return {'floating_point_range': [FloatingPointRange(from_value=float(low),
                                                        to_value=float(high), step=0.0)]}


#: name -> (default, type, read_only, description, extra descriptor fields)
PARAMETERS = {
    'model_file': (
        '', ParameterType.PARAMETER_STRING, True,
        "Model YAML file (spec §2–4). '' = the embedded paper model, identical to the "
        'installed share/rrrp_dynamics/config/paper_6rrrprr.yaml. Relative paths are relative '
        'to the working directory.', {}),
    'base_frame': (
        BASE_FRAME, ParameterType.PARAMETER_STRING, True,
        'Frame id of the base frame B: pose, twist and acceleration setpoints must carry it.',
        {}),
    'platform_frame': (
        PLATFORM_FRAME, ParameterType.PARAMETER_STRING, True,
        'Frame id of the platform frame P: an external_wrench in it is rotated into B with '
        'the pose of its setpoint.', {}),
    'gravity': (
        [0.0, 0.0, -9.8], ParameterType.PARAMETER_DOUBLE_ARRAY, True,
        "Gravity g in B (m/s², 3 finite numbers); overrides the model file's gravity.", {}),
    'formulation': (
        'exact', ParameterType.PARAMETER_STRING, True,
        'Newton–Euler formulation: exact (156 unknowns, L3 axial balance) or paper (150).',
        {'additional_constraints': 'one of: ' + ', '.join(FORMULATIONS)}),
    'solver': (
        'gmres', ParameterType.PARAMETER_STRING, True,
        'Linear solver: gmres (warm-started, preconditioned), direct (sparse LU of every '
        'matrix) or block (exact block elimination, leg by leg).',
        {'additional_constraints': 'one of: ' + ', '.join(SOLVERS)}),
    'solver_rtol': (
        1e-10, ParameterType.PARAMETER_DOUBLE, False,
        'Required relative residual |Ax-b|/|b| of the linear solve; a setpoint that misses '
        'it is rejected (solver_not_converged).',
        {**_range(0.0, 0.1), 'additional_constraints': '> 0'}),
    'max_actuator_force': (
        0.0, ParameterType.PARAMETER_DOUBLE, True,
        'Plausibility bound on |f_4jz| (N); results beyond it are rejected (force_limit). '
        "0 = the model's actuator.max_force (1000 N in the paper model).", _range(0.0, 1e12)),
    'max_motor_torque': (
        0.0, ParameterType.PARAMETER_DOUBLE, True,
        'Bound on |τ_m| (N·m) of the drive (model section actuator.drive); setpoints beyond '
        'it are rejected (torque_limit). 0 = no bound. Needs a drive in the model.',
        _range(0.0, 1e12)),
    'input_timeout': (
        DEFAULT_INPUT_TIMEOUT, ParameterType.PARAMETER_DOUBLE, False,
        'Largest |pose stamp − input stamp| (s, > 0) at which a twist, acceleration or '
        'wrench is still used with a pose: an older twist/accel is stale_motion (or zero with '
        'missing_motion zero), an older wrench is dropped (no load); with sync_policy exact, a '
        'pose whose twist/accel has not arrived within it is rejected (missing_motion).',
        {**_range(0.0, 1e6), 'additional_constraints': '> 0'}),
    'sync_policy': (
        'latest', ParameterType.PARAMETER_STRING, False,
        'latest: compute on every pose with the newest twist/accel/wrench. exact: compute only '
        'when pose, twist and accel with the same header.stamp have all arrived.',
        {'additional_constraints': 'one of: ' + ', '.join(SYNC_POLICIES)}),
    'missing_motion': (
        'reject', ParameterType.PARAMETER_STRING, False,
        'A missing or stale twist/accel: reject the setpoint, or take it as zero '
        '(quasi-static feedforward). Only with sync_policy latest.',
        {'additional_constraints': 'one of: ' + ', '.join(MISSING_MOTION_POLICIES)}),
    'publish_joint_wrenches': (
        True, ParameterType.PARAMETER_BOOL, False,
        'Publish the 30 joint_wrenches/leg<j>/joint<i> topics (off for lean deployments).', {}),
    'publish_joint_states': (
        True, ParameterType.PARAMETER_BOOL, False,
        'Publish joint_states (36 leg joint positions and velocities).', {}),
    'condition_warn': (
        1e3, ParameterType.PARAMETER_DOUBLE, False,
        'Diagnostics WARN when the last leg or platform condition number exceeds this (the '
        f'core rejects beyond {SINGULARITY_CONDITION:g}).', _range(1.0, SINGULARITY_CONDITION)),
    'platform_joint_name': (
        PLATFORM_JOINT, ParameterType.PARAMETER_STRING, True,
        'The one joint name of a setpoint message (its joint_names must be [this]).', {}),
    'max_trajectory_points': (
        DEFAULT_MAX_TRAJECTORY_POINTS, ParameterType.PARAMETER_INTEGER, False,
        'Largest setpoint trajectory computed; a longer one is rejected whole '
        '(too_many_points).', {'integer_range': [IntegerRange(from_value=1, to_value=1_000_000,
                                                              step=1)]}),
    'qos_depth': (
        10, ParameterType.PARAMETER_INTEGER, True,
        'History depth of every subscription and publication (reliable, keep-last, volatile).',
        {'integer_range': [IntegerRange(from_value=1, to_value=1000, step=1)]}),
    'diagnostics_period': (
        1.0, ParameterType.PARAMETER_DOUBLE, True,
        'Period of the /diagnostics report (s).', _range(0.01, 3600.0)),
}


def parameter_problem(name: str, value) -> str | None:
    """
    Say why ``value`` is not acceptable for ``name`` (None: fine).

    Ranges and types are also enforced by the descriptors; this covers what they cannot
    express.
    """
    if value is None:           # e.g. `gravity: []` in a params file: a value without a type
        return 'has no value (an empty list has no type)'
    if name == 'sync_policy' and value not in SYNC_POLICIES:
        return f'must be one of {", ".join(SYNC_POLICIES)}, got {value!r}'
    if name == 'missing_motion' and value not in MISSING_MOTION_POLICIES:
        return f'must be one of {", ".join(MISSING_MOTION_POLICIES)}, got {value!r}'
    if name == 'formulation' and value not in FORMULATIONS:
        return f'must be one of {", ".join(FORMULATIONS)}, got {value!r}'
    if name == 'solver' and value not in SOLVERS:
        return f'must be one of {", ".join(SOLVERS)}, got {value!r}'
    if name == 'solver_rtol' and not 0.0 < value < 1.0:
        return f'must be > 0 (and ≤ 0.1), got {value!r}'
    if name in ('base_frame', 'platform_frame', 'platform_joint_name'):
        if not value or value.startswith('/') or any(c.isspace() for c in value):
            return f'must be non-empty, without a leading "/" or spaces, got {value!r}'
    if name == 'gravity':
        if len(value) != 3 or not all(math.isfinite(x) for x in value):
            return f'must be 3 finite numbers, got {list(value)!r}'
    if name in ('input_timeout', 'max_actuator_force', 'max_motor_torque', 'condition_warn',
                'diagnostics_period') and not math.isfinite(value):
        return f'must be finite, got {value!r}'
    if name == 'input_timeout' and not value > 0.0:      # SetpointStream.configure's bound
        return f'must be > 0 s, got {value!r}'
    return None


def parameter_exception_text(err) -> str:
    """Return rclpy's message without the parameter name it appends (``…: qos_depth``)."""
    text = str(err)
    appended = re.search(r': ([A-Za-z_][\w.]*)$', text)
    if appended and appended.group(1) in text[:appended.start()]:
        return text[:appended.start()]
    return text


# ----- on a node --------------------------------------------------------------------------
def declare_parameters(node) -> dict:
    """Declare every parameter on ``node``; return their values, or raise StartupError."""
    values = {}
    for name, (default, ptype, read_only, description, extra) in PARAMETERS.items():
        descriptor = ParameterDescriptor(name=name, type=ptype, description=description,
                                         read_only=read_only, **extra)
        try:
            value = node.declare_parameter(name, default, descriptor).value
        except ParameterException as err:
            raise StartupError(f'parameter {name}: {parameter_exception_text(err)}') from None
        problem = parameter_problem(name, value)
        if problem:
            raise StartupError(f'parameter {name}: {problem}')
        values[name] = value
    return values


def warn_unknown_overrides(node):
    """Warn of every override (a parameter file's, -p) that names no parameter of ``node``."""
    # A typo in a parameter file would otherwise pass silently.
    overrides = getattr(node, '_parameter_overrides', {}) or {}
    for name in sorted(n for n in overrides if not node.has_parameter(n)):
        node.get_logger().warning(f'ignoring unknown parameter {name!r}')


def validate_parameters(parameters) -> SetParametersResult:
    """Check parameters being set (rclpy's on-set callback): the first problem refuses all."""
    for param in parameters:
        if param.name not in PARAMETERS:
            continue
        try:
            problem = parameter_problem(param.name, param.value)
        except (TypeError, ValueError):
            problem = f'wrong type {type(param.value).__name__}'
        if problem:
            return SetParametersResult(successful=False,
                                       reason=f'parameter {param.name}: {problem}')
    return SetParametersResult(successful=True)
