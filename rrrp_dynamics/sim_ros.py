"""
What the closed loop's three nodes share at the ROS edge: parameters, clocks, the main.

``declare`` declares a table of parameters on a node (a typed one without a default may be
left unset: None) and raises ``StartupError`` naming a bad one; ``steady_timer`` makes a
timer on the steady clock (with use_sim_time the node's own clock stops while a lock-step
loop waits: a wait must not depend on it); ``run_node`` is the console scripts' main:
rclpy, the node, spin until Ctrl-C / SIGTERM (exit 0), a bad parameter or model file one
line on stderr and exit 2.  ``stamp``/``stamp_ns`` convert a header stamp.

Beside the node: imports rclpy, rcl_interfaces, ``contract``, ``node_parameters``
(StartupError) and ``stop_signals`` (the nodes' one handling of Ctrl-C/SIGTERM).
"""
from __future__ import annotations

import sys

from rcl_interfaces.msg import ParameterDescriptor
import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import ParameterException, ParameterUninitializedException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.utilities import remove_ros_args

from .contract import NS
from .node_parameters import parameter_exception_text, StartupError
from .stop_signals import (ignore_stop_signals, rcl_message, rclpy_handles_them, signals_held,
                           stop_quietly_on_signals)

#: A parameter without a default (its value None unless set): a double array.
UNSET_DOUBLES = Parameter.Type.DOUBLE_ARRAY


def declare(node, table: dict) -> dict:
    """Declare ``table`` {name: (default, description)} on ``node``; return the values."""
    values = {}
    for name, (default, description) in table.items():
        descriptor = ParameterDescriptor(name=name, description=description, read_only=True)
        try:
            node.declare_parameter(name, default, descriptor)
            try:
                values[name] = node.get_parameter(name).value
            except ParameterUninitializedException:
                values[name] = None
        except ParameterException as err:
            raise StartupError(f'parameter {name}: {parameter_exception_text(err)}') from None
        if isinstance(values[name], float) and values[name] != values[name]:
            raise StartupError(f'parameter {name}: must be a number, got nan')
    return values


def steady_timer(node, period: float, callback):
    """Return a timer of ``node`` on the steady clock (sim time or not)."""
    return node.create_timer(period, callback, clock=Clock(clock_type=ClockType.STEADY_TIME))


def stamp_ns(header) -> int:
    """Return a message header's stamp in integer ns."""
    return header.stamp.sec * NS + header.stamp.nanosec


def tick_ns(k: int, rate: float) -> int:
    """Return the sim time of control tick ``k`` at ``rate`` Hz in integer ns (one rounding)."""
    return int(round(k / rate * NS))


def set_stamp(header, ns: int):
    header.stamp.sec, header.stamp.nanosec = divmod(int(ns), NS)


def _error(name: str, message: str) -> int:
    print(f'{name}: error: {message}', file=sys.stderr, flush=True)
    return 2


def run_node(make_node, name: str, args=None) -> int:
    """
    Run a console script: make the node (``make_node()``) and spin it until stopped.

    Exit 0 on Ctrl-C / SIGTERM; a bad parameter, model file or argument exits with one
    line on stderr and code 2.
    """
    argv = sys.argv if args is None else list(args)
    try:
        extra = remove_ros_args(argv)[1:]
    except Exception as err:   # noqa: BLE001 — RCLInvalidROSArgsError: bad --ros-args
        return _error(name, ' '.join(str(err).split()))
    if '-h' in extra or '--help' in extra:
        print(f'usage: {name} [--ros-args [-p NAME:=VALUE] [--params-file FILE] '
              '[-r FROM:=TO]]\n(package rrrp_dynamics; doc/twin.md)')
        return 0
    if extra:
        return _error(name, f'unexpected arguments {extra} (ROS arguments go after '
                            '--ros-args)')
    # As inverse_dynamics_node: a second SIGINT (ros2 launch under timeout -s INT signals
    # the process group and the node) must not break off the clean-up with a traceback.
    stop_quietly_on_signals()
    try:
        with signals_held():
            rclpy.init(args=argv)
            rclpy_handles_them()
    except Exception as err:   # noqa: BLE001 — RCLError: a bad params file
        return _error(name, rcl_message(err))
    node = None
    try:
        try:
            node = make_node()
        except StartupError as err:
            return _error(name, str(err))
        except ParameterException as err:
            return _error(name, f'bad parameter: {parameter_exception_text(err)}')
        executor = SingleThreadedExecutor()   # rclpy's own: these nodes make timers late
        executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:
        if rclpy.ok():
            raise
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        ignore_stop_signals()
    return 0
