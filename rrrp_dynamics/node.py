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
Trajectories run on a worker thread (``trajectory_worker``); counts live in the stream's
``counters``; ``diagnostics`` makes the report, ``node_main`` is the console script.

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

Beside the tools: imports rclpy, ``node_parameters`` and the core (``errors``, ``model``,
``dynamics``, ``setpoints``, ``contract``, ``cdr``, ``outputs``, ``diagnostics``,
``trajectory_worker``, ``node_profile``), never the command line or the bag tools.
"""
from __future__ import annotations

import functools
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import AccelStamped, PoseStamped, TwistStamped, WrenchStamped
import numpy as np
import rclpy
from rclpy.event_handler import PublisherEventCallbacks
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory, MultiDOFJointTrajectory

from . import cdr
from . import kernel_cache
from .cdr_fallback import Fallback
from .contract import (ACTUATOR_NAMES, CORE_REASONS, DEFAULT_INPUT_TIMEOUT,  # noqa: F401
                       DEFAULT_MAX_TRAJECTORY_POINTS, DIAGNOSTICS, EFFORTS, FORCES,
                       INPUTS as INPUT_TOPICS, JOINT_STATE_NAMES, JOINT_STATES, JOINT_WRENCHES,
                       MISSING_MOTION_POLICIES, MOTOR_CURRENTS, MOTOR_EFFORTS, MOTOR_NAMES,
                       NODE_NAME, NODE_REASONS, NS, RECEIVED, REJECT_REASONS, STREAM_REASONS,
                       SYNC_POLICIES, TRAJECTORY, TRAJECTORY_REASONS,
                       TRAJECTORY_REJECT_REASONS, WRENCH_JOINTS)
from .contract import PLATFORM_JOINT as DEFAULT_PLATFORM_JOINT  # noqa: F401
from .diagnostics import counter_values, DiagnosticsReport, drive_summary, NodeStats
from .dynamics import InverseDynamics, warm_up
from .errors import ModelError
from .model import default_model, load_model
from .node_parameters import (declare_parameters, PARAMETERS,  # noqa: F401 (re-exported)
                              StartupError, validate_parameters, warn_unknown_overrides)
from .node_profile import stage_timing_hook
from .outputs import OutputMessages
from .setpoints import Computed, SetpointStream, TrajectoryComputed
from .trajectory_worker import SUPERSEDED, TrajectoryWorker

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
#: topics, a large part of the executor's work a message.  A subscriber with an incompatible
#: QoS or type is still reported on its own side, and the input subscriptions keep their
#: handlers (a controller whose setpoints cannot arrive is logged).
_NO_EVENT_HANDLERS = PublisherEventCallbacks(use_default_callbacks=False)
#: diagnostics' levels (OK, WARN, ERROR) as DiagnosticStatus has them.
_LEVELS = (DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR)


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
        params = declare_parameters(self)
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
        self._publish_states = params['publish_joint_states']
        self._stats = NodeStats()
        self._report = DiagnosticsReport(params['condition_warn'], params['diagnostics_period'])
        self._profile = stage_timing_hook()      # None unless RRRP_NODE_PROFILE is set

        depth = params['qos_depth']
        # Reliable keep-last: a bounded queue (no unbounded memory when the node falls
        # behind: the oldest samples are overwritten) without losses on a healthy link.
        self._qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                               reliability=ReliabilityPolicy.RELIABLE,
                               durability=DurabilityPolicy.VOLATILE)
        self._pub_forces = self._output(Float64MultiArray, FORCES)
        self._pub_efforts = self._output(JointState, EFFORTS)
        self._create_motor_publishers()
        self._pub_states = None
        if self._publish_states:
            self._pub_states = self._output(JointState, JOINT_STATES)
        self._wrench_pubs = None
        if params['publish_joint_wrenches']:
            self._create_wrench_publishers()
        self._pub_trajectory = self._output(JointTrajectory, TRAJECTORY)
        self._pub_diag = self._output(DiagnosticArray, DIAGNOSTICS)

        # The output messages, pre-serialised (outputs: the offline replay's encoder too); the
        # worker has its own, since a template is rewritten in place for each message.
        self._outputs = OutputMessages()
        self._trajectory_outputs = OutputMessages()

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
        # Trajectories are computed on a thread of their own: single setpoints keep flowing.
        self._worker = TrajectoryWorker(self._compute_trajectory, self._supersede_trajectory)
        self.create_timer(params['diagnostics_period'], self._publish_diagnostics)

        self.add_on_set_parameters_callback(validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)
        warn_unknown_overrides(self)
        if self._stream.exact and self._stream.missing_motion == 'zero':
            self.get_logger().warning("missing_motion 'zero' has no effect with sync_policy "
                                      "'exact' (which waits for pose, twist and accel)")
        self.get_logger().info(
            f'ready: model {self._model_source}, formulation {params["formulation"]}, solver '
            f'{params["solver"]}, sync_policy {params["sync_policy"]}, frames '
            f'{self._base_frame}/{self._platform_frame}, QoS reliable keep-last {depth}, '
            f'drive {"on" if self._drive is not None else "off"}')

    # ----- parameters --------------------------------------------------------------------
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
                self._report.condition_warn = float(value)
            elif name == 'publish_joint_states':
                self._publish_states = bool(value)
                if value and self._pub_states is None:
                    self._pub_states = self._output(JointState, JOINT_STATES)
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
        return self.create_publisher(msg_type, topic.name, self._qos,
                                     event_callbacks=_NO_EVENT_HANDLERS)

    def _create_motor_publishers(self):
        """Create motor_efforts (and motor_currents with K_t) when the model has a drive."""
        self._pub_motor = self._pub_currents = None
        if self._drive is None:
            return
        self._pub_motor = self._output(JointState, MOTOR_EFFORTS)
        if self._drive.torque_constant is not None:
            self._pub_currents = self._output(Float64MultiArray, MOTOR_CURRENTS)

    def _create_wrench_publishers(self):
        self._wrench_pubs = [self._output(WrenchStamped, topic) for topic in JOINT_WRENCHES]

    # ----- public read-only state (tests, introspection) ---------------------------------
    @property
    def dynamics(self) -> InverseDynamics:
        return self._dyn

    @property
    def profile(self):
        """Return the stage timing RRRP_NODE_PROFILE asks for (a StageProfile), or None."""
        return self._profile

    def counters(self) -> dict:
        """
        Return the counters as in /diagnostics.

        computed, rejected, rejected.<reason>, received.<input>, malformed.<input>,
        trajectory_computed, trajectory_rejected(.<reason>) as in /diagnostics.
        """
        return self._counts(self._stream.counters.snapshot())

    def trajectories_idle(self) -> bool:
        """Return whether no trajectory is waiting for or being computed by the worker."""
        return self._worker.idle()

    def destroy_node(self):
        """Let a trajectory being computed end (and its answer go out), then destroy."""
        worker = getattr(self, '_worker', None)
        if worker is not None:
            worker.stop()
        super().destroy_node()

    @staticmethod
    def _counts(snapshot: dict) -> dict:
        return counter_values(snapshot, REJECT_REASONS, TRAJECTORY_REJECT_REASONS, RECEIVED,
                              tuple(INPUTS))

    # ----- input callbacks: CDR bytes → the stream → outcomes ---------------------------------
    def _feed(self, method, decode, data, kind):
        profile = self._profile
        if profile is None:
            self._feed_one(method, decode, data, kind, None)
            return
        profile.begin()
        try:
            self._feed_one(method, decode, data, kind, profile)
        finally:
            profile.end()

    def _feed_one(self, method, decode, data, kind, profile):
        t0 = time.perf_counter_ns()
        try:
            try:
                item = decode(data)
            except cdr.CdrError as err:
                outcomes = self._stream.malformed(kind, str(err))
            else:
                if profile is not None:
                    profile.mark('decode')
                if kind == 'setpoint' and len(item.counts) != 1:
                    # Counted and its settings taken now; computed on the worker.
                    self._worker.submit((self._stream.trajectory_request(item, threads=1),
                                         t0))
                    return
                outcomes = method(item)
        except Exception as err:   # noqa: BLE001 — a message must never crash the node
            self._internal_error(err)
            return
        if profile is not None:
            profile.mark('core')
        self._handle(outcomes, t0)
        if profile is not None:
            profile.mark('publish')

    def _internal_error(self, err, computed=False):
        """Count and log an unexpected error on a setpoint (``computed``: after the core)."""
        self._stream.counters.reject('internal_error', computed)
        self._note_rejected('internal_error', f'{type(err).__name__}: {err}')
        self.get_logger().error(f'unexpected error on a setpoint: {err!r}',
                                throttle_duration_sec=5.0)

    # ----- trajectories: on the worker thread --------------------------------------------
    def _compute_trajectory(self, job):
        """Answer a setpoint message of N ≠ 1 points: a feedforward_trajectory (worker)."""
        request, t0 = job
        cpu = time.thread_time_ns() if self._profile is not None else 0
        computed = False
        try:
            outcome = request.run()
            if not isinstance(outcome, TrajectoryComputed):
                self._reject_trajectory(outcome.reason, outcome.message)
                return
            computed = True
            result = outcome.result
            self._pub_trajectory.publish(self._trajectory_outputs.trajectory(
                outcome.stamp, result, outcome.times))
        except Exception as err:   # noqa: BLE001 — a message must never crash the node
            self._stream.counters.reject_trajectory('internal_error', computed)
            self._reject_trajectory('internal_error', f'{type(err).__name__}: {err}')
            return
        st = self._stats
        st.trajectory_points = len(result.actuator_forces)
        st.trajectory_time = time.perf_counter_ns() - t0
        if self._profile is not None:
            self._profile.timed('trajectory', cpu)

    def _supersede_trajectory(self, job):
        """Give up a trajectory still waiting for the worker: a newer one arrived."""
        request, _ = job
        self._stream.counters.reject_trajectory(SUPERSEDED)
        self._reject_trajectory(SUPERSEDED, f'stamp {request.item.stamp / _NS:.9f} s: a newer '
                                'trajectory arrived before it was started')

    def _reject_trajectory(self, reason, message):
        self._stats.trajectory_last_error = f'{reason}: {message}'
        self.get_logger().warning(f'setpoint trajectory rejected ({reason}): {message}',
                                  throttle_duration_sec=1.0)

    # ----- single setpoints --------------------------------------------------------------
    def _handle(self, outcomes, t0):
        """Publish every computed setpoint, log every rejected one (the stream counted it)."""
        for outcome in outcomes:
            if outcome.wrench_dropped:
                self.get_logger().warning(
                    'external_wrench dropped: its stamp is more than input_timeout from the '
                    'pose stamp; computing without load', throttle_duration_sec=1.0)
            if isinstance(outcome, Computed):
                self._publish_computed(outcome, t0)
            else:
                self._note_rejected(outcome.reason, outcome.message)

    def _publish_computed(self, outcome, t0):
        result, motion = outcome.result, outcome.result.motion
        wrenches = self._wrench_pubs is not None
        try:
            if not (np.isfinite(result.actuator_forces).all() and np.isfinite(motion.q).all()
                    and np.isfinite(motion.qd).all()
                    and (not wrenches or np.isfinite(result.joint_wrenches).all())):
                self._stream.counters.reject('non_finite_result', computed=True)
                self._note_rejected('non_finite_result', 'the core returned a non-finite value')
                return
            self._publish(outcome.stamp, result, wrenches)
        except Exception as err:   # noqa: BLE001 — a message must never crash the node
            self._internal_error(err, computed=True)
            return
        self._stats.published(outcome, time.perf_counter_ns() - t0,
                              self.get_clock().now().nanoseconds)

    def _publish(self, stamp_ns, result, wrenches):
        # An output without a subscriber is not written (DDS would write it for nobody).
        outputs = self._outputs
        states = self._pub_states if self._publish_states else None
        for topic, pub in ((FORCES, self._pub_forces), (EFFORTS, self._pub_efforts),
                           (MOTOR_EFFORTS, self._pub_motor),
                           (MOTOR_CURRENTS, self._pub_currents), (JOINT_STATES, states)):
            if pub is not None and pub.get_subscription_count():
                pub.publish(outputs.encode(topic, stamp_ns, result))
        if wrenches:
            matched = [pub.get_subscription_count() for pub in self._wrench_pubs]
            if any(matched):
                messages = outputs.joint_wrenches(stamp_ns, result)
                for pub, data, subscribed in zip(self._wrench_pubs, messages, matched):
                    if subscribed:
                        pub.publish(data)

    def _note_rejected(self, reason, message):
        """Keep and log a rejected setpoint's reason (counted where it was rejected)."""
        self._stats.rejected(reason, message)
        self.get_logger().warning(f'setpoint rejected ({reason}): {message}',
                                  throttle_duration_sec=1.0)

    # ----- diagnostics -----------------------------------------------------------------------
    def _publish_diagnostics(self):
        cpu = time.thread_time_ns() if self._profile is not None else 0
        try:
            now = self.get_clock().now()
            snapshot = self._stream.counters.snapshot()
            counts = self._counts(snapshot)
            counts.update({key: snapshot[key]
                           for key in ('wrench_dropped', 'motion_zeroed', 'ignored_inputs')})
            level, message, values = self._report.make(
                counts, self._stats, now_ns=now.nanoseconds,
                pending=self._stream.pending_setpoints, sync_policy=self._stream.sync_policy,
                model=self._model_source,
                drive=drive_summary(self._drive, self._dyn.max_motor_torque))
            status = DiagnosticStatus(
                level=_LEVELS[level], message=message, hardware_id=self._model_source,
                name=f'{self.get_fully_qualified_name().lstrip("/")}: inverse dynamics',
                values=[KeyValue(key=k, value=v) for k, v in values])
            array = DiagnosticArray(status=[status])
            array.header.stamp = now.to_msg()
            self._pub_diag.publish(array)
        except Exception as err:   # noqa: BLE001 — a report must never crash the node
            self._stream.counters.report_failed()
            self.get_logger().error(f'unexpected error in the diagnostics report: {err!r}',
                                    throttle_duration_sec=5.0)
        if self._profile is not None:
            self._profile.timed('diagnostics', cpu)


def main(args=None) -> int:
    """Run the console script ``inverse_dynamics_node`` (node_main.main, which imports this)."""
    from .node_main import main as run
    return run(args)
