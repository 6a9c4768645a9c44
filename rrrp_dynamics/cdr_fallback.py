"""
The public path behind ``cdr.decode``: a deserialised message object read by attribute.

``cdr`` decodes plain little-endian CDR itself; a message in another encapsulation (big
endian, XCDR2, …) is handed to a ``Fallback``: the library's own deserialiser (rclpy's
``deserialize_message`` in the node, rosbags' ``deserialize_cdr`` offline) makes a message
object, and the reader of its type here turns it into what ``cdr`` decodes to.  It costs
speed, never the message; the first such message is warned about, once.

The readers take rclpy and rosbags messages alike (``header.stamp.sec``,
``pose.position.x``, …); they are used by the fallback only (and by the tests, as the
independent reading of a message).

Core (no ROS): imports ``cdr`` and ``contract``.
"""
from __future__ import annotations

import numpy as np

from .cdr import Input, MultiDOFInput
from .contract import NS


def stamp_ns(stamp) -> int:
    """Return a builtin_interfaces/Time as ns."""
    return stamp.sec * NS + stamp.nanosec


def pose_input(msg) -> Input:
    """geometry_msgs/PoseStamped → Input (px, py, pz, qx, qy, qz, qw)."""
    p, o = msg.pose.position, msg.pose.orientation
    return Input(stamp_ns(msg.header.stamp), msg.header.frame_id,
                 (p.x, p.y, p.z, o.x, o.y, o.z, o.w))


def twist_input(msg) -> Input:
    """geometry_msgs/TwistStamped → Input (linear, angular)."""
    lin, ang = msg.twist.linear, msg.twist.angular
    return Input(stamp_ns(msg.header.stamp), msg.header.frame_id,
                 (lin.x, lin.y, lin.z, ang.x, ang.y, ang.z))


def accel_input(msg) -> Input:
    """geometry_msgs/AccelStamped → Input (linear, angular)."""
    lin, ang = msg.accel.linear, msg.accel.angular
    return Input(stamp_ns(msg.header.stamp), msg.header.frame_id,
                 (lin.x, lin.y, lin.z, ang.x, ang.y, ang.z))


def wrench_input(msg) -> Input:
    """geometry_msgs/WrenchStamped → Input (force, torque)."""
    f, m = msg.wrench.force, msg.wrench.torque
    return Input(stamp_ns(msg.header.stamp), msg.header.frame_id,
                 (f.x, f.y, f.z, m.x, m.y, m.z))


def multi_dof_input(msg) -> MultiDOFInput:
    """Read a MultiDOFJointTrajectory message (rclpy or rosbags) as a MultiDOFInput."""
    counts, times, rows = [], [], ([], [], [])
    for point in msg.points:
        counts.append((len(point.transforms), len(point.velocities), len(point.accelerations)))
        for t in point.transforms:
            p, o = t.translation, t.rotation
            rows[0].append((p.x, p.y, p.z, o.x, o.y, o.z, o.w))
        for kind, twists in ((1, point.velocities), (2, point.accelerations)):
            for v in twists:
                rows[kind].append((v.linear.x, v.linear.y, v.linear.z,
                                   v.angular.x, v.angular.y, v.angular.z))
        times.append((point.time_from_start.sec, point.time_from_start.nanosec))
    arrays = [np.array(r, float).reshape(-1, width) for r, width in zip(rows, (7, 6, 6))]
    return MultiDOFInput(stamp_ns(msg.header.stamp), msg.header.frame_id,
                         tuple(msg.joint_names), np.array(counts, np.int64).reshape(-1, 3),
                         *arrays, np.array(times, np.int64).reshape(-1, 2))


#: The reader of each input kind (contract.INPUTS).
READERS = {'pose': pose_input, 'twist': twist_input, 'accel': accel_input,
           'wrench': wrench_input, 'setpoint': multi_dof_input}


class Fallback:
    """
    The public deserialiser for what ``cdr`` does not decode, warning once.

    ``deserialize(kind, buf)`` makes the message object of an input of ``kind`` (raising on
    what it cannot read); ``warn(text)`` is told, at the first message, that the slower
    path is in use.
    """

    def __init__(self, deserialize, warn):
        self.deserialize, self.warn = deserialize, warn
        self.used = 0                   # messages read through it

    def __call__(self, kind: str, buf, encapsulation: str):
        message = self.deserialize(kind, bytes(buf))
        item = READERS[kind](message)
        if not self.used:
            self.warn(f'a {kind} message in {encapsulation} encapsulation, which the fast '
                      'decoder does not take: such messages are read through the public '
                      'deserialiser (slower)')
        self.used += 1
        return item
