"""
The wait for a started node's own readiness: its ready line, or why it never came.

The demo, the tests and the benches that start the node as a process follow its log
(a file, or the pipe of its output) until it logs ``ready``, before they wait for DDS
discovery: a first start after an install compiles the core kernels, which takes a while.
A node that exits first, or never says it, is a ``NodeStartError`` with its exit code and
the last lines of its log.

A tool: imports ``rosbag_io`` (BagError); no rclpy.
"""
from __future__ import annotations

from collections import deque
from collections.abc import Callable
import os
from pathlib import Path
import select
import signal
import time
from typing import IO

from .rosbag_io import BagError

#: The node logs exactly one line with this, when it is ready (rclpy's console format
#: ``[INFO] [stamp] [inverse_dynamics_node]: ready: model …``); no other line says ready.
READY_MARK = ']: ready:'
#: How long (s) a started node may take to log its ready line: a first start after an
#: install compiles the core kernels (doc/performance.md; a slow machine takes longer).
READY_TIMEOUT = 600.0
#: Lines of a node's log quoted in an error about it.
TAIL_LINES = 20
#: How often (s) a wait for the ready line looks at the log and at the process.
READY_POLL = 0.05
#: After a process exited, how long (s) its pipe may stay silent before the wait stops
#: reading it, and how long it reads at most (a child of it may hold the pipe open).
PIPE_DRAIN_SILENCE = 0.5
PIPE_DRAIN_LIMIT = 5.0


class NodeStartError(BagError):
    """A started node exited, or did not log its ready line in time (the message says)."""


def exit_status(code: int) -> str:
    """Describe a process's exit code: ``exit code 3``, ``exit code -9 (SIGKILL)``."""
    if code < 0:
        try:
            return f'exit code {code} ({signal.Signals(-code).name})'
        except ValueError:
            pass
    return f'exit code {code}'


def quote_tail(where: str, lines) -> str:
    """Return '; last lines of WHERE:' and the lines, for an error message about a node."""
    lines = [line for line in lines if line.strip()]
    if not lines:
        return f'; {where} is empty'
    return f'; last lines of {where}:\n' + '\n'.join(lines)


def last_lines(path: Path, count: int = TAIL_LINES) -> list[str]:
    """Return the last ``count`` lines of a log file (none when it cannot be read)."""
    try:
        return path.read_text(encoding='utf-8', errors='replace').splitlines()[-count:]
    except OSError:
        return []


def _decode(raw: bytes) -> str:
    return raw.decode('utf-8', errors='replace').rstrip('\r\n')


class _FileLines:
    """
    The lines of a log file as it grows (``tail -f``), from its start.

    The file need not exist yet.  Reading ahead is harmless here (the file keeps what was
    read), so it is read in chunks.
    """

    def __init__(self, path: Path):
        self.where, self.path = str(path), path
        self.fd, self.partial = None, b''

    def _read(self) -> bytes:
        if self.fd is None:
            try:
                self.fd = os.open(self.path, os.O_RDONLY)
            except FileNotFoundError:
                return b''
        return os.read(self.fd, 1 << 16)

    def poll(self, wait: float) -> list[str]:
        """Return the complete lines written since the last call (waits ``wait`` if none)."""
        chunk = self._read()
        if not chunk:
            time.sleep(wait)
            return []
        *lines, self.partial = (self.partial + chunk).split(b'\n')
        return [_decode(line) for line in lines]

    def rest(self) -> list[str]:
        """Return every line left, the unfinished last one too (the writer has exited)."""
        lines = []
        while chunk := self._read():
            *complete, self.partial = (self.partial + chunk).split(b'\n')
            lines += [_decode(line) for line in complete]
        if self.partial:
            lines.append(_decode(self.partial))
            self.partial = b''
        return lines

    def close(self):
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None


class _PipeLines:
    """
    The lines of a pipe (a process's stdout or stderr), one at a time.

    Read byte by byte from its file descriptor and never past the line asked for: what
    follows the ready line stays in the pipe for the caller (``communicate()``, a read of
    the file object).  The file object must not have been read from before (its buffer
    would hold lines this never sees).
    """

    def __init__(self, stream: IO):
        self.where, self.fd = 'its output', stream.fileno()
        self.partial, self.eof = b'', False

    def _line(self, wait: float) -> str | None:
        """Return the next complete line if it comes within ``wait`` (None: not yet)."""
        while not self.eof and select.select([self.fd], [], [], wait)[0]:
            byte = os.read(self.fd, 1)
            if not byte:
                self.eof = True
                break
            if byte == b'\n':
                line, self.partial = _decode(self.partial), b''
                return line
            self.partial += byte
            wait = 0.0
        return None

    def poll(self, wait: float) -> list[str]:
        """Return the next line if one is complete within ``wait`` (at EOF: waits, none)."""
        if self.eof:
            time.sleep(wait)
            return []
        line = self._line(wait)
        return [] if line is None else [line]

    def rest(self) -> list[str]:
        """Return the lines left (the process has exited), the unfinished last one too."""
        lines, deadline = [], time.monotonic() + PIPE_DRAIN_LIMIT
        while (time.monotonic() < deadline
               and (line := self._line(PIPE_DRAIN_SILENCE)) is not None):
            lines.append(line)
        if self.partial:
            lines.append(_decode(self.partial))
            self.partial = b''
        return lines

    def close(self):
        pass                    # the pipe is the caller's


def wait_for_ready_line(output: Path | IO, process, timeout: float = READY_TIMEOUT,
                        echo: Callable[[str], None] | None = None,
                        progress: Callable[[float], None] | None = None,
                        progress_every: float = 10.0) -> float:
    """
    Wait until a started node logs its ready line; return the seconds waited.

    ``output`` is where the node's log goes: a file (a path; followed as it grows) or the
    pipe of its stdout or stderr (a file object; read no further than the ready line).
    ``process`` is its ``subprocess.Popen`` (anything with ``poll()`` and ``returncode``).
    ``echo(line)`` (optional) gets each line read, the ready line last; ``progress(s)``
    (optional) is called every ``progress_every`` s of waiting.

    Raises NodeStartError at once when the process exits before its ready line (its exit
    code and the last lines of its log), and after ``timeout`` s without it (what was
    waited for and the last lines).  The wait is for the node's own readiness only: DDS
    discovery of its topics comes after (``LiveLink.wait_ready``).
    """
    lines = _FileLines(Path(output)) if isinstance(output, (str, Path)) else _PipeLines(output)
    tail = deque(maxlen=TAIL_LINES)
    start = time.monotonic()
    deadline, next_progress = start + timeout, start + progress_every
    try:
        while True:
            # Polled before reading: once it has exited, what is read is all it wrote.
            exited = process.poll() is not None
            for line in lines.rest() if exited else lines.poll(READY_POLL):
                tail.append(line)
                if echo is not None:
                    echo(line)
                if READY_MARK in line:
                    return time.monotonic() - start
            now = time.monotonic()
            if exited:
                raise NodeStartError(
                    f'the inverse-dynamics node exited ({exit_status(process.returncode)}) '
                    f'before it logged its ready line{quote_tail(lines.where, tail)}')
            if now >= deadline:
                unfinished = [_decode(lines.partial)] if lines.partial else []
                raise NodeStartError(
                    f'the node did not log its ready line ("...{READY_MARK} ...") within '
                    f'{timeout:g} s{quote_tail(lines.where, [*tail, *unfinished])}')
            if progress is not None and now >= next_progress:
                progress(now - start)
                next_progress += progress_every
    finally:
        lines.close()
