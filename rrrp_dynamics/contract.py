"""
The node's contract, in one place: topics, message types, frames, names, reasons, layouts.

Everything that the node, the offline replay and the bag tools must agree on is written here
once and imported from here: the topic names (relative, as the node creates them:
namespaces and remapping apply; ``Topic.bag_name`` is the name in a bag), the message types,
the default frame ids and joint name, the names the outputs carry, every reason a setpoint
or a trajectory can be rejected for, and which arrays each output carries (``LAYOUTS``).

Core (no ROS): imports ``model`` only (N_LEGS).
"""
from __future__ import annotations

from dataclasses import dataclass

from .model import N_LEGS

#: Nanoseconds a second (stamps are integer ns throughout).
NS = 1_000_000_000
NODE_NAME = 'inverse_dynamics_node'

# ----- frames and the platform joint (defaults of the node's parameters) ------------------
#: base_frame: frame id of B (poses, twists, accelerations; a wrench may be in it).
BASE_FRAME = 'base'
#: platform_frame: frame id of P (a wrench in it is rotated into B).
PLATFORM_FRAME = 'platform'
#: platform_joint_name: the one joint name of a setpoint message.
PLATFORM_JOINT = 'platform'

# ----- input semantics: the values the node's parameters take -----------------------------
SYNC_POLICIES = ('latest', 'exact')
MISSING_MOTION_POLICIES = ('reject', 'zero')
#: input_timeout (s).
DEFAULT_INPUT_TIMEOUT = 0.1
#: max_trajectory_points.
DEFAULT_MAX_TRAJECTORY_POINTS = 10_000

# ----- message types -----------------------------------------------------------------------
POSE_STAMPED = 'geometry_msgs/msg/PoseStamped'
TWIST_STAMPED = 'geometry_msgs/msg/TwistStamped'
ACCEL_STAMPED = 'geometry_msgs/msg/AccelStamped'
WRENCH_STAMPED = 'geometry_msgs/msg/WrenchStamped'
MULTI_DOF_JOINT_TRAJECTORY = 'trajectory_msgs/msg/MultiDOFJointTrajectory'
FLOAT64_MULTI_ARRAY = 'std_msgs/msg/Float64MultiArray'
JOINT_STATE = 'sensor_msgs/msg/JointState'
JOINT_TRAJECTORY = 'trajectory_msgs/msg/JointTrajectory'
DIAGNOSTIC_ARRAY = 'diagnostic_msgs/msg/DiagnosticArray'
CLOCK_MESSAGE = 'rosgraph_msgs/msg/Clock'


@dataclass(frozen=True)
class Topic:
    """A topic of the node: its name as the node creates it, and its message type."""

    name: str          # relative (namespaces and remapping apply), '/diagnostics' absolute
    msgtype: str       # 'package/msg/Name'

    @property
    def bag_name(self) -> str:
        """Return the topic's name in a bag (absolute, in the root namespace)."""
        return '/' + self.name.lstrip('/')


# ----- inputs ------------------------------------------------------------------------------
#: The input topics by kind (the stream's method), in the order the node subscribes them and
#: a bag's messages of one stamp are sent: the pose last (it triggers the computation).
INPUTS = {
    'twist': Topic('twist_setpoint', TWIST_STAMPED),
    'accel': Topic('accel_setpoint', ACCEL_STAMPED),
    'wrench': Topic('external_wrench', WRENCH_STAMPED),
    'setpoint': Topic('setpoint', MULTI_DOF_JOINT_TRAJECTORY),
    'pose': Topic('pose_setpoint', POSE_STAMPED),
}
#: The inputs of the four-topic form and of the one-message form (make-bag --format).
FOUR_TOPIC_INPUTS = ('twist', 'accel', 'wrench', 'pose')
SETPOINT_INPUTS = ('wrench', 'setpoint')
#: The inputs counted as received.<input>: a setpoint message of one point is a 'setpoint',
#: of N ≠ 1 points a 'trajectory'.
RECEIVED = ('pose', 'twist', 'accel', 'wrench', 'setpoint', 'trajectory')

# ----- names the outputs carry -------------------------------------------------------------
#: The joints of a leg that have a joint wrench (joint 3 is the passive prismatic's slider).
WRENCH_JOINT_NUMBERS = (1, 2, 4, 5, 6)
#: actuator_efforts and feedforward_trajectory: one name a leg.
ACTUATOR_NAMES = tuple(f'leg{j}_actuator' for j in range(1, N_LEGS + 1))
#: motor_efforts (with a drive in the model).
MOTOR_NAMES = tuple(f'leg{j}_motor' for j in range(1, N_LEGS + 1))
#: joint_states: the 36 leg joints, leg by leg.
JOINT_STATE_NAMES = tuple(f'leg{j}_joint{i}' for j in range(1, N_LEGS + 1) for i in range(1, 7))
#: (leg, joint) of the 30 joint-wrench topics, in the order of DynamicsResult.joint_wrenches.
WRENCH_JOINTS = tuple((j, i) for j in range(1, N_LEGS + 1) for i in WRENCH_JOINT_NUMBERS)
#: The frame id of each joint wrench (its joint frame F_ij), in WRENCH_JOINTS order.
WRENCH_FRAMES = tuple(f'leg{j}_joint{i}' for j, i in WRENCH_JOINTS)
#: The dimension label of actuator_forces and motor_currents (one value a leg).
LEG_LABEL = 'leg'

# ----- outputs -----------------------------------------------------------------------------
FORCES = Topic('actuator_forces', FLOAT64_MULTI_ARRAY)
EFFORTS = Topic('actuator_efforts', JOINT_STATE)
MOTOR_EFFORTS = Topic('motor_efforts', JOINT_STATE)
MOTOR_CURRENTS = Topic('motor_currents', FLOAT64_MULTI_ARRAY)
JOINT_STATES = Topic('joint_states', JOINT_STATE)
TRAJECTORY = Topic('feedforward_trajectory', JOINT_TRAJECTORY)
DIAGNOSTICS = Topic('/diagnostics', DIAGNOSTIC_ARRAY)


def joint_wrench_topic(leg: int, joint: int) -> Topic:
    """Topic of the wrench of joint ``joint`` (1, 2, 4, 5, 6) of leg ``leg`` (1..6)."""
    return Topic(f'joint_wrenches/leg{leg}/joint{joint}', WRENCH_STAMPED)


JOINT_WRENCHES = tuple(joint_wrench_topic(j, i) for j, i in WRENCH_JOINTS)
#: The outputs of one computed setpoint, in the order the node publishes them (the motor
#: topics only with a drive, motor_currents with its torque constant).
SETPOINT_OUTPUTS = (FORCES, EFFORTS, MOTOR_EFFORTS, MOTOR_CURRENTS, JOINT_STATES,
                    *JOINT_WRENCHES)

#: The names a JointState or JointTrajectory output carries.
JOINT_NAMES = {EFFORTS.name: ACTUATOR_NAMES, MOTOR_EFFORTS.name: MOTOR_NAMES,
               JOINT_STATES.name: JOINT_STATE_NAMES, TRAJECTORY.name: ACTUATOR_NAMES}
#: Which arrays each output carries: message field → the result's array, by the names
#: ``outputs`` takes them under (q4, qd4, qdd4: the actuated joint's column, legs 1..6;
#: q, qd: all 36 joints, leg by leg; motor_*: the drive's, legs 1..6).
#: Float64MultiArray: one dimension (LEG_LABEL, 6, 6), no header; JointState: JOINT_NAMES,
#: frame_id '' (joint_states' effort empty); WrenchStamped: frame_id of WRENCH_FRAMES;
#: JointTrajectory: frame_id '', JOINT_NAMES, a point per trajectory point with its
#: time_from_start as received.
LAYOUTS = {
    FORCES.name: {'data': 'actuator_forces'},
    EFFORTS.name: {'position': 'q4', 'velocity': 'qd4', 'effort': 'actuator_forces'},
    MOTOR_EFFORTS.name: {'position': 'motor_angle', 'velocity': 'motor_velocity',
                         'effort': 'motor_torque'},
    MOTOR_CURRENTS.name: {'data': 'motor_current'},
    JOINT_STATES.name: {'position': 'q', 'velocity': 'qd'},       # effort empty
    'joint_wrenches': {'wrench': 'joint_wrenches'},   # force x, y, z, torque x, y, z
    TRAJECTORY.name: {'positions': 'q4', 'velocities': 'qd4', 'accelerations': 'qdd4',
                      'effort': 'actuator_forces'},
}

# ----- reasons -----------------------------------------------------------------------------
#: The stream (setpoints.SetpointStream) rejects a setpoint for these, in the order its
#: checks run (the first failing check names the reason).
STREAM_REASONS = ('wrong_frame', 'non_finite', 'bad_quaternion', 'stamp_regression',
                  'duplicate_stamp', 'missing_motion', 'stale_motion', 'wrench_frame',
                  'wrong_joint', 'mismatched_lengths', 'malformed_message')
#: The core (SetpointError.reason of dynamics, kinematics, drive, rotation).
CORE_REASONS = ('bad_input', 'bad_rotation', 'ik_not_converged', 'stroke_limit',
                'leg_singularity', 'platform_singularity', 'solver_not_converged',
                'force_limit', 'torque_limit')
#: The node itself, beyond the stream's and the core's (and a trajectory's result check).
NODE_REASONS = ('non_finite_result', 'internal_error')
#: Every reason a setpoint is rejected for: /diagnostics ``rejected.<reason>`` (all, even 0).
REJECT_REASONS = STREAM_REASONS + CORE_REASONS + NODE_REASONS
#: A whole trajectory is rejected for these, beyond those of a bad point.
TRAJECTORY_REASONS = ('empty_trajectory', 'too_many_points', 'unordered_time')
#: The node's trajectory worker gives a waiting trajectory up for a newer one (beyond its
#: limit): ``superseded`` (trajectory_worker).
SUPERSEDED = 'superseded'
WORKER_REASONS = (SUPERSEDED,)
#: Every reason a trajectory is rejected for: ``trajectory_rejected.<reason>``.
TRAJECTORY_REJECT_REASONS = TRAJECTORY_REASONS + REJECT_REASONS + WORKER_REASONS


# ----- the closed loop over ROS (issue 21): the twin's node, the example controller, the player
SIM_NODE_NAME = 'hexapod_sim_node'
CONTROLLER_NODE_NAME = 'hexapod_sim_controller'
PLAYER_NODE_NAME = 'setpoint_player'
#: The sim's input: six leg forces (N) in leg order, data only (forward_command_controller's
#: convention), held until the next one.
COMMANDS = Topic('commands', FLOAT64_MULTI_ARRAY)
#: The sim's ground truth: the pose of P in B (frame BASE_FRAME), stamped with the sim time.
PLATFORM_POSE = Topic('platform_pose', POSE_STAMPED)
#: The sim time, published by the sim when its use_sim_time is true.
CLOCK = Topic('/clock', CLOCK_MESSAGE)
#: The sim's modes: lock_step (one period per command: deterministic), real_time (the wall
#: clock steps it; the newest command is applied).
SIM_MODES = ('lock_step', 'real_time')
#: The joint of each leg that the sim's joint_states carries an effort for (the actuator).
ACTUATED_JOINT = 4
ACTUATED_JOINT_NAMES = tuple(f'leg{j}_joint{ACTUATED_JOINT}' for j in range(1, N_LEGS + 1))
#: Why the sim refuses a command (the force stays what it was): ``refused.<reason>``.
COMMAND_REASONS = ('wrong_length', 'non_finite')
#: The sim's counts (its /diagnostics values, besides refused.<reason>): steps (periods
#: stepped), commands (received), held (a period stepped with a command of an earlier
#: period: the controller was late), stale (a period stepped with zero force: no command
#: younger than command_timeout), overruns (a period started more than one period late),
#: resent (lock-step: a state published again while waiting for its command), wrenches
#: (external_wrench received), wrench_refused (wrong frame or not finite).
SIM_COUNTS = ('steps', 'commands', 'held', 'stale', 'overruns', 'resent', 'wrenches',
              'wrench_refused')
