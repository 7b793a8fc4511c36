"""Ordered parallel map for dataset writers: workers write files, the caller owns the manifest."""

from __future__ import annotations

import multiprocessing as mp
import signal
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from itertools import islice
from typing import TypeVar

from adr1.errors import Adr1Error

Job = TypeVar("Job")
Result = TypeVar("Result")
AHEAD = 2
"""Jobs in flight per worker: enough to keep every worker busy, few enough to bound memory."""


class WorkerDiedError(Adr1Error, RuntimeError):
    """A worker process died (killed, out of memory) before it finished its job."""


def _ignore_interrupt() -> None:
    """Worker initialiser: Ctrl-C reaches the parent, which stops the pool and reports once."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def ordered_map(fn: Callable[[Job], Result], jobs: Iterable[Job], workers: int) -> Iterator[Result]:
    """``fn`` over ``jobs`` in ``workers`` processes (in this process when ``workers <= 1``), results in job order.

    ``fn`` must be a module-level function. Processes fork where the platform allows it. A
    worker that dies raises :class:`WorkerDiedError` here instead of leaving the map waiting;
    an exception raised by ``fn`` is raised here as it is. Either way the jobs not yet
    started are cancelled. On Ctrl-C the workers are stopped at once and ``KeyboardInterrupt``
    is raised here.
    """
    if workers <= 1:
        yield from map(fn, jobs)
        return
    ctx = mp.get_context("fork" if "fork" in mp.get_all_start_methods() else "spawn")
    todo = iter(jobs)
    pool = ProcessPoolExecutor(workers, mp_context=ctx, initializer=_ignore_interrupt)
    try:
        pending: deque[Future[Result]] = deque(pool.submit(fn, job) for job in islice(todo, AHEAD * workers))
        while pending:
            try:
                result = pending.popleft().result()
                pending.extend(pool.submit(fn, job) for job in islice(todo, 1))
            except BrokenProcessPool:
                raise WorkerDiedError(
                    "a worker process died (killed, or out of memory?) before every job finished;"
                    " everything finished before it is kept: rerun the same command to resume"
                ) from None
            yield result
    except KeyboardInterrupt:
        # Workers ignore Ctrl-C and would finish their job (a whole log) first; the caller keeps what was finished.
        for process in (getattr(pool, "_processes", None) or {}).values():
            process.terminate()
        raise
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
