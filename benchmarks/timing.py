"""Wall-clock medians for the benchmark scripts beside this file (they ``import timing``)."""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable


def median_times(fns: list[Callable[[], object]], repeats: int) -> list[float]:
    """Median wall time (s) of each function over ``repeats`` runs after one warm-up run each.

    The functions take turns, so that a change of load on the machine hits them alike.
    """
    for fn in fns:
        fn()
    times: list[list[float]] = [[] for _ in fns]
    for _ in range(repeats):
        for fn, out in zip(fns, times):
            start = time.perf_counter()
            fn()
            out.append(time.perf_counter() - start)
    return [statistics.median(t) for t in times]


def median_time(fn: Callable[[], object], repeats: int) -> float:
    """Median wall time (s) of ``fn`` over ``repeats`` runs after one warm-up run."""
    return median_times([fn], repeats)[0]
