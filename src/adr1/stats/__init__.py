"""Statistics every judge shares: log-bootstrap confidence intervals and paired comparisons.

Scenarios and clips cut from one driving log are not independent (they share the road, the
traffic and often overlapping time), so every interval here resamples *logs* with
replacement and keeps all items of a drawn log together (a cluster bootstrap).
"""

from adr1.stats.bootstrap import (
    DEFAULT_CONFIDENCE,
    DEFAULT_RESAMPLES,
    Interval,
    bootstrap_interval,
    mean_interval,
    paired_mean_difference,
    ratio_interval,
    unit_index,
    unit_weights,
)

__all__ = [
    "DEFAULT_CONFIDENCE",
    "DEFAULT_RESAMPLES",
    "Interval",
    "bootstrap_interval",
    "mean_interval",
    "paired_mean_difference",
    "ratio_interval",
    "unit_index",
    "unit_weights",
]
