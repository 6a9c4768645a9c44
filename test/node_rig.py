"""
An in-process inverse_dynamics_node and the test side of it, for the parameter tests.

Real rclpy: the node spins in its own executor thread, a probe node publishes setpoints and
records the outputs, and parameters go through the node's ``set_parameters`` service as a
``ros2 param set`` sends them (rcl_interfaces messages, so that any type can be sent).
"""
from __future__ import annotations

import itertools

from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
import ros_helpers as rh
from rrrp_dynamics.node import InverseDynamicsNode

HOME = (0.0, 0.0, 0.295)
IDENTITY = (0.0, 0.0, 0.0, 1.0)
HOME_FORCE = 16.99994   # spec §5/§7: every leg at rest at home under gravity
ZERO6 = (0.0,) * 6
_namespaces = itertools.count()


class Typed:
    """A parameter value of an explicit ROS type (e.g. an empty double array)."""

    def __init__(self, ptype: int, value):
        self.ptype, self.value = ptype, value

    def __repr__(self):
        return f'Typed({self.ptype}, {self.value!r})'


_FIELDS = {ParameterType.PARAMETER_BOOL: 'bool_value',
           ParameterType.PARAMETER_INTEGER: 'integer_value',
           ParameterType.PARAMETER_DOUBLE: 'double_value',
           ParameterType.PARAMETER_STRING: 'string_value',
           ParameterType.PARAMETER_BYTE_ARRAY: 'byte_array_value',
           ParameterType.PARAMETER_BOOL_ARRAY: 'bool_array_value',
           ParameterType.PARAMETER_INTEGER_ARRAY: 'integer_array_value',
           ParameterType.PARAMETER_DOUBLE_ARRAY: 'double_array_value',
           ParameterType.PARAMETER_STRING_ARRAY: 'string_array_value'}


#: Python type -> (ROS type of a value, of a list of them); bool before int (a subclass).
_TYPES = ((bool, ParameterType.PARAMETER_BOOL, ParameterType.PARAMETER_BOOL_ARRAY),
          (int, ParameterType.PARAMETER_INTEGER, ParameterType.PARAMETER_INTEGER_ARRAY),
          (float, ParameterType.PARAMETER_DOUBLE, ParameterType.PARAMETER_DOUBLE_ARRAY),
          (str, ParameterType.PARAMETER_STRING, ParameterType.PARAMETER_STRING_ARRAY))


def ros_type(value) -> int:
    """Return the ROS parameter type of a Python value (as rclpy would give it)."""
    if isinstance(value, Typed):
        return value.ptype
    is_list = isinstance(value, list)
    sample = value[0] if is_list else value
    for kind, scalar, array in _TYPES:
        if isinstance(sample, kind):
            return array if is_list else scalar
    raise TypeError(f'no ROS parameter type for {value!r}')


def plain(value):
    """Return the Python value of a (possibly Typed) parameter value."""
    return value.value if isinstance(value, Typed) else value


def value_msg(value) -> ParameterValue:
    """Return a ParameterValue message of ``value``."""
    ptype = ros_type(value)
    msg = ParameterValue(type=ptype)
    if ptype != ParameterType.PARAMETER_NOT_SET:
        setattr(msg, _FIELDS[ptype], plain(value))
    return msg


class NodeRig:
    """The node under test in a namespace of its own, its probe, its parameter service."""

    def __init__(self, ctx, overrides=()):
        self.namespace = f'/prm{next(_namespaces)}'
        # In-process: the constructor returns when the node is ready (its kernels compiled),
        # so the waits below (rh.TIMEOUT) are for DDS only.
        self.node = InverseDynamicsNode(context=ctx, namespace=self.namespace,
                                        parameter_overrides=list(overrides))
        self.spinner = rh.Spinner(ctx, self.node)
        self.probe = rh.Probe(ctx, self.namespace, name='param_probe', diagnostics=True)
        self.probe.wait_connected()
        self.client = self.probe.node.create_client(
            SetParameters, f'{self.namespace}/inverse_dynamics_node/set_parameters')
        assert self.client.wait_for_service(timeout_sec=rh.TIMEOUT), 'no set_parameters'
        self.stamp = 0

    def set_parameter(self, name: str, value):
        """Set one parameter through the service; returns its SetParametersResult."""
        request = SetParameters.Request(
            parameters=[ParameterMsg(name=name, value=value_msg(value))])
        future = self.client.call_async(request)
        rh.wait_until(future.done, f'the set_parameters service ({name} = {value!r})')
        (result,) = future.result().results
        return result

    def send(self, twist=ZERO6, accel=ZERO6, frame='base', wrench=None, wrench_frame='base'):
        """One setpoint at home (twist, accel first, each seen by the node, then the pose)."""
        self.stamp += rh.SEC
        stamp = self.stamp
        counters = self.node.counters
        for key, build, values in (('twist', rh.twist_msg, twist),
                                   ('accel', rh.accel_msg, accel),
                                   ('wrench', rh.wrench_msg, wrench)):
            if values is None:
                continue
            before = counters()[f'received.{key}']
            self.probe.publish(key, build(stamp, wrench_frame if key == 'wrench' else frame,
                                          values))
            rh.wait_until(lambda k=key, n=before: counters()[f'received.{k}'] > n,
                          f'the node to receive the {key}')
        self.probe.publish('pose', rh.pose_msg(stamp, frame, HOME, IDENTITY))
        return stamp

    def home_forces(self):
        """Send a home setpoint at rest and return the actuator efforts published for it."""
        stamp = self.send()
        msg = self.probe.wait(lambda: next((m for m in self.probe.efforts
                                            if rh.stamp_ns(m.header.stamp) == stamp), None),
                              'the efforts of the home setpoint')
        return list(msg.effort)

    def home_forces_without_motion(self):
        """Send a home pose alone (no twist, no accel) and return its actuator efforts."""
        stamp = self.send(twist=None, accel=None)
        msg = self.probe.wait(lambda: next((m for m in self.probe.efforts
                                            if rh.stamp_ns(m.header.stamp) == stamp), None),
                              'the efforts of the home pose')
        return list(msg.effort)

    def alive(self) -> bool:
        return self.spinner.alive()

    def close(self):
        self.probe.close()
        self.spinner.stop()
        self.node.destroy_node()
