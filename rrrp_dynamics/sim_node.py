"""
The twin over ROS: ``hexapod_sim_node``, the MuJoCo plant (``plant``) as a ROS robot.

Topics (relative names: namespaces and remapping apply)::

    in   commands          std_msgs/Float64MultiArray  six leg forces (N), leg order, data
                           only (forward_command_controller's convention), held until the
                           next; not six numbers or not finite: refused, counted, the force
                           stays what it was
    in   external_wrench   geometry_msgs/WrenchStamped  the load on the platform (force at
                           O_P, moment about O_P) in base_frame, or platform_frame (rotated
                           with the twin's pose)
    out  joint_states      sensor_msgs/JointState  all 36 joints measured (leg<j>_joint<i>:
                           q, q̇; effort: the force applied on joint 4 over the period that
                           ended at the stamp, 0 elsewhere)
    out  platform_pose     geometry_msgs/PoseStamped  ground truth: P in B (base_frame)
    out  /clock            rosgraph_msgs/Clock  the sim time, when use_sim_time is true
    out  /diagnostics      the counts (contract.SIM_COUNTS, refused.<reason>)

Every message of a period is stamped with its sim time t_k = k/rate.  Two modes:

- ``lock_step``: after publishing period k the twin advances one period (its dt steps,
  the command held) on the first command that arrives — deterministic, for tests and
  bags; with ``wait_for_wrench`` also only once the external_wrench stamped t_k (or later)
  has arrived.  While it waits it publishes the state again every ``resend_period`` s
  (counted ``resent``: a subscriber that was not matched yet gets it).
- ``real_time``: from the first command on (period 0 is published and waits for it, as
  in lock-step), a thread steps one period every 1/rate s of the wall clock with the
  newest command; a command older than ``command_timeout`` is zero force, counted
  ``stale``; a period with no new command since the last is counted ``held``; a period
  begun more than one period late is counted ``overruns``.

Both start once a controller is there (``commands`` has a publisher, ``joint_states``
``wait_for_subscribers`` subscribers), at ``start_pose`` with ``start_twist`` (every leg
joint from the IK), at rest at home by default, and stop stepping after ``duration`` s of
sim time (0: never).

Beside the node: imports rclpy and the messages, ``sim_ros``, the twin's tools (``plant``,
``simulate``: the physics) and the core (``contract``, ``dynamics``, ``model``,
``rotation``).
"""
from __future__ import annotations

import sys
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped, WrenchStamped
import numpy as np
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from . import describe
from .contract import (ACTUATED_JOINT, BASE_FRAME, CLOCK, COMMAND_REASONS, COMMANDS,
                       DIAGNOSTICS, INPUTS, JOINT_STATE_NAMES, JOINT_STATES, NS,
                       PLATFORM_FRAME, PLATFORM_POSE, SIM_COUNTS, SIM_MODES, SIM_NODE_NAME)
from .dynamics import InverseDynamics
from .errors import ModelError
from .model import default_model, load_model, N_LEGS
from .node_parameters import StartupError
from .plant import Plant, PlantError
from .rotation import matrix_to_quaternion, quaternion_to_matrix
from .sim_ros import (declare, run_node, set_stamp, stamp_ns, steady_timer, tick_ns,
                      UNSET_DOUBLES)
from .simulate import assemble_at, SimulationError

PARAMETERS = {
    'model_file': ('', "Model YAML file ('' = the embedded paper model)."),
    'mode': ('lock_step', 'lock_step (one period per command) or real_time (wall clock).'),
    'rate': (1000.0, 'Control rate (Hz): the twin advances 1/rate s a period.'),
    'dt': (describe.TIMESTEP, "The twin's time step (s); 1/rate must be a whole number of it."),
    'integrator': (describe.INTEGRATOR, "MuJoCo's integrator: implicitfast, RK4 or Euler."),
    'gravity': (UNSET_DOUBLES, "Gravity in B (m/s², 3 numbers; default: the model's)."),
    'start_pose': (UNSET_DOUBLES, 'x, y, z, qx, qy, qz, qw of P in B to start at (default: '
                                  'home, at rest).'),
    'start_twist': (UNSET_DOUBLES, 'v of O_P, ω in B to start with (default: at rest).'),
    'command_timeout': (0.1, 'real_time: a command older than this (s) is zero force.'),
    'wait_for_wrench': (False, 'lock_step: step only once the external_wrench of the period '
                               'has arrived (a player that publishes the load every tick).'),
    'wait_for_subscribers': (1, 'Start once joint_states has this many subscribers (the '
                                'controller, a recorder).'),
    'duration': (0.0, 'Stop stepping after this many seconds of sim time (0: never).'),
    'resend_period': (1.0, 'lock_step: publish the state again after this many seconds '
                           'without a command.'),
    'base_frame': (BASE_FRAME, 'Frame id of B (platform_pose, a wrench in B).'),
    'platform_frame': (PLATFORM_FRAME, 'Frame id of P (a wrench in P).'),
    'qos_depth': (10, 'History depth of every topic (reliable, keep-last).'),
    'diagnostics_period': (1.0, 'Period of the /diagnostics report (s).'),
}


class HexapodSimNode(Node):
    """The MuJoCo twin stepped by ROS commands (module docstring)."""

    def __init__(self, node_name: str = SIM_NODE_NAME, **kwargs):
        super().__init__(node_name, **kwargs)
        self._thread = None
        self._running = False
        try:
            self._setup()
        except BaseException:
            self.destroy_node()
            raise

    # ----- set-up --------------------------------------------------------------------------
    def _setup(self):
        p = declare(self, PARAMETERS)
        if p['mode'] not in SIM_MODES:
            raise StartupError(f'parameter mode: must be one of {", ".join(SIM_MODES)}, '
                               f'got {p["mode"]!r}')
        for name in ('rate', 'dt', 'command_timeout', 'resend_period', 'diagnostics_period'):
            if not (np.isfinite(p[name]) and p[name] > 0):
                raise StartupError(f'parameter {name}: must be a positive number, got '
                                   f'{p[name]!r}')
        try:
            model = load_model(p['model_file']) if p['model_file'] else default_model()
        except ModelError as err:
            raise StartupError(f'parameter model_file: {err}') from None
        gravity = model.gravity if p['gravity'] is None else np.asarray(p['gravity'], float)
        if gravity.shape != (3,) or not np.all(np.isfinite(gravity)):
            raise StartupError(f'parameter gravity: must be 3 finite numbers, got '
                               f'{p["gravity"]!r}')
        self._steps = int(round(1.0 / p['rate'] / p['dt']))
        if self._steps < 1 or abs(self._steps * p['dt'] * p['rate'] - 1.0) > 1e-9:
            raise StartupError(f'parameter rate: the period 1/{p["rate"]:g} s is not a whole '
                               f'number of time steps dt = {p["dt"]!r} s')
        try:
            self._plant = Plant(model, p['dt'], gravity=gravity, integrator=p['integrator'])
        except (PlantError, ValueError) as err:
            raise StartupError(str(err)) from None
        self._assemble(model, gravity, p['start_pose'], p['start_twist'])
        self._mode, self._p = p['mode'], p
        self._duration_ns = int(round(p['duration'] * NS))
        self._frames = (p['base_frame'], p['platform_frame'])
        self._lock = threading.Lock()
        self._k = 0                       # the period whose state was published last
        self._force = np.zeros(N_LEGS)    # the newest command (held)
        self._applied = np.zeros(N_LEGS)  # the force of the period that ended at t_k
        self._command_at = None           # time.monotonic() of the newest command
        self._new_command = False         # a command arrived since the state was published
        self._wrench, self._wrench_stamp = np.zeros(6), None
        self._published_at = 0.0
        self._started = self._finished = False
        self._counts = dict.fromkeys(SIM_COUNTS, 0)
        self._counts.update({f'refused.{r}': 0 for r in COMMAND_REASONS})
        self._effort = np.zeros(len(JOINT_STATE_NAMES))
        self._effort_at = np.array([6 * j + ACTUATED_JOINT - 1 for j in range(N_LEGS)])

        depth = p['qos_depth']
        self._pub_states = self.create_publisher(JointState, JOINT_STATES.name, depth)
        self._pub_pose = self.create_publisher(PoseStamped, PLATFORM_POSE.name, depth)
        self._pub_clock = None
        if self.get_parameter('use_sim_time').value:
            self._pub_clock = self.create_publisher(Clock, CLOCK.name, depth)
        self._pub_diag = self.create_publisher(DiagnosticArray, DIAGNOSTICS.name, depth)
        self._sub_commands = self.create_subscription(Float64MultiArray, COMMANDS.name,
                                                      self._on_command, depth)
        self.create_subscription(WrenchStamped, INPUTS['wrench'].name, self._on_wrench, depth)
        self._watch = steady_timer(self, 0.01, self._on_watch)
        steady_timer(self, p['diagnostics_period'], self._publish_diagnostics)
        self.get_logger().info(
            f'ready: model {model.source}, mode {self._mode}, {p["rate"]:g} Hz '
            f'({self._steps} steps of {p["dt"]:g} s, {p["integrator"]}), waiting for a '
            f'controller on {COMMANDS.name}')

    def _assemble(self, model, gravity, pose, twist):
        if pose is None:
            if twist is not None:
                raise StartupError('parameter start_twist: needs a start_pose')
            return                                   # home, at rest (the MJCF's keyframe)
        pose = np.asarray(pose, float)
        twist = np.zeros(6) if twist is None else np.asarray(twist, float)
        if pose.shape != (7,) or twist.shape != (6,):
            raise StartupError('parameters start_pose, start_twist: 7 and 6 numbers, got '
                               f'{len(pose)} and {len(twist)}')
        try:
            rotation = quaternion_to_matrix(pose[3:])
            dynamics = InverseDynamics(model, gravity=gravity)
            assemble_at(self._plant, dynamics, pose[:3], rotation, twist)
        except (SimulationError, ValueError, ModelError) as err:
            raise StartupError(f'parameter start_pose: {err}') from None

    # ----- public read-only state (tests) ---------------------------------------------------
    def counters(self) -> dict:
        with self._lock:
            return dict(self._counts, period=self._k)

    @property
    def held_force(self) -> np.ndarray:
        with self._lock:
            return self._force.copy()

    def destroy_node(self):
        self._running = False
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        super().destroy_node()

    # ----- inputs --------------------------------------------------------------------------
    def _on_command(self, msg):
        forces = np.asarray(msg.data, float)
        reason = ('wrong_length' if forces.shape != (N_LEGS,) else
                  'non_finite' if not np.all(np.isfinite(forces)) else None)
        with self._lock:
            if reason is not None:
                self._counts[f'refused.{reason}'] += 1
            else:
                self._counts['commands'] += 1
                self._force = forces
                self._command_at = time.monotonic()
                self._new_command = True
        if reason is not None:
            self.get_logger().warning(f'command refused ({reason}): {len(forces)} numbers '
                                      f'{list(forces)[:8]}; the force stays what it was',
                                      throttle_duration_sec=1.0)
            return
        if self._mode == 'lock_step':
            self._lock_step()
        elif self._started and self._thread is None:    # the first command: the clock runs
            self._running = True
            self._thread = threading.Thread(target=self._real_time, daemon=True)
            self._thread.start()

    def _on_wrench(self, msg):
        w = msg.wrench
        values = np.array([w.force.x, w.force.y, w.force.z, w.torque.x, w.torque.y,
                           w.torque.z])
        frame = msg.header.frame_id
        with self._lock:
            if frame not in self._frames or not np.all(np.isfinite(values)):
                self._counts['wrench_refused'] += 1
                return
            if frame == self._frames[1]:                     # in P: into B with the pose
                _, rotation = self._plant.pose()
                values = np.concatenate([rotation @ values[:3], rotation @ values[3:]])
            self._wrench, self._wrench_stamp = values, stamp_ns(msg.header)
            self._counts['wrenches'] += 1
        if self._mode == 'lock_step':
            self._lock_step()

    # ----- the loop ------------------------------------------------------------------------
    def _on_watch(self):
        """Start once a controller is there; in lock-step, publish again while waiting."""
        if not self._started:
            if (self._sub_commands.get_publisher_count() < 1
                    or self._pub_states.get_subscription_count()
                    < self._p['wait_for_subscribers']):
                return
            self._started = True
            self.get_logger().info(f'controller there: {self._mode} from t = 0')
            with self._lock:
                self._new_command = False          # only a command after the state counts
                self._publish_state()
            return
        if (self._mode == 'lock_step' or self._thread is None) and not self._finished:
            with self._lock:
                if time.monotonic() - self._published_at > self._p['resend_period']:
                    self._counts['resent'] += 1
                    self._publish_state()

    def _lock_step(self):
        with self._lock:
            if not (self._started and self._new_command) or self._finished:
                return
            t_k = tick_ns(self._k, self._p['rate'])
            if self._p['wait_for_wrench'] and (self._wrench_stamp is None
                                               or self._wrench_stamp < t_k):
                return
            self._step(self._force)
            self._publish_state()

    def _real_time(self):
        period = 1.0 / self._p['rate']
        timeout = self._p['command_timeout']
        deadline = time.monotonic() - period     # the first period at once
        while self._running and not self._finished:
            deadline += period
            wait = deadline - time.monotonic()
            if wait > 0:
                time.sleep(wait)
            with self._lock:
                if wait < -period:
                    self._counts['overruns'] += 1
                    if wait < -10 * period:         # hopelessly behind: do not race to catch up
                        deadline = time.monotonic()
                now = time.monotonic()
                if self._command_at is None or now - self._command_at > timeout:
                    force = np.zeros(N_LEGS)
                    self._counts['stale'] += 1
                else:
                    if not self._new_command:
                        self._counts['held'] += 1
                    force = self._force
                try:
                    self._step(force)
                except PlantError as err:
                    self.get_logger().error(str(err))
                    self._finished = True
                    return
                try:
                    self._publish_state()
                except Exception:   # noqa: BLE001 — Ctrl-C shut the context down: stop
                    if self.context.ok():
                        raise
                    return

    def _step(self, force):
        """Advance one period with ``force`` and the newest wrench (the lock held)."""
        self._plant.apply(force, self._wrench)
        try:
            self._plant.step(self._steps)
        except PlantError:
            self._finished = True
            raise
        self._applied = np.array(force, float)
        self._new_command = False
        self._k += 1
        self._counts['steps'] += 1
        if self._duration_ns and tick_ns(self._k, self._p['rate']) >= self._duration_ns - 1:
            self._finished = True
            self.get_logger().info(f'finished: {self._k} periods, counts {self._counts}')

    def _publish_state(self):
        """Publish /clock, joint_states and platform_pose of period k (the lock held)."""
        stamp = tick_ns(self._k, self._p['rate'])
        if self._pub_clock is not None:
            clock = Clock()
            clock.clock.sec, clock.clock.nanosec = divmod(stamp, NS)
            self._pub_clock.publish(clock)
        plant = self._plant
        states = JointState()
        set_stamp(states.header, stamp)
        states.name = list(JOINT_STATE_NAMES)
        states.position = plant.joint_positions().ravel().tolist()
        states.velocity = plant.joint_rates().ravel().tolist()
        self._effort[self._effort_at] = self._applied
        states.effort = self._effort.tolist()
        pose = PoseStamped()
        set_stamp(pose.header, stamp)
        pose.header.frame_id = self._frames[0]
        position, rotation = plant.pose()
        p, o = pose.pose.position, pose.pose.orientation
        p.x, p.y, p.z = position.tolist()
        o.x, o.y, o.z, o.w = matrix_to_quaternion(rotation).tolist()
        self._published_at = time.monotonic()
        self._pub_states.publish(states)
        self._pub_pose.publish(pose)
        if self._finished:
            self._publish_diagnostics_locked()

    # ----- diagnostics ---------------------------------------------------------------------
    def _publish_diagnostics(self):
        with self._lock:
            self._publish_diagnostics_locked()

    def _publish_diagnostics_locked(self):
        counts = self._counts
        lost = counts['stale'] + sum(counts[f'refused.{r}'] for r in COMMAND_REASONS)
        sim_time = tick_ns(self._k, self._p['rate']) / NS
        status = DiagnosticStatus(
            level=DiagnosticStatus.WARN if lost else DiagnosticStatus.OK,
            name=f'{self.get_fully_qualified_name().lstrip("/")}: twin',
            message=('finished' if self._finished else 'running' if self._started
                     else 'waiting for a controller') + f' ({self._mode})',
            hardware_id='mujoco',
            values=[KeyValue(key='sim_time', value=f'{sim_time:.9f}'),
                    KeyValue(key='finished', value=str(self._finished).lower()),
                    *(KeyValue(key=k, value=str(v)) for k, v in counts.items())])
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.get_clock().now().to_msg()
        self._pub_diag.publish(array)


def main(args=None) -> int:
    """Run the console script ``hexapod_sim_node`` (sim_ros.run_node)."""
    return run_node(HexapodSimNode, SIM_NODE_NAME, args)


if __name__ == '__main__':
    sys.exit(main())
