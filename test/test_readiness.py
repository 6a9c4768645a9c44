"""
Wait for a started node's own readiness, not for a fixed time.

``readiness.wait_for_ready_line`` (re-exported by ``live_replay``) and the demo's use of it,
with fake nodes: small Python processes that print a few lines and then the node's ready
line, or never, or die.  Fast: no kernel is compiled and no DDS is involved (the demo's
node dies before it would be).
"""
from __future__ import annotations

import subprocess
import sys
import textwrap
import time

from domains import module_domain
import pytest
from rrrp_dynamics import live_replay, readiness
from rrrp_dynamics.readiness import NodeStartError, READY_MARK, wait_for_ready_line

DOMAIN_ID = module_domain(54)
READY_LINE = '[INFO] [0.0] [inverse_dynamics_node]: ready: model x'
COMPILING = ('[INFO] [0.0] [inverse_dynamics_node]: compiling the core kernels (first start '
             'after an install, about 1 s)')
#: A fake node that becomes ready after 1 s, says one more line, and runs on.
READY_AFTER_1_S = f"""
import sys, time
print('starting up')
print({COMPILING!r})
print('numba: a warning of no interest')
time.sleep(1.0)
sys.stdout.write({READY_LINE!r} + '\\nafter the ready line\\n')  # one write: both lines at once
time.sleep(60)
"""
#: A fake node that never becomes ready.
NEVER_READY = """
import time
for k in range(3):
    print(f'still compiling {k}')
time.sleep(60)
"""
#: A fake node that dies at once.
DIES = """
import sys
print('starting up')
print('boom')
sys.exit(3)
"""


def fake_node(script: str, stdout=None, stderr=None) -> subprocess.Popen:
    """Start a fake node (unbuffered, so that its lines come when printed)."""
    return subprocess.Popen([sys.executable, '-u', '-c', textwrap.dedent(script)],
                            stdout=stdout, stderr=stderr, stdin=subprocess.DEVNULL)


@pytest.fixture
def started(tmp_path):
    """Start fake nodes, their output to a log file or a pipe; all killed at the end."""
    processes = []

    def start(script: str, output='file'):
        if output == 'file':
            log = tmp_path / f'node{len(processes)}.log'
            with open(log, 'wb') as stream:
                process = fake_node(script, stdout=stream, stderr=subprocess.STDOUT)
        else:                   # its output in a pipe (the node logs to stderr)
            process = fake_node(script, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
            log = process.stdout
        processes.append(process)
        return process, log

    yield start
    for process in processes:
        if process.poll() is None:
            process.kill()
        process.wait()
        if process.stdout is not None:
            process.stdout.close()


@pytest.mark.parametrize('output', ['file', 'pipe'])
def test_the_wait_ends_at_the_ready_line(started, output):
    process, log = started(READY_AFTER_1_S, output)
    seen = []
    waited = wait_for_ready_line(log, process, timeout=30.0, echo=seen.append)
    assert 0.9 <= waited < 10.0, waited
    assert process.poll() is None
    assert seen[:2] == ['starting up', COMPILING]
    assert seen[-1] == READY_LINE and READY_MARK in READY_LINE
    if output == 'pipe':        # not read past the ready line: the rest is the caller's
        process.kill()
        assert process.communicate()[0].startswith(b'after the ready line\n')


def test_progress_is_reported_while_waiting(started):
    process, log = started(READY_AFTER_1_S)
    calls = []
    wait_for_ready_line(log, process, timeout=30.0, progress=calls.append, progress_every=0.3)
    assert len(calls) >= 2 and calls == sorted(calls), calls
    assert 0.3 <= calls[0] < calls[-1] < 10.0, calls


@pytest.mark.parametrize('output', ['file', 'pipe'])
def test_a_node_that_is_never_ready_times_out_with_its_last_lines(started, output):
    process, log = started(NEVER_READY, output)
    started_at = time.monotonic()
    with pytest.raises(NodeStartError) as raised:
        wait_for_ready_line(log, process, timeout=2.0)
    elapsed = time.monotonic() - started_at
    assert 2.0 <= elapsed < 30.0, elapsed           # its own limit, not another's
    message = str(raised.value)
    assert message.startswith('the node did not log its ready line ')
    assert READY_MARK in message and 'within 2 s' in message
    assert message.endswith('still compiling 0\nstill compiling 1\nstill compiling 2'), message
    assert (str(log) if output == 'file' else 'its output') in message
    assert process.poll() is None           # the wait does not stop it: the caller does


@pytest.mark.parametrize('output', ['file', 'pipe'])
def test_a_node_that_dies_is_reported_at_once(started, output):
    process, log = started(DIES, output)
    started_at = time.monotonic()
    with pytest.raises(NodeStartError) as raised:
        wait_for_ready_line(log, process, timeout=60.0)
    assert time.monotonic() - started_at < 30.0          # not the 60 s limit
    message = str(raised.value)
    assert 'the inverse-dynamics node exited (exit code 3) before it logged its ready line' \
        in message
    assert message.endswith('starting up\nboom'), message


def test_a_node_killed_by_a_signal_is_named_so(started):
    process, log = started(NEVER_READY)
    process.kill()
    with pytest.raises(NodeStartError, match=r'exit code -9 \(SIGKILL\)'):
        wait_for_ready_line(log, process, timeout=60.0)


def test_a_log_file_that_does_not_exist_yet_is_waited_for(tmp_path):
    log = tmp_path / 'later.log'
    script = f"""
        import time
        time.sleep(0.5)
        with open({str(log)!r}, 'w') as log:
            print({READY_LINE!r}, file=log, flush=True)
            time.sleep(60)
        """
    process = fake_node(script)
    try:
        assert 0.4 <= wait_for_ready_line(log, process, timeout=30.0) < 10.0
    finally:
        process.kill()
        process.wait()


# ----- the demo ---------------------------------------------------------------------------------
def _dying_demo(tmp_path, monkeypatch, script, **options):
    """Run the demo with a fake node; the BagError it raises and the seconds it took."""
    pytest.importorskip('matplotlib', reason='the demo plots (pip install .[plot])')
    pytest.importorskip('rosbags', reason='the demo writes bags (pip install .[bag])')
    from rrrp_dynamics import demo
    monkeypatch.setenv('ROS_DOMAIN_ID', str(DOMAIN_ID))
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    started_at = time.monotonic()
    with pytest.raises(readiness.BagError) as raised:
        demo.run_demo(tmp_path / 'results', command=[sys.executable, '-u', '-c',
                                                     textwrap.dedent(script)], **options)
    return str(raised.value), time.monotonic() - started_at


def test_the_demo_reports_a_node_that_dies_before_it_is_ready_at_once(tmp_path, monkeypatch,
                                                                      capsys):
    script = f"""
        import sys, time
        print({COMPILING!r})
        print('Traceback (most recent call last): of no interest until it dies')
        time.sleep(0.5)
        print('boom')
        sys.exit(3)
        """
    message, took = _dying_demo(tmp_path, monkeypatch, script)
    assert took < 30.0, took                # the bags take a moment; no 600 s limit waited out
    log = tmp_path / 'results' / 'node.log'
    assert message.startswith('the inverse-dynamics node exited (exit code 3) before it logged '
                              f'its ready line; last lines of {log}:\n'), message
    assert message.endswith('\nboom'), message
    printed = capsys.readouterr().out
    assert 'demo: node: compiling the core kernels (first start after an install' in printed
    assert 'demo: node: Traceback' not in printed          # noise is not echoed
    assert not (tmp_path / 'results' / 'output_bag').exists()


def test_the_demo_reports_a_node_that_dies_after_it_is_ready_with_its_exit_code(
        tmp_path, monkeypatch):
    pytest.importorskip('rclpy', reason='the live replay needs rclpy')
    script = f"""
        import sys, time
        print({READY_LINE!r})
        time.sleep(0.5)
        print('gone')
        sys.exit(4)
        """
    message, took = _dying_demo(tmp_path, monkeypatch, script)
    assert took < 30.0, took                # not the 60 s of the discovery wait
    log = tmp_path / 'results' / 'node.log'
    assert message.startswith('the inverse-dynamics node exited (exit code 4); last lines of '
                              f'{log}:\n{READY_LINE}\ngone'), message


def test_the_demo_names_its_ready_limit(tmp_path, monkeypatch, capsys):
    message, took = _dying_demo(tmp_path, monkeypatch, NEVER_READY, ready_timeout=1.5)
    assert took < 30.0, took
    log = tmp_path / 'results' / 'node.log'
    assert message.startswith('the node did not log its ready line '), message
    assert f'within 1.5 s; last lines of {log}:\n' in message
    assert message.endswith('still compiling 2'), message


def test_the_demo_refuses_a_ready_timeout_that_is_not_positive(tmp_path):
    from rrrp_dynamics import demo
    with pytest.raises(readiness.BagError, match='--ready-timeout must be > 0 s, got 0'):
        demo.run_demo(tmp_path / 'results', ready_timeout=0)
    assert not (tmp_path / 'results').exists()


def test_live_replay_gives_the_same_wait():
    """Benches and helpers import the wait from live_replay: the very same objects."""
    for name in ('wait_for_ready_line', 'NodeStartError', 'READY_MARK', 'READY_TIMEOUT',
                 'exit_status', 'quote_tail', 'last_lines'):
        assert getattr(live_replay, name) is getattr(readiness, name), name
