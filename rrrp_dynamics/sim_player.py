"""
The setpoint player of the closed loop: ``setpoint_player``.

Plays a trajectory into the inverse_dynamics_node's four inputs, one setpoint a control
tick, stamped with the tick's time t_k = k/rate: the offline loop's setpoints
(``simulate.trajectory_setpoints``: the paper's condition at ``rate`` Hz, ``speed`` times as
fast, or a setpoint CSV), the first ``duration`` s of them (0: all).  The wrench, the
twist and the acceleration go out before the pose (sync_policy exact computes on the last).

With use_sim_time it follows the sim's ``/clock``: tick k goes out when the clock reaches
t_k (the newest due tick, once: in lock-step every tick, as the sim waits for it), and
only once each of its four topics has its subscribers (``wrench_subscribers`` for the
wrench; else at the clock's next message: the sim publishes its state again while it
waits): a twist lost to a subscriber not matched yet would leave the node's exact sync
waiting for good.  Without sim time it plays on the wall clock.

Beside the node: imports rclpy and the messages, ``sim_ros``, ``simulate`` (the
setpoints) and the core (``contract``, ``model``, ``rotation``).
"""
from __future__ import annotations

import sys
import time

from geometry_msgs.msg import AccelStamped, PoseStamped, TwistStamped, WrenchStamped
from rclpy.node import Node
from rosgraph_msgs.msg import Clock

from .contract import BASE_FRAME, CLOCK, INPUTS, NS, PLAYER_NODE_NAME
from .errors import ModelError
from .model import default_model, load_model
from .node_parameters import StartupError
from .rotation import matrix_to_quaternion
from .sim_ros import declare, run_node, set_stamp, steady_timer, tick_ns
from .simulate import SimulationError, trajectory_setpoints

PARAMETERS = {
    'trajectory': ('paper', "'paper' (the spiral) or a setpoint CSV (solve's input "
                            'columns) stepping by exactly 1/rate.'),
    'condition': (3, "The paper's condition (1, 2, 3)."),
    'speed': (1.0, 'S times as fast: t -> t/S, twist x S, acceleration x S^2.'),
    'rate': (1000.0, 'Control rate (Hz): one setpoint a tick.'),
    'duration': (0.0, 'Play only the first this many seconds (0: all).'),
    'model_file': ('', "Model YAML file ('' = the paper model): home height, gravity."),
    'base_frame': (BASE_FRAME, 'Frame id of the setpoints (B).'),
    'wrench_subscribers': (1, 'Publish once external_wrench has this many subscribers (the '
                              'node; and the sim, which applies the load).'),
    'qos_depth': (10, 'History depth of every topic (reliable, keep-last).'),
}


class SetpointPlayer(Node):
    """One setpoint a tick into the node's inputs (module docstring)."""

    def __init__(self, node_name: str = PLAYER_NODE_NAME, **kwargs):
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
            self._setpoints = trajectory_setpoints(model, p['trajectory'], p['condition'],
                                                   p['rate'], p['speed'], p['duration'])
        except (ModelError, SimulationError, OSError, ValueError) as err:
            raise StartupError(f'parameter trajectory: {err}') from None
        self._frame = p['base_frame']
        self._wrench_subscribers = p['wrench_subscribers']
        self._rate = p['rate']
        self._period = 1.0 / p['rate']
        self._next = 0                          # the next tick to publish
        self.skipped = 0                        # ticks passed over (the clock jumped)
        depth = p['qos_depth']
        self._pubs = {kind: self.create_publisher(kind_type, INPUTS[kind].name, depth)
                      for kind, kind_type in (('wrench', WrenchStamped),
                                              ('twist', TwistStamped),
                                              ('accel', AccelStamped),
                                              ('pose', PoseStamped))}
        count = len(self._setpoints.t)
        if self.get_parameter('use_sim_time').value:
            self.create_subscription(Clock, CLOCK.name, self._on_clock, depth)
            follows = "the sim's /clock"
        else:
            self._began = None
            steady_timer(self, self._period, self._on_wall)
            follows = 'the wall clock'
        self.get_logger().info(
            f'ready: {count} setpoints at {p["rate"]:g} Hz ({p["trajectory"]}, speed '
            f'{p["speed"]:g}), following {follows}')

    @property
    def published(self) -> int:
        return self._next

    def _on_clock(self, msg):
        self._due(msg.clock.sec * NS + msg.clock.nanosec)

    def _on_wall(self):
        now = time.monotonic()
        if self._began is None and self._matched():
            self._began = now
        if self._began is not None:
            self._due(int((now - self._began) * NS))

    def _due(self, now_ns: int):
        """Publish the newest tick due at ``now_ns`` (once; later ticks wait for their time)."""
        count = len(self._setpoints.t)
        due = self._next
        while due + 1 < count and tick_ns(due + 1, self._rate) <= now_ns:
            due += 1
        if due >= count or tick_ns(due, self._rate) > now_ns:
            return
        if not self._matched():
            return                                   # not matched yet: at the next clock
        self.skipped += due - self._next
        self._publish(due)
        self._next = due + 1
        if self._next == count:
            self.get_logger().info(f'played all {count} setpoints ({self.skipped} passed '
                                   'over)')

    def _matched(self) -> bool:
        """Return whether every input has its subscribers (a lost twist would stall exact)."""
        return all(pub.get_subscription_count() >= (self._wrench_subscribers
                                                    if kind == 'wrench' else 1)
                   for kind, pub in self._pubs.items())

    def _publish(self, k: int):
        s = self._setpoints
        stamp = tick_ns(k, self._rate)
        for kind, values in (('wrench', s.wrench[k]), ('twist', s.twist[k]),
                             ('accel', s.accel[k])):
            msg = self._pubs[kind].msg_type()
            set_stamp(msg.header, stamp)
            msg.header.frame_id = self._frame
            body = {'wrench': lambda m: (m.wrench.force, m.wrench.torque),
                    'twist': lambda m: (m.twist.linear, m.twist.angular),
                    'accel': lambda m: (m.accel.linear, m.accel.angular)}[kind](msg)
            body[0].x, body[0].y, body[0].z, body[1].x, body[1].y, body[1].z = \
                map(float, values)
            self._pubs[kind].publish(msg)
        pose = PoseStamped()
        set_stamp(pose.header, stamp)
        pose.header.frame_id = self._frame
        position, orientation = pose.pose.position, pose.pose.orientation
        position.x, position.y, position.z = map(float, s.position[k])
        orientation.x, orientation.y, orientation.z, orientation.w = \
            map(float, matrix_to_quaternion(s.rotation[k]))
        self._pubs['pose'].publish(pose)


def main(args=None) -> int:
    """Run the console script ``setpoint_player`` (sim_ros.run_node)."""
    return run_node(SetpointPlayer, PLAYER_NODE_NAME, args)


if __name__ == '__main__':
    sys.exit(main())
