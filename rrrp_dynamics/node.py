"""
The ROS 2 node: topic-driven inverse-dynamics feedforward (issue 3).

A thin layer: setpoint messages → ``setpoints.SetpointStream`` (the input semantics, shared
with offline bag replay) → ``InverseDynamics.solve`` → messages.  It holds no physics.
Every ``pose_setpoint`` (and every one-point ``setpoint`` message) is one setpoint: it is
either computed (and its outputs published, stamped with the pose's ``header.stamp``) or
rejected and counted under exactly one reason; nothing non-finite is ever published and no
message can crash the node.

Topics (relative names: namespaces and remapping apply)::

    in   pose_setpoint     geometry_msgs/PoseStamped     pose of P in B
    in   twist_setpoint    geometry_msgs/TwistStamped    (v of O_P, ω) in B
    in   accel_setpoint    geometry_msgs/AccelStamped    (a of O_P, α) in B
    in   external_wrench   geometry_msgs/WrenchStamped   wrench ON the platform at O_P, in B or P
    in   setpoint          trajectory_msgs/MultiDOFJointTrajectory   pose, twist, accel in one:
                           one point = one setpoint, N ≠ 1 points = a trajectory
    out  actuator_forces   std_msgs/Float64MultiArray    f_4jz (N), legs 1..6
    out  actuator_efforts  sensor_msgs/JointState        leg<j>_actuator: q4, q̇4, f_4jz
    out  motor_efforts     sensor_msgs/JointState        leg<j>_motor: θ_m, ω_m, τ_m (drive)
    out  motor_currents    std_msgs/Float64MultiArray    i_m (A), legs 1..6 (drive with K_t)
    out  joint_states      sensor_msgs/JointState        leg<j>_joint<i>: q, q̇ (36 joints)
    out  joint_wrenches/leg<j>/joint<i>  geometry_msgs/WrenchStamped  in F_ij about O_ij
    out  feedforward_trajectory  trajectory_msgs/JointTrajectory  per point of a trajectory:
                           leg<j>_actuator q4, q̇4, q̈4, f_4jz
    out  /diagnostics      diagnostic_msgs/DiagnosticArray

Inputs are subscribed raw and decoded from their CDR bytes (``cdr``); outputs are published
pre-serialised: the same standard messages on the wire, without rclpy's conversions.

Rejection reasons, checked in this order (the first failing check names the reason):
``wrong_frame``, ``non_finite``, ``bad_quaternion`` of the pose; ``stamp_regression`` /
``duplicate_stamp``; ``missing_motion`` / ``stale_motion``, ``wrong_frame``, ``non_finite`` of the
twist and the acceleration; ``wrench_frame``, ``non_finite`` of the wrench; then the core's
reasons (``ik_not_converged``, ``stroke_limit``, ``leg_singularity``, ``platform_singularity``,
``solver_not_converged``, ``force_limit``, ``torque_limit``, ``bad_input``), and
``internal_error`` for anything unexpected.  A ``setpoint`` message adds ``wrong_joint``
(joint_names is not [platform_joint_name]) and ``mismatched_lengths`` (not one transform
and zero or one velocity and acceleration); an undecodable message is
``malformed_message``.  See doc/node.md for the full contract.

Beside the tools: imports rclpy, its executor (``executor``) and the core (``errors``,
``model``, ``kinematics``, ``dynamics``, ``setpoints``, ``cdr``), never the command line or
the bag tools.
"""
from __future__ import annotations

import contextlib
import functools
import math
import re
import signal
import sys
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import AccelStamped, PoseStamped, TwistStamped, WrenchStamped
import numpy as np
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType, SetParametersResult)
import rclpy
from rclpy.event_handler import PublisherEventCallbacks
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from rclpy.utilities import remove_ros_args
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory, MultiDOFJointTrajectory

from . import cdr
from . import kernel_cache
from .cdr_fallback import Fallback
from .contract import (ACTUATOR_NAMES, CORE_REASONS, DEFAULT_INPUT_TIMEOUT,  # noqa: F401
                       DEFAULT_MAX_TRAJECTORY_POINTS, INPUTS as INPUT_TOPICS, JOINT_STATE_NAMES,
                       MISSING_MOTION_POLICIES, MOTOR_NAMES, NODE_NAME, NODE_REASONS, NS,
                       RECEIVED, REJECT_REASONS, STREAM_REASONS, SYNC_POLICIES,
                       TRAJECTORY_REASONS, TRAJECTORY_REJECT_REASONS, WRENCH_JOINTS)
from .contract import PLATFORM_JOINT as DEFAULT_PLATFORM_JOINT
from .dynamics import FORMULATIONS, InverseDynamics, SOLVERS, warm_up
from .errors import ModelError
from .executor import SetpointExecutor
from .kinematics import ACTUATED_JOINT, SINGULARITY_CONDITION
from .model import default_model, load_model, N_LEGS
from .setpoints import Computed, SetpointStream, TrajectoryComputed

#: The ROS message class of each input (contract.INPUTS), for the subscriptions and the
#: CDR fallback.
_MESSAGE_TYPES = {'twist': TwistStamped, 'accel': AccelStamped, 'wrench': WrenchStamped,
                  'setpoint': MultiDOFJointTrajectory, 'pose': PoseStamped}
#: cdr.decode's fallback in the node: rclpy's deserialiser (one warning a process).
CDR_FALLBACK = Fallback(lambda kind, raw: deserialize_message(raw, _MESSAGE_TYPES[kind]),
                        lambda text: rclpy.logging.get_logger(NODE_NAME).warning(text))


#: Inputs: the stream's method, the decoder (cdr.decode with rclpy's fallback) and the
#: topic, in subscription order.
INPUTS = {kind: (topic.name, functools.partial(cdr.decode, kind, fallback=CDR_FALLBACK),
                 _MESSAGE_TYPES[kind])
          for kind, topic in INPUT_TOPICS.items()}

_NS = NS
#: No QoS-event handlers on the outputs: rclpy gives every publisher two by default
#: (incompatible QoS, incompatible type), and the executor adds every handler to its wait set
#: on every wait — 10 of the 22 waitables of the node's outputs, 60 for the joint-wrench
#: topics; the handlers were about a third of the executor's ~250 µs a message.  A subscriber
#: with an incompatible QoS or type is still reported on its own side, and the input
#: subscriptions keep their handlers (a controller whose setpoints cannot arrive is logged).
_NO_EVENT_HANDLERS = PublisherEventCallbacks(use_default_callbacks=False)


class StartupError(Exception):
    """A parameter or model file that cannot be used: one line naming it."""


# ----- parameters ----------------------------------------------------------------------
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
        'base', ParameterType.PARAMETER_STRING, True,
        'Frame id of the base frame B: pose, twist and acceleration setpoints must carry it.',
        {}),
    'platform_frame': (
        'platform', ParameterType.PARAMETER_STRING, True,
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
        DEFAULT_PLATFORM_JOINT, ParameterType.PARAMETER_STRING, True,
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


def _parameter_problem(name: str, value) -> str | None:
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


def _parameter_exception_text(err: ParameterException) -> str:
    """Return rclpy's message without the parameter name it appends (``…: qos_depth``)."""
    text = str(err)
    appended = re.search(r': ([A-Za-z_][\w.]*)$', text)
    if appended and appended.group(1) in text[:appended.start()]:
        return text[:appended.start()]
    return text


# ----- statistics ----------------------------------------------------------------------
class _Stats:
    """Counters and last values shown in /diagnostics (touched by executor callbacks only)."""

    def __init__(self):
        self.computed = 0
        self.rejected = 0
        self.by_reason = dict.fromkeys(REJECT_REASONS, 0)
        self.last_error = ''
        self.last_rejected = False       # the most recent decision was a rejection
        self.period_rejected = 0         # rejections since the last diagnostics report
        self.period_wrench_dropped = 0
        self.wrench_dropped = 0          # as far as logged (the stream counts them)
        self.solver_iterations = None
        self.residual = None
        self.ik_iterations = None
        self.leg_condition = None
        self.platform_condition = None
        self.time_last = 0
        self.time_sum = 0
        self.time_max = 0
        self.ages = {'twist': None, 'accel': None, 'wrench': None}
        self.pose_latency = None         # node clock at computation − pose stamp (ns)
        self.last_computed_clock = None  # node clock (ns) of the last computed setpoint
        self.trajectory_last_error = ''
        self.trajectory_points = None    # of the last trajectory computed
        self.trajectory_time = None      # ns, its message entry -> published
        self.period_trajectory_rejected = 0
        self.last_outcome = None         # the last Computed, read at the next report

    def settle(self):
        """Fill the last values from the last computed setpoint (kept on the hot path)."""
        outcome, self.last_outcome = self.last_outcome, None
        if outcome is None:
            return
        result, motion = outcome.result, outcome.result.motion
        self.solver_iterations = result.solver_iterations
        self.residual = result.residual
        self.ik_iterations = motion.ik_iterations
        self.leg_condition = float(np.max(motion.leg_condition))
        self.platform_condition = float(motion.platform_condition)
        self.ages.update(outcome.ages)


class InverseDynamicsNode(Node):
    """Subscribes setpoints, runs the core on each pose, publishes forces and diagnostics."""

    def __init__(self, node_name: str = NODE_NAME, **kwargs):
        super().__init__(node_name, **kwargs)
        try:
            self._setup()
        except BaseException:
            self.destroy_node()
            raise

    def _setup(self):
        params = self._declare_parameters()
        self._base_frame = params['base_frame']
        self._platform_frame = params['platform_frame']
        if self._base_frame == self._platform_frame:
            raise StartupError(f'parameter platform_frame: must differ from base_frame '
                               f'({self._base_frame!r})')
        try:
            model = load_model(params['model_file']) if params['model_file'] else default_model()
        except ModelError as err:
            raise StartupError(f'parameter model_file: {err}') from None
        if params['max_motor_torque'] > 0 and model.drive is None:
            raise StartupError(f'parameter max_motor_torque: {params["max_motor_torque"]:g} N·m '
                               f'needs a drive, and the model {model.source} has no '
                               'actuator.drive section')
        force = params['max_actuator_force']
        try:
            self._dyn = InverseDynamics(
                model, formulation=params['formulation'], solver=params['solver'],
                rtol=params['solver_rtol'], gravity=list(params['gravity']),
                max_actuator_force=force if force > 0 else None,
                max_motor_torque=params['max_motor_torque'])
        except ValueError as err:
            raise StartupError(f'bad solver options: {err}') from None
        self._model_source = model.source
        self._drive = model.drive

        # The input semantics (sync policies, stamps, validation): setpoints.SetpointStream.
        self._stream = SetpointStream(self._dyn, params['sync_policy'], params['missing_motion'],
                                      params['input_timeout'], self._base_frame,
                                      self._platform_frame, params['platform_joint_name'],
                                      params['max_trajectory_points'])
        self._condition_warn = params['condition_warn']
        self._publish_states = params['publish_joint_states']
        self._stats = _Stats()

        depth = params['qos_depth']
        # Reliable keep-last: a bounded queue (no unbounded memory when the node falls
        # behind: the oldest samples are overwritten) without losses on a healthy link.
        self._qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                               reliability=ReliabilityPolicy.RELIABLE,
                               durability=DurabilityPolicy.VOLATILE)
        self._pub_forces = self._output(Float64MultiArray, 'actuator_forces')
        self._pub_efforts = self._output(JointState, 'actuator_efforts')
        self._create_motor_publishers()
        self._pub_states = None
        if self._publish_states:
            self._pub_states = self._output(JointState, 'joint_states')
        self._wrench_pubs = None
        if params['publish_joint_wrenches']:
            self._create_wrench_publishers()
        self._pub_trajectory = self._output(JointTrajectory, 'feedforward_trajectory')
        self._pub_diag = self._output(DiagnosticArray, '/diagnostics')

        # The output messages, pre-serialised: their values are written into CDR templates.
        self._forces_msg = cdr.float64_multi_array('leg', N_LEGS)
        self._efforts_msg = cdr.joint_state(ACTUATOR_NAMES)
        self._states_msg = cdr.joint_state(JOINT_STATE_NAMES, effort=False)
        self._trajectory_msg = cdr.JointTrajectoryMessage(ACTUATOR_NAMES)

        # A first start after an install that did not compile them compiles the kernels:
        # say so, and how long it takes, before the node goes quiet for it.
        kernel_cache.prepare(self.get_logger().info)
        self.get_logger().info(f'core kernels warmed up in {warm_up(model):.2f} s')
        # Raw subscriptions (CDR bytes, decoded by cdr), the pose last: the executor runs the
        # ready callbacks of one wait in the order the subscriptions were created, so a
        # pose (or setpoint message) that arrives with its twist, accel and wrench is
        # computed with them.
        for kind, (topic, decode, msg_type) in INPUTS.items():
            method = getattr(self._stream, kind)
            self.create_subscription(
                msg_type, topic,
                lambda data, m=method, d=decode, k=kind: self._feed(m, d, data, k),
                self._qos, raw=True)
        self._diag_period = params['diagnostics_period']
        self.create_timer(self._diag_period, self._publish_diagnostics)

        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)
        self._warn_unknown_overrides()
        if self._stream.exact and self._stream.missing_motion == 'zero':
            self.get_logger().warning("missing_motion 'zero' has no effect with sync_policy "
                                      "'exact' (which waits for pose, twist and accel)")
        self.get_logger().info(
            f'ready: model {self._model_source}, formulation {params["formulation"]}, solver '
            f'{params["solver"]}, sync_policy {params["sync_policy"]}, frames '
            f'{self._base_frame}/{self._platform_frame}, QoS reliable keep-last {depth}, '
            f'drive {"on" if self._drive is not None else "off"}')

    # ----- parameters --------------------------------------------------------------------
    def _declare_parameters(self) -> dict:
        values = {}
        for name, (default, ptype, read_only, description, extra) in PARAMETERS.items():
            descriptor = ParameterDescriptor(name=name, type=ptype, description=description,
                                             read_only=read_only, **extra)
            try:
                value = self.declare_parameter(name, default, descriptor).value
            except ParameterException as err:
                raise StartupError(f'parameter {name}: {_parameter_exception_text(err)}'
                                   ) from None
            problem = _parameter_problem(name, value)
            if problem:
                raise StartupError(f'parameter {name}: {problem}')
            values[name] = value
        return values

    def _warn_unknown_overrides(self):
        # A typo in a parameter file would otherwise pass silently.
        overrides = getattr(self, '_parameter_overrides', {}) or {}
        for name in sorted(n for n in overrides if not self.has_parameter(n)):
            self.get_logger().warning(f'ignoring unknown parameter {name!r}')

    def _validate_parameters(self, parameters) -> SetParametersResult:
        for param in parameters:
            if param.name not in PARAMETERS:
                continue
            try:
                problem = _parameter_problem(param.name, param.value)
            except (TypeError, ValueError):
                problem = f'wrong type {type(param.value).__name__}'
            if problem:
                return SetParametersResult(successful=False,
                                           reason=f'parameter {param.name}: {problem}')
        return SetParametersResult(successful=True)

    def _apply_parameters(self, parameters):
        for param in parameters:
            name, value = param.name, param.value
            stream = self._stream
            if name in ('input_timeout', 'sync_policy', 'missing_motion'):
                settings = {'sync_policy': stream.sync_policy,
                            'missing_motion': stream.missing_motion,
                            'input_timeout': stream.timeout / _NS, name: value}
                self._handle(stream.configure(**settings), time.perf_counter_ns())
            elif name == 'solver_rtol':
                self._dyn.rtol = float(value)
            elif name == 'max_trajectory_points':
                stream.max_trajectory_points = int(value)
            elif name == 'condition_warn':
                self._condition_warn = float(value)
            elif name == 'publish_joint_states':
                self._publish_states = bool(value)
                if value and self._pub_states is None:
                    self._pub_states = self._output(JointState, 'joint_states')
            elif name == 'publish_joint_wrenches':
                if value and self._wrench_pubs is None:
                    self._create_wrench_publishers()
                elif not value and self._wrench_pubs is not None:
                    pubs, self._wrench_pubs = self._wrench_pubs, None
                    for pub in pubs:
                        self.destroy_publisher(pub)
            else:
                continue
            self.get_logger().info(f'parameter {name} set to {value!r}')
        names = {param.name for param in parameters}
        if (names & {'sync_policy', 'missing_motion'} and self._stream.exact
                and self._stream.missing_motion == 'zero'):
            self.get_logger().warning("missing_motion 'zero' has no effect with sync_policy "
                                      "'exact'")

    def _output(self, msg_type, topic):
        return self.create_publisher(msg_type, topic, self._qos,
                                     event_callbacks=_NO_EVENT_HANDLERS)

    def _create_motor_publishers(self):
        """Create motor_efforts (and motor_currents with K_t) when the model has a drive."""
        self._pub_motor = self._pub_currents = None
        if self._drive is None:
            return
        self._pub_motor = self._output(JointState, 'motor_efforts')
        self._motor_msg = cdr.joint_state(MOTOR_NAMES)
        if self._drive.torque_constant is not None:
            self._pub_currents = self._output(Float64MultiArray, 'motor_currents')
            self._currents_msg = cdr.float64_multi_array('leg', N_LEGS)

    def _publish_motor(self, stamp_ns, motor):
        if self._pub_motor.get_subscription_count():
            message = self._motor_msg
            fields = message.arrays
            fields['position'][:] = motor.angle
            fields['velocity'][:] = motor.velocity
            fields['effort'][:] = motor.torque
            self._pub_motor.publish(message.serialized(stamp_ns))
        if self._pub_currents is not None and self._pub_currents.get_subscription_count():
            self._currents_msg.arrays['data'][:] = motor.current
            self._pub_currents.publish(self._currents_msg.serialized())

    def _create_wrench_publishers(self):
        self._wrench_pubs = [self._output(WrenchStamped, f'joint_wrenches/leg{j}/joint{i}')
                             for j, i in WRENCH_JOINTS]
        self._wrench_msgs = cdr.WrenchStampedMessages([f'leg{j}_joint{i}'
                                                       for j, i in WRENCH_JOINTS])

    # ----- public read-only state (tests, introspection) ---------------------------------
    @property
    def dynamics(self) -> InverseDynamics:
        return self._dyn

    def counters(self) -> dict:
        """
        Return the counters as in /diagnostics.

        computed, rejected, rejected.<reason>, received.<input>, malformed.<input>,
        trajectory_computed, trajectory_rejected(.<reason>) as in /diagnostics.
        """
        st, counts = self._stats, self._stream.counters
        out = {'computed': st.computed, 'rejected': st.rejected}
        out.update({f'rejected.{r}': n for r, n in st.by_reason.items()})
        out.update({f'received.{t}': counts.received[t] for t in RECEIVED})
        out.update({f'malformed.{t}': counts.malformed[t] for t in INPUTS})
        out['trajectory_computed'] = counts.trajectories
        out['trajectory_rejected'] = sum(counts.trajectory_rejected.values())
        out.update({f'trajectory_rejected.{r}': counts.trajectory_rejected[r]
                    for r in TRAJECTORY_REJECT_REASONS})
        return out

    # ----- input callbacks: CDR bytes → the stream → outcomes ---------------------------------
    def _feed(self, method, decode, data, kind):
        t0 = time.perf_counter_ns()
        try:
            try:
                item = decode(data)
            except cdr.CdrError as err:
                outcomes = self._stream.malformed(kind, str(err))
            else:
                if kind == 'setpoint' and len(item.counts) != 1:
                    self._trajectory(item, t0)
                    return
                outcomes = method(item)
        except Exception as err:   # noqa: BLE001 — a message must never crash the node
            self._reject('internal_error', f'{type(err).__name__}: {err}')
            self.get_logger().error(f'unexpected error on a setpoint: {err!r}',
                                    throttle_duration_sec=5.0)
            return
        self._handle(outcomes, t0)

    def _trajectory(self, item, t0):
        """Answer a setpoint message of N ≠ 1 points: a feedforward_trajectory."""
        try:
            outcome = self._stream.trajectory(item)
            if not isinstance(outcome, TrajectoryComputed):
                self._reject_trajectory(outcome.reason, outcome.message)
                return
            result = outcome.result
            q4, qd4, qdd4 = (a[:, :, ACTUATED_JOINT] for a in (result.q, result.qd, result.qdd))
            self._pub_trajectory.publish(self._trajectory_msg.serialized(
                outcome.stamp, q4, qd4, qdd4, result.actuator_forces, outcome.times))
        except Exception as err:   # noqa: BLE001 — a message must never crash the node
            self._stream.counters.trajectory_rejected['internal_error'] += 1
            self._reject_trajectory('internal_error', f'{type(err).__name__}: {err}')
            return
        st = self._stats
        st.trajectory_points = len(result.actuator_forces)
        st.trajectory_time = time.perf_counter_ns() - t0

    def _reject_trajectory(self, reason, message):
        st = self._stats
        st.trajectory_last_error = f'{reason}: {message}'
        st.period_trajectory_rejected += 1
        self.get_logger().warning(f'setpoint trajectory rejected ({reason}): {message}',
                                  throttle_duration_sec=1.0)

    def _handle(self, outcomes, t0):
        """Publish every computed setpoint, count every rejected one."""
        dropped = self._stream.counters.wrench_dropped - self._stats.wrench_dropped
        if dropped:
            self._stats.wrench_dropped += dropped
            self._stats.period_wrench_dropped += dropped
            self.get_logger().warning(
                'external_wrench dropped: its stamp is more than input_timeout from the pose '
                'stamp; computing without load', throttle_duration_sec=1.0)
        for outcome in outcomes:
            if isinstance(outcome, Computed):
                self._publish_computed(outcome, t0)
            else:
                self._reject(outcome.reason, outcome.message)

    def _publish_computed(self, outcome, t0):
        result, motion = outcome.result, outcome.result.motion
        wrenches = self._wrench_pubs is not None
        try:
            if not (np.isfinite(result.actuator_forces).all() and np.isfinite(motion.q).all()
                    and np.isfinite(motion.qd).all()
                    and (not wrenches or np.isfinite(result.joint_wrenches).all())):
                self._reject('non_finite_result', 'the core returned a non-finite value')
                return
            stamp = outcome.stamp
            self._publish(stamp, result, wrenches)
        except Exception as err:   # noqa: BLE001 — a message must never crash the node
            self._reject('internal_error', f'{type(err).__name__}: {err}')
            self.get_logger().error(f'unexpected error on a setpoint: {err!r}',
                                    throttle_duration_sec=5.0)
            return
        st = self._stats
        elapsed = time.perf_counter_ns() - t0
        st.computed += 1
        st.last_rejected = False
        st.time_last = elapsed
        st.time_sum += elapsed
        st.time_max = max(st.time_max, elapsed)
        st.last_outcome = outcome
        now = self.get_clock().now().nanoseconds
        st.pose_latency = now - outcome.stamp
        st.last_computed_clock = now

    def _publish(self, stamp_ns, result, wrenches):
        # An output without a subscriber is not written (≈ 12 µs of DDS each, doc/node.md).
        forces, motion = result.actuator_forces, result.motion
        if self._pub_forces.get_subscription_count():
            message = self._forces_msg
            message.arrays['data'][:] = forces
            self._pub_forces.publish(message.serialized())
        if self._pub_efforts.get_subscription_count():
            message = self._efforts_msg
            fields = message.arrays
            fields['position'][:] = motion.q[:, ACTUATED_JOINT]
            fields['velocity'][:] = motion.qd[:, ACTUATED_JOINT]
            fields['effort'][:] = forces
            self._pub_efforts.publish(message.serialized(stamp_ns))
        if self._pub_motor is not None:
            self._publish_motor(stamp_ns, result.motor)
        if (self._publish_states and self._pub_states is not None
                and self._pub_states.get_subscription_count()):
            message = self._states_msg
            message.arrays['position'][:] = motion.q.ravel()
            message.arrays['velocity'][:] = motion.qd.ravel()
            self._pub_states.publish(message.serialized(stamp_ns))
        if wrenches:
            matched = [pub.get_subscription_count() for pub in self._wrench_pubs]
            if any(matched):
                messages = self._wrench_msgs.serialized(stamp_ns,
                                                        result.joint_wrenches.reshape(-1, 6))
                for pub, data, subscribed in zip(self._wrench_pubs, messages, matched):
                    if subscribed:
                        pub.publish(data)

    def _reject(self, reason, message):
        st = self._stats
        if reason not in st.by_reason:
            st.by_reason[reason] = 0        # a reason a future core may add
        st.by_reason[reason] += 1
        st.rejected += 1
        st.period_rejected += 1
        st.last_rejected = True
        st.last_error = f'{reason}: {message}'
        self.get_logger().warning(f'setpoint rejected ({reason}): {message}',
                                  throttle_duration_sec=1.0)

    # ----- diagnostics -----------------------------------------------------------------------
    def _publish_diagnostics(self):
        st = self._stats
        st.settle()
        now = self.get_clock().now()
        level, message = DiagnosticStatus.OK, f'{st.computed} setpoints computed'
        warnings = []
        if st.computed == 0 and st.rejected == 0:
            message = 'waiting for pose_setpoint'
        worst = max((c for c in (st.leg_condition, st.platform_condition) if c is not None),
                    default=None)
        if worst is not None and worst > self._condition_warn:
            warnings.append(f'near a singularity: condition number {worst:.3g} > '
                            f'condition_warn {self._condition_warn:g}')
        if st.period_rejected:
            warnings.append(f'{st.period_rejected} setpoints rejected in the last '
                            f'{self._diag_period:g} s')
        if st.period_wrench_dropped:
            warnings.append(f'{st.period_wrench_dropped} stale external_wrench dropped')
        if st.period_trajectory_rejected:
            warnings.append(f'{st.period_trajectory_rejected} setpoint trajectories rejected in '
                            f'the last {self._diag_period:g} s')
        if warnings:
            level, message = DiagnosticStatus.WARN, '; '.join(warnings)
        if st.last_rejected:
            level, message = DiagnosticStatus.ERROR, f'last setpoint rejected: {st.last_error}'
        st.period_rejected = st.period_wrench_dropped = st.period_trajectory_rejected = 0

        def fmt(value, spec='.6g'):
            return '' if value is None else format(value, spec)

        def seconds(ns):
            return '' if ns is None else format(ns / _NS, '.6g')

        mean = st.time_sum / st.computed if st.computed else None
        counts = self.counters()
        since = (None if st.last_computed_clock is None
                 else now.nanoseconds - st.last_computed_clock)
        values = [
            ('computed', str(st.computed)),
            ('rejected', str(st.rejected)),
            *((f'rejected.{reason}', str(n)) for reason, n in st.by_reason.items()),
            ('last_error', st.last_error),
            *((key, str(n)) for key, n in counts.items() if key.startswith('trajectory_')),
            ('trajectory_last_error', st.trajectory_last_error),
            ('trajectory_points_last', fmt(st.trajectory_points, 'd')),
            ('trajectory_time_last_ms', fmt(None if st.trajectory_time is None
                                            else st.trajectory_time / 1e6, '.4f')),
            ('solver_iterations', fmt(st.solver_iterations, 'd')),
            ('solver_residual', fmt(st.residual, '.3e')),
            ('ik_iterations', fmt(st.ik_iterations, 'd')),
            ('leg_condition_max', fmt(st.leg_condition)),
            ('platform_condition', fmt(st.platform_condition)),
            ('condition_warn', format(self._condition_warn, 'g')),
            ('compute_time_last_ms', fmt(st.time_last / 1e6 if st.computed else None, '.4f')),
            ('compute_time_mean_ms', fmt(None if mean is None else mean / 1e6, '.4f')),
            ('compute_time_max_ms', fmt(st.time_max / 1e6 if st.computed else None, '.4f')),
            ('input_age.twist_s', seconds(st.ages['twist'])),
            ('input_age.accel_s', seconds(st.ages['accel'])),
            ('input_age.wrench_s', seconds(st.ages['wrench'])),
            ('pose_latency_s', seconds(st.pose_latency)),
            ('time_since_last_computed_s', seconds(since)),
            ('wrench_dropped', str(st.wrench_dropped)),
            ('motion_zeroed', str(self._stream.counters.motion_zeroed)),
            ('ignored_inputs', str(self._stream.counters.ignored_inputs)),
            ('pending_setpoints', str(self._stream.pending_setpoints)),
            *((key, str(n)) for key, n in counts.items()
              if key.startswith(('received.', 'malformed.'))),
            ('sync_policy', self._stream.sync_policy),
            ('model', self._model_source),
            ('drive', self._drive_summary()),
        ]
        status = DiagnosticStatus(
            level=level, name=f'{self.get_fully_qualified_name().lstrip("/")}: inverse dynamics',
            message=message, hardware_id=self._model_source,
            values=[KeyValue(key=k, value=v) for k, v in values])
        array = DiagnosticArray(status=[status])
        array.header.stamp = now.to_msg()
        self._pub_diag.publish(array)

    def _drive_summary(self) -> str:
        """/diagnostics value ``drive``: off, or on with its ratio and torque bound."""
        if self._drive is None:
            return 'off'
        bound = self._dyn.max_motor_torque
        return (f'on: k = {self._drive.ratio:.6g} rad/m, motor currents '
                f'{"on" if self._drive.torque_constant is not None else "off"}, '
                f'max_motor_torque {"off" if bound is None else format(bound, "g") + " N·m"}')


# ----- executable ----------------------------------------------------------------------------
USAGE = f"""usage: {NODE_NAME} [--ros-args [-p NAME:=VALUE] [--params-file FILE] [-r FROM:=TO]]

Inverse-dynamics feedforward node of the 6-RR-RP-RR manipulator (package rrrp_dynamics).
Parameters: {', '.join(PARAMETERS)}.
"""


def _rcl_message(err) -> str:
    """Return rcl's error text on one line, without its source locations."""
    text = re.sub(r',? at /\S+:\d+', '', str(err))
    return ' '.join(text.split())


def _error(message: str) -> int:
    print(f'{NODE_NAME}: error: {message}', file=sys.stderr, flush=True)
    return 2


class _SignalState:
    rclpy_handles_them = False     # set once rclpy.init() has installed its handlers


_signals = _SignalState()


def _on_stop_signal(signum, frame):
    """
    Handle SIGINT/SIGTERM at the Python level, after rclpy's handler.

    rclpy's handler, installed by rclpy.init(), shuts the context down first and then calls
    this one.  Before rclpy.init(): KeyboardInterrupt (main() exits 0).  Afterwards nothing:
    the context shutdown stops spin(), and a KeyboardInterrupt would only break off the
    clean-up (a second Ctrl-C, or ``ros2 launch`` under ``timeout -s INT`` which signals the
    process group and the node: a traceback and exit -2 from inside destroy_node()).
    """
    if not _signals.rclpy_handles_them:
        raise KeyboardInterrupt


def _stop_quietly_on_signals():
    # Before rclpy.init(), which keeps this handler as the one it chains to.
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, _on_stop_signal)
        signal.signal(signal.SIGTERM, _on_stop_signal)


def _ignore_stop_signals():
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)


@contextlib.contextmanager
def _signals_held():
    stop = {signal.SIGINT, signal.SIGTERM}
    held = threading.current_thread() is threading.main_thread()
    if held:
        signal.pthread_sigmask(signal.SIG_BLOCK, stop)
    try:
        yield
    finally:
        if held:
            signal.pthread_sigmask(signal.SIG_UNBLOCK, stop)


def main(args=None) -> int:
    """
    Run the console script ``inverse_dynamics_node``.

    Console script ``inverse_dynamics_node``: spin until Ctrl-C / SIGTERM (exit 0);
    a bad parameter or model file exits with one line on stderr and code 2.
    """
    argv = sys.argv if args is None else list(args)
    try:
        extra = remove_ros_args(argv)[1:]
    except Exception as err:   # noqa: BLE001 — RCLInvalidROSArgsError: bad --ros-args
        return _error(_rcl_message(err))
    if '-h' in extra or '--help' in extra:
        print(USAGE, end='')
        return 0
    if extra:
        return _error(f'unexpected arguments {extra} (ROS arguments go after --ros-args)')
    _stop_quietly_on_signals()
    try:
        # The default signal handlers (SIGINT and SIGTERM) shut the context down, which
        # ends spin() with ExternalShutdownException: both are a clean stop.  A signal that
        # shut the context down while the executor is made would leave a half-made one (an
        # RCLError, and a traceback from its __del__): signals are held back until it exists.
        # Held in this thread before any other exists, they are held in rclpy's threads
        # (which inherit the mask) for good, and delivered here when released.
        # Not rclpy.experimental.EventsExecutor (rclpy 7.1.6), although it took 0.3–0.6 ms
        # less CPU a setpoint in bench/node_latency.py and runs callbacks in arrival order:
        # its spin() runs no callback, at 100 % CPU, and ignores SIGINT/SIGTERM; spun with
        # spin_once it works, but its event queue has no bound: +104 MB of RSS in
        # test_robust_flood's 30 s flood, where SingleThreadedExecutor grows by 20 kB.
        with _signals_held():
            rclpy.init(args=argv)
            _signals.rclpy_handles_them = True
            executor = SetpointExecutor()
    except Exception as err:   # noqa: BLE001 — RCLError: unparsable --ros-args, params file
        return _error(_rcl_message(err))
    node = None
    try:
        try:
            node = InverseDynamicsNode()
        except StartupError as err:
            return _error(str(err))
        except ParameterException as err:      # e.g. use_sim_time of a wrong type
            return _error(f'bad parameter: {_parameter_exception_text(err)}')
        except Exception:
            if not rclpy.ok():         # a signal arrived during start-up
                return 0
            raise
        executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:
        if rclpy.ok():
            raise
        # A signal at the end of start-up shut the context down: a clean stop too.
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        # Python's finalisation puts SIGINT back to SIG_DFL (a late Ctrl-C: exit -2); an
        # ignored signal it leaves alone.
        _ignore_stop_signals()
    return 0


if __name__ == '__main__':
    sys.exit(main())
