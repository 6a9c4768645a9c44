"""
The console script ``inverse_dynamics_node``: arguments, signals, start-up and spin.

``main`` starts rclpy, makes the node's executor (``executor.make_executor``: the node's own,
or rclpy's with one warning), the node, and spins until Ctrl-C / SIGTERM (exit 0); a bad
parameter or model file exits with one line on stderr and code 2.

Beside the node: imports rclpy, ``node``, ``node_parameters`` and ``executor``.
"""
from __future__ import annotations

import contextlib
import re
import signal
import sys
import threading

import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.utilities import remove_ros_args

from .executor import make_executor
from .node import InverseDynamicsNode, NODE_NAME
from .node_parameters import parameter_exception_text, PARAMETERS, StartupError

USAGE = f"""usage: {NODE_NAME} [--ros-args [-p NAME:=VALUE] [--params-file FILE] [-r FROM:=TO]]

Inverse-dynamics feedforward node of the 6-RR-RP-RR manipulator (package rrrp_dynamics).
Parameters: {', '.join(PARAMETERS)}.
"""


def _rcl_message(err) -> str:
    """Return rcl's error text on one line, without its source locations."""
    text = re.sub(r',? at /\S+:\d+', '', str(err))
    return ' '.join(text.split())


def _error(message: str) -> int:
    print(f'{NODE_NAME}: error: {message}', file=sys.stderr, flush=True)
    return 2


class _SignalState:
    rclpy_handles_them = False     # set once rclpy.init() has installed its handlers


_signals = _SignalState()


def _on_stop_signal(signum, frame):
    """
    Handle SIGINT/SIGTERM at the Python level, after rclpy's handler.

    rclpy's handler, installed by rclpy.init(), shuts the context down first and then calls
    this one.  Before rclpy.init(): KeyboardInterrupt (main() exits 0).  Afterwards nothing:
    the context shutdown stops spin(), and a KeyboardInterrupt would only break off the
    clean-up (a second Ctrl-C, or ``ros2 launch`` under ``timeout -s INT`` which signals the
    process group and the node: a traceback and exit -2 from inside destroy_node()).
    """
    if not _signals.rclpy_handles_them:
        raise KeyboardInterrupt


def _stop_quietly_on_signals():
    # Before rclpy.init(), which keeps this handler as the one it chains to.
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, _on_stop_signal)
        signal.signal(signal.SIGTERM, _on_stop_signal)


def _ignore_stop_signals():
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)


@contextlib.contextmanager
def _signals_held():
    stop = {signal.SIGINT, signal.SIGTERM}
    held = threading.current_thread() is threading.main_thread()
    if held:
        signal.pthread_sigmask(signal.SIG_BLOCK, stop)
    try:
        yield
    finally:
        if held:
            signal.pthread_sigmask(signal.SIG_UNBLOCK, stop)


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
        return _error(_rcl_message(err))
    if '-h' in extra or '--help' in extra:
        print(USAGE, end='')
        return 0
    if extra:
        return _error(f'unexpected arguments {extra} (ROS arguments go after --ros-args)')
    _stop_quietly_on_signals()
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
        with _signals_held():
            rclpy.init(args=argv)
            _signals.rclpy_handles_them = True
            # Its warning (rclpy's executor instead of the node's) waits for the node: a
            # start-up error stays the one line on stderr.
            executor_warnings = []
            executor = make_executor(warn=executor_warnings.append)
    except Exception as err:   # noqa: BLE001 — RCLError: unparsable --ros-args, params file
        return _error(_rcl_message(err))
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
        # Python's finalisation puts SIGINT back to SIG_DFL (a late Ctrl-C: exit -2); an
        # ignored signal it leaves alone.
        _ignore_stop_signals()
    return 0


if __name__ == '__main__':
    sys.exit(main())
