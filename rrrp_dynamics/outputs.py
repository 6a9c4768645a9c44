"""
The node's outputs as bytes: a computed setpoint or trajectory → its CDR messages.

One encoder of every output, for the node and the offline replay alike: the templates of
``cdr_templates`` written with the arrays that ``contract.LAYOUTS`` names, so that a replay
writes the bytes the node publishes.

Core (no ROS): imports ``contract``, ``cdr_templates`` and ``kinematics`` (ACTUATED_JOINT).
"""
from __future__ import annotations

from .cdr_templates import (float64_multi_array, joint_state, JointTrajectoryMessage,
                            WrenchStampedMessages)
from .contract import (EFFORTS, FORCES, JOINT_NAMES, JOINT_STATES, JOINT_WRENCHES, LAYOUTS,
                       LEG_LABEL, MOTOR_CURRENTS, MOTOR_EFFORTS, TRAJECTORY, WRENCH_FRAMES)
from .kinematics import ACTUATED_JOINT
from .model import N_LEGS

#: The arrays LAYOUTS names, of a DynamicsResult (one setpoint).
_SETPOINT_ARRAYS = {
    'actuator_forces': lambda r: r.actuator_forces,
    'q4': lambda r: r.motion.q[:, ACTUATED_JOINT],
    'qd4': lambda r: r.motion.qd[:, ACTUATED_JOINT],
    'q': lambda r: r.motion.q.ravel(),
    'qd': lambda r: r.motion.qd.ravel(),
    'motor_angle': lambda r: r.motor.angle,
    'motor_velocity': lambda r: r.motor.velocity,
    'motor_torque': lambda r: r.motor.torque,
    'motor_current': lambda r: r.motor.current,
    'joint_wrenches': lambda r: r.joint_wrenches.reshape(-1, 6),
}
#: The arrays LAYOUTS names, of a BatchResult (a trajectory: one row a point).
_TRAJECTORY_ARRAYS = {
    'actuator_forces': lambda r: r.actuator_forces,
    'q4': lambda r: r.q[:, :, ACTUATED_JOINT],
    'qd4': lambda r: r.qd[:, :, ACTUATED_JOINT],
    'qdd4': lambda r: r.qdd[:, :, ACTUATED_JOINT],
}
#: Outputs without a header (no stamp written).
_UNSTAMPED = {FORCES.name, MOTOR_CURRENTS.name}


class OutputMessages:
    """
    The node's output messages, pre-serialised once, rewritten for each result.

    Single messages by topic (``encode``), the 30 joint wrenches (``joint_wrenches``), all
    of a setpoint (``setpoint``) and a trajectory (``trajectory``).  One instance is not
    for two threads at once (its templates are rewritten in place).
    """

    def __init__(self):
        templates = {FORCES.name: float64_multi_array(LEG_LABEL, N_LEGS),
                     MOTOR_CURRENTS.name: float64_multi_array(LEG_LABEL, N_LEGS)}
        for topic in (EFFORTS, MOTOR_EFFORTS, JOINT_STATES):
            templates[topic.name] = joint_state(JOINT_NAMES[topic.name],
                                                effort='effort' in LAYOUTS[topic.name])
        #: topic name -> (template, [(its field's array, the result's array)], stamped)
        self._writers = {
            name: (template, [(template.arrays[field], _SETPOINT_ARRAYS[array])
                              for field, array in LAYOUTS[name].items()],
                   name not in _UNSTAMPED)
            for name, template in templates.items()}
        self._wrenches = WrenchStampedMessages(WRENCH_FRAMES)
        (array,) = LAYOUTS['joint_wrenches'].values()
        self._wrench_rows = _SETPOINT_ARRAYS[array]
        self._trajectory = JointTrajectoryMessage(JOINT_NAMES[TRAJECTORY.name])

    def encode(self, topic, stamp: int, result) -> bytes:
        """Return the bytes of one output ``topic`` (a contract Topic) of a DynamicsResult."""
        template, fields, stamped = self._writers[topic.name]
        for target, array in fields:
            target[:] = array(result)
        return template.serialized(stamp if stamped else None)

    def joint_wrenches(self, stamp: int, result) -> list:
        """Return the 30 joint-wrench messages (JOINT_WRENCHES order) of a DynamicsResult."""
        return self._wrenches.serialized(stamp, self._wrench_rows(result))

    def setpoint(self, stamp: int, result, joint_states: bool = True,
                 joint_wrenches: bool = True) -> list:
        """
        Return every output of a computed setpoint: [(Topic, bytes)].

        In the order the node publishes them; the motor topics only with a drive in the
        model (motor_currents with its torque constant).
        """
        topics = [FORCES, EFFORTS]
        if result.motor is not None:
            topics.append(MOTOR_EFFORTS)
            if result.motor.current is not None:
                topics.append(MOTOR_CURRENTS)
        if joint_states:
            topics.append(JOINT_STATES)
        messages = [(topic, self.encode(topic, stamp, result)) for topic in topics]
        if joint_wrenches:
            messages += zip(JOINT_WRENCHES, self.joint_wrenches(stamp, result))
        return messages

    def trajectory(self, stamp: int, result, times) -> bytes:
        """Return the feedforward_trajectory of a BatchResult, times (N, 2) as received."""
        arrays = {field: _TRAJECTORY_ARRAYS[array](result)
                  for field, array in LAYOUTS[TRAJECTORY.name].items()}
        return self._trajectory.serialized(stamp, arrays['positions'], arrays['velocities'],
                                           arrays['accelerations'], arrays['effort'], times)
