"""Where SIL work runs: a ``concurrent.futures`` executor, and a Ctrl-C-safe ordered map over it.

Everything that runs many SIL jobs (the fault campaign, calibration sessions) goes through
:func:`executor` and :func:`run_all`, so a cluster backend is one more branch in
:func:`executor`. Results are keyed by job index whatever order they finish in, so a caller that reduces
them in that order is deterministic for any number of workers.
"""

from __future__ import annotations

import concurrent.futures
import os
import signal
from typing import Any, Callable, Sequence


def cpu_workers(workers: int) -> int:
    """``workers``, or one per CPU for 0."""
    return workers or os.cpu_count() or 1


def _ignore_sigint(init: Callable[..., None] | None, args: tuple) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C and stops the pool
    if init is not None:
        init(*args)


def executor(workers: int, initializer: Callable[..., None] | None = None,
             initargs: tuple = ()) -> concurrent.futures.Executor:
    """A process pool of ``workers`` processes (0: one per CPU) whose workers leave Ctrl-C to the parent."""
    return concurrent.futures.ProcessPoolExecutor(max_workers=cpu_workers(workers), initializer=_ignore_sigint,
                                                  initargs=(initializer, initargs))


def run_all(pool: concurrent.futures.Executor, fn: Callable[[Any], Any], jobs: Sequence[Any],
            progress: Callable[[int], None] | None = None) -> tuple[dict[int, Any], bool]:
    """``fn`` over ``jobs`` on ``pool``: ({job index: result} of the jobs that finished, whether all did).

    On Ctrl-C the jobs not yet started are cancelled and what finished is returned; the caller
    puts results in job order, so its reduction does not depend on which worker was faster.
    ``progress(n)`` is called with the number finished so far.
    """
    futures = [pool.submit(fn, job) for job in jobs]
    index = {f: k for k, f in enumerate(futures)}
    done: dict[int, Any] = {}
    try:
        for fut in concurrent.futures.as_completed(futures):
            done[index[fut]] = fut.result()
            if progress is not None:
                progress(len(done))
    except KeyboardInterrupt:
        for fut in futures:
            fut.cancel()
        return done, False
    return done, True
