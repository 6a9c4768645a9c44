"""
Ctrl-C and SIGTERM for the package's nodes: a clean stop with exit 0, never a traceback.

Every console script that spins a node (``inverse_dynamics_node``, the twin's nodes) calls
``stop_quietly_on_signals()`` before ``rclpy.init()`` (run inside ``signals_held()``, then
``rclpy_handles_them()``), and ``ignore_stop_signals()`` after its clean-up.

Beside the node: the standard library only.
"""
import contextlib
import re
import signal
import threading


class _SignalState:
    rclpy_handles_them = False     # set once rclpy.init() has installed its handlers


_signals = _SignalState()


def rcl_message(err) -> str:
    """Return rcl's error text on one line, without its source locations."""
    text = re.sub(r',? at /\S+:\d+', '', str(err))
    return ' '.join(text.split())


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


def stop_quietly_on_signals():
    """Install the handler; before rclpy.init(), which keeps it as the one it chains to."""
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, _on_stop_signal)
        signal.signal(signal.SIGTERM, _on_stop_signal)


def rclpy_handles_them():
    """Note that rclpy.init() has installed its handlers (call it inside signals_held())."""
    _signals.rclpy_handles_them = True


def ignore_stop_signals():
    """
    Ignore SIGINT/SIGTERM from now on (after the clean-up).

    Python's finalisation puts SIGINT back to SIG_DFL (a late Ctrl-C: exit -2); an ignored
    signal it leaves alone.
    """
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)


@contextlib.contextmanager
def signals_held():
    """Hold SIGINT/SIGTERM back while rclpy.init() installs its handlers."""
    stop = {signal.SIGINT, signal.SIGTERM}
    held = threading.current_thread() is threading.main_thread()
    if held:
        signal.pthread_sigmask(signal.SIG_BLOCK, stop)
    try:
        yield
    finally:
        if held:
            signal.pthread_sigmask(signal.SIG_UNBLOCK, stop)
