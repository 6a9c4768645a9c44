"""
The example controller of the closed loop: ``hexapod_sim_controller``.

Leg PD on the measured q4 (the sim's ``joint_states``) about the leg IK of the setpoint, plus
the inverse_dynamics_node's forces as feedforward, both from its ``actuator_efforts``
(leg<j>_actuator: q4, q̇4, f_4jz of the setpoint): ``leg_control.leg_command``, the law
``simulate`` runs offline.  A measurement and a feedforward of the same stamp make one
command on ``commands`` (std_msgs/Float64MultiArray, six forces in leg order), published
once per stamp, in stamp order: in lock-step the sim's period k gets exactly its own.

    in   joint_states      sensor_msgs/JointState  the twin's (leg<j>_joint4: q4, q̇4)
    in   actuator_efforts  sensor_msgs/JointState  the feedforward of the setpoint
    out  commands          std_msgs/Float64MultiArray

``commands`` is created once both inputs have a publisher (the sim starts its loop when it
sees it), and a command waits until a subscriber is matched.  Parameters: ``model_file``
(the reflected mass of the gains), ``bandwidth`` (Hz), ``feedforward`` (false: PD alone),
``feedback`` (false: the feedforward alone).

Beside the node: imports rclpy and the messages, ``sim_ros``, ``leg_control`` and the core
(``contract``, ``model``).
"""
from __future__ import annotations

from collections import OrderedDict
import sys

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from .contract import (ACTUATED_JOINT_NAMES, ACTUATOR_NAMES, COMMANDS, CONTROLLER_NODE_NAME,
                       EFFORTS, JOINT_STATES)
from .errors import ModelError
from .leg_control import BANDWIDTH, ControlError, leg_command, leg_gains
from .model import default_model, load_model
from .node_parameters import StartupError
from .sim_ros import declare, run_node, stamp_ns, steady_timer

PARAMETERS = {
    'model_file': ('', "Model YAML file ('' = the embedded paper model): the gains' mass."),
    'bandwidth': (BANDWIDTH, 'Bandwidth of the leg PD (Hz).'),
    'feedforward': (True, "Add the actuator_efforts' forces (false: the PD alone)."),
    'feedback': (True, 'The leg PD (false: the feedforward alone, which drifts).'),
    'qos_depth': (10, 'History depth of every topic (reliable, keep-last).'),
}
#: Stamps of each input kept while waiting for the other's.
KEPT = 200


class HexapodSimController(Node):
    """Leg PD + feedforward: one command per stamp (module docstring)."""

    def __init__(self, node_name: str = CONTROLLER_NODE_NAME, **kwargs):
        super().__init__(node_name, **kwargs)
        try:
            self._setup()
        except BaseException:
            self.destroy_node()
            raise

    def _setup(self):
        p = declare(self, PARAMETERS)
        try:
            model = load_model(p['model_file']) if p['model_file'] else default_model()
            self._gains = leg_gains(model, p['bandwidth'])
        except (ModelError, ControlError) as err:
            raise StartupError(f'parameter model_file or bandwidth: {err}') from None
        self._feedforward, self._feedback = p['feedforward'], p['feedback']
        self._depth = p['qos_depth']
        self._measured, self._references = OrderedDict(), OrderedDict()
        self._answered = -1                     # the newest stamp answered
        self._waiting = []                      # commands waiting for a matched subscriber
        self._pub = None
        self.counts = {'commands': 0, 'unmatched': 0, 'bad_names': 0}
        self._legs = {}                         # names tuple -> index of joint 4 of each leg
        self._sub_states = self.create_subscription(JointState, JOINT_STATES.name,
                                                    self._on_states, self._depth)
        self._sub_efforts = self.create_subscription(JointState, EFFORTS.name,
                                                     self._on_efforts, self._depth)
        steady_timer(self, 0.01, self._on_watch)
        kp, kd = self._gains
        self.get_logger().info(
            f'ready: model {model.source}, leg PD k_p {kp:.4g} N/m, k_d {kd:.4g} N s/m '
            f'({p["bandwidth"]:g} Hz), feedback {"on" if self._feedback else "off"}, '
            f'feedforward {"on" if self._feedforward else "off"}')

    def _on_watch(self):
        if self._pub is None and (self._sub_states.get_publisher_count()
                                  and self._sub_efforts.get_publisher_count()):
            self._pub = self.create_publisher(Float64MultiArray, COMMANDS.name, self._depth)
        self._flush()

    def _flush(self):
        if self._pub is None or not self._waiting or self._pub.get_subscription_count() < 1:
            return
        for force in self._waiting:
            self._pub.publish(Float64MultiArray(data=force.tolist()))
        self._waiting.clear()

    def _index(self, names, wanted):
        names = tuple(names)
        if names not in self._legs:
            try:
                self._legs[names] = np.array([names.index(n) for n in wanted])
            except ValueError:
                return None
        return self._legs[names]

    def _on_states(self, msg):
        at = self._index(msg.name, ACTUATED_JOINT_NAMES)
        if at is None or len(msg.velocity) != len(msg.name):
            self.counts['bad_names'] += 1
            return
        stamp = stamp_ns(msg.header)
        self._keep(self._measured, stamp, (np.asarray(msg.position)[at],
                                           np.asarray(msg.velocity)[at]))
        self._answer(stamp)

    def _on_efforts(self, msg):
        at = self._index(msg.name, ACTUATOR_NAMES)
        if at is None or not (len(msg.position) == len(msg.velocity) == len(msg.effort)
                              == len(msg.name)):
            self.counts['bad_names'] += 1
            return
        stamp = stamp_ns(msg.header)
        reference = (np.asarray(msg.position)[at], np.asarray(msg.velocity)[at],
                     np.asarray(msg.effort)[at])
        self._keep(self._references, stamp, reference)
        self._answer(stamp)

    def _keep(self, store, stamp, value):
        store[stamp] = value
        while len(store) > KEPT:
            store.popitem(last=False)
            self.counts['unmatched'] += 1

    def _answer(self, stamp):
        if stamp <= self._answered or stamp not in self._measured \
                or stamp not in self._references:
            return
        q4, qd4 = self._measured.pop(stamp)
        q4_ref, qd4_ref, forces = self._references.pop(stamp)
        for store in (self._measured, self._references):        # older ones: never now
            while store and next(iter(store)) < stamp:
                store.popitem(last=False)
                self.counts['unmatched'] += 1
        self._answered = stamp
        self._waiting.append(leg_command(self._gains, q4_ref, qd4_ref, q4, qd4,
                                         forces if self._feedforward else None,
                                         self._feedback))
        self.counts['commands'] += 1
        self._flush()


def main(args=None) -> int:
    """Run the console script ``hexapod_sim_controller`` (sim_ros.run_node)."""
    return run_node(HexapodSimController, CONTROLLER_NODE_NAME, args)


if __name__ == '__main__':
    sys.exit(main())
