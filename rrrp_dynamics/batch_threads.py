"""
A table's rows in contiguous parts, one Python thread a part: the batch kernels' runner.

The entry kernels release the GIL (``nogil``), so threads run them at once.  ``in_parts``
splits N rows into at most ``threads`` parts of at least ``min_rows`` rows, runs the first
part in the calling thread and the others in threads of their own, and returns each part's
outcome in row order; an exception raised in any part is raised again in the caller.  Used
by ``InverseDynamics.solve_batch`` and ``.regressor``.

Core (no ROS): numpy and the standard library only.
"""
import threading

import numpy as np

#: The fewest rows worth a thread of their own.
MIN_ROWS = 256


def check_threads(threads) -> int:
    """Return threads as an int ≥ 1, else raise ValueError naming it."""
    threads = int(threads)
    if threads < 1:
        raise ValueError(f'threads must be ≥ 1, got {threads}')
    return threads


def in_parts(count: int, threads: int, run_part, min_rows: int = MIN_ROWS) -> list:
    """Run run_part(start, stop) over the parts of count rows; return the outcomes in order."""
    parts = max(1, min(count // min_rows, check_threads(threads)))
    bounds = np.linspace(0, count, parts + 1).round().astype(np.int64)
    outcomes = [None] * parts

    def run(part):
        try:
            outcomes[part] = run_part(int(bounds[part]), int(bounds[part + 1]))
        except BaseException as err:    # noqa: B036 — raised again in the calling thread
            outcomes[part] = err

    workers = [threading.Thread(target=run, args=(part,), daemon=True)
               for part in range(1, parts)]
    for worker in workers:
        worker.start()
    try:
        run(0)
    finally:
        for worker in workers:
            worker.join()
    for outcome in outcomes:
        if isinstance(outcome, BaseException):
            raise outcome
    return outcomes
