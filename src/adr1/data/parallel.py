"""Ordered parallel map for dataset writers: workers write files, the caller owns the manifest."""

from __future__ import annotations

import multiprocessing as mp
from collections.abc import Callable, Iterable, Iterator
from typing import TypeVar

Job = TypeVar("Job")
Result = TypeVar("Result")


def ordered_map(fn: Callable[[Job], Result], jobs: Iterable[Job], workers: int) -> Iterator[Result]:
    """``fn`` over ``jobs`` in ``workers`` processes (in this process when ``workers <= 1``), results in job order.

    ``fn`` must be a module-level function. Processes fork where the platform allows it.
    """
    if workers <= 1:
        yield from map(fn, jobs)
        return
    ctx = mp.get_context("fork" if "fork" in mp.get_all_start_methods() else "spawn")
    with ctx.Pool(workers) as pool:
        yield from pool.imap(fn, jobs)
