"""
The console script ``inverse_dynamics_node``: arguments, signals, start-up and spin.

``main`` starts rclpy, makes the node's executor (``executor.make_executor``: the node's own,
or rclpy's with one warning), the node, and spins until Ctrl-C / SIGTERM (exit 0); a bad
parameter or model file exits with one line on stderr and code 2.

Beside the node: imports rclpy, ``node``, ``node_parameters``, ``executor`` and
``stop_signals``.
"""
from __future__ import annotations

import sys

import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.utilities import remove_ros_args

from .executor import make_executor
from .node import InverseDynamicsNode, NODE_NAME
from .node_parameters import parameter_exception_text, PARAMETERS, StartupError
from .stop_signals import (ignore_stop_signals, rcl_message, rclpy_handles_them, signals_held,
                           stop_quietly_on_signals)

USAGE = f"""usage: {NODE_NAME} [--ros-args [-p NAME:=VALUE] [--params-file FILE] [-r FROM:=TO]]

Inverse-dynamics feedforward node of the 6-RR-RP-RR manipulator (package rrrp_dynamics).
Parameters: {', '.join(PARAMETERS)}.
"""


def _error(message: str) -> int:
    print(f'{NODE_NAME}: error: {message}', file=sys.stderr, flush=True)
    return 2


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
        return _error(rcl_message(err))
    if '-h' in extra or '--help' in extra:
        print(USAGE, end='')
        return 0
    if extra:
        return _error(f'unexpected arguments {extra} (ROS arguments go after --ros-args)')
    stop_quietly_on_signals()
    try:
        # The default signal handlers (SIGINT and SIGTERM) shut the context down, which
        # ends spin() with ExternalShutdownException: both are a clean stop.  A signal that
        # shut the context down while the executor is made would leave a half-made one (an
        # RCLError, and a traceback from its __del__): signals are held back until it exists.
        # Held in this thread before any other exists, they are held in rclpy's threads
        # (which inherit the mask) for good, and delivered here when released.
        # Not rclpy.experimental.EventsExecutor (rclpy 7.1), although it takes less CPU a
        # setpoint and runs callbacks in arrival order: its spin() runs no callback, at
        # 100 % CPU, and ignores SIGINT/SIGTERM; spun with spin_once it works, but its event
        # queue has no bound (test_robust_flood's flood grows its memory without end).
        with signals_held():
            rclpy.init(args=argv)
            rclpy_handles_them()
            # Its warning (rclpy's executor instead of the node's) waits for the node: a
            # start-up error stays the one line on stderr.
            executor_warnings = []
            executor = make_executor(warn=executor_warnings.append)
    except Exception as err:   # noqa: BLE001 — RCLError: unparsable --ros-args, params file
        return _error(rcl_message(err))
    node = None
    try:
        try:
            node = InverseDynamicsNode()
        except StartupError as err:
            return _error(str(err))
        except ParameterException as err:      # e.g. use_sim_time of a wrong type
            return _error(f'bad parameter: {parameter_exception_text(err)}')
        except Exception:
            if not rclpy.ok():         # a signal arrived during start-up
                return 0
            raise
        for warning in executor_warnings:
            node.get_logger().warning(warning)
        executor.add_node(node)
        if node.profile is not None:
            node.profile.started()
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:
        if rclpy.ok():
            raise
        # A signal at the end of start-up shut the context down: a clean stop too.
    finally:
        if node is not None:
            if node.profile is not None:
                node.profile.write(node.counters())
            node.destroy_node()
        rclpy.try_shutdown()
        ignore_stop_signals()
    return 0


if __name__ == '__main__':
    sys.exit(main())
