"""Percentile bootstrap over independent units (logs), vectorised over resamples.

A resample draws U units with replacement from the U units of a benchmark; it is held as
``weights`` float[R, U], how many times each unit was drawn in each of R resamples (every row
sums to U). A statistic is then any function of per-unit sums, evaluated for all resamples at
once: a mean over items is ``(weights @ sums) / (weights @ counts)``, a ratio of summed counts
(an IoU summed over a benchmark) is ``(weights @ numerators) / (weights @ denominators)``.
The interval is the (α/2, 1 − α/2) percentile of the R resampled statistics.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

DEFAULT_RESAMPLES = 2000
DEFAULT_CONFIDENCE = 0.95


@dataclass(frozen=True)
class Interval:
    """A point estimate with its bootstrap interval ``[low, high]`` over ``units`` independent units."""

    value: float
    low: float
    high: float
    units: int
    confidence: float = DEFAULT_CONFIDENCE
    resamples: int = DEFAULT_RESAMPLES

    def scaled(self, factor: float) -> Interval:
        """The same interval in other units (say ×100 for percent)."""
        return Interval(self.value * factor, self.low * factor, self.high * factor, self.units, self.confidence, self.resamples)

    def excludes_zero(self) -> bool:
        """Whether the whole interval lies on one side of 0 (a paired difference that is not noise); never without bounds."""
        return self.low > 0.0 or self.high < 0.0

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form: ``value``, ``low``, ``high`` (``None`` without bounds), ``units``, ``confidence``, ``resamples``."""
        bound = {k: (v if np.isfinite(v) else None) for k, v in (("low", self.low), ("high", self.high))}
        return {"value": self.value, **bound, "units": self.units, "confidence": self.confidence, "resamples": self.resamples}

    @classmethod
    def from_dict(cls, d: dict[str, Any], where: str = "interval") -> Interval:
        """The inverse of :meth:`to_dict`; a missing or non-numeric field is a ``ValueError`` naming it."""

        def bound(key: str) -> float:
            return float("nan") if d[key] is None else float(d[key])

        try:
            return cls(
                float(d["value"]),
                bound("low"),
                bound("high"),
                int(d["units"]),
                float(d.get("confidence", DEFAULT_CONFIDENCE)),
                int(d.get("resamples", DEFAULT_RESAMPLES)),
            )
        except (KeyError, TypeError, ValueError) as err:
            raise ValueError(f"{where}: not an interval ({err!r}); expected value, low, high, units") from None


def unit_index(units: Sequence[str]) -> tuple[np.ndarray, list[str]]:
    """``(index int[N], names)``: item i belongs to unit ``names[index[i]]`` (names sorted, so the result is order-free)."""
    names = sorted(set(units))
    lookup = {name: i for i, name in enumerate(names)}
    return np.array([lookup[u] for u in units], dtype=np.int64), names


def unit_weights(n_units: int, resamples: int = DEFAULT_RESAMPLES, seed: int = 0) -> np.ndarray:
    """float[R, U]: how often each of ``n_units`` units is drawn in each of ``resamples`` bootstrap resamples."""
    if n_units < 1:
        raise ValueError(f"a bootstrap needs at least one unit, got {n_units}")
    if resamples < 1:
        raise ValueError(f"resamples must be at least 1, got {resamples}")
    rng = np.random.default_rng(seed)
    return rng.multinomial(n_units, np.full(n_units, 1.0 / n_units), size=resamples).astype(np.float64)


def bootstrap_interval(
    statistic: Callable[[np.ndarray], np.ndarray],
    n_units: int,
    resamples: int = DEFAULT_RESAMPLES,
    confidence: float = DEFAULT_CONFIDENCE,
    seed: int = 0,
) -> Interval:
    """The percentile interval of ``statistic`` (weights float[R, U] → float[R]) over log resamples.

    The point value is the statistic at weight 1 for every unit (the data as observed).
    Resamples where the statistic is undefined (NaN: say, no instance drawn) are left out; if
    all of them are, or there is only one unit (its resamples are all the same data, which says
    nothing about another log), the bounds are NaN.
    """
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must lie in (0, 1), got {confidence}")
    value = float(np.asarray(statistic(np.ones((1, n_units))), dtype=np.float64).reshape(-1)[0])
    stats = np.asarray(statistic(unit_weights(n_units, resamples, seed)), dtype=np.float64).reshape(-1)
    stats = stats[np.isfinite(stats)]
    alpha = 1.0 - confidence
    if stats.size == 0 or n_units < 2:
        return Interval(value, float("nan"), float("nan"), n_units, confidence, resamples)
    low, high = np.quantile(stats, [alpha / 2.0, 1.0 - alpha / 2.0])
    return Interval(value, float(low), float(high), n_units, confidence, resamples)


def _ratio(numerators: np.ndarray, denominators: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
    def statistic(weights: np.ndarray) -> np.ndarray:
        den = weights @ denominators
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(den > 0, (weights @ numerators) / np.where(den > 0, den, 1.0), np.nan)

    return statistic


def ratio_interval(
    numerators: np.ndarray,
    denominators: np.ndarray,
    resamples: int = DEFAULT_RESAMPLES,
    confidence: float = DEFAULT_CONFIDENCE,
    seed: int = 0,
) -> Interval:
    """Σ numerators / Σ denominators over resampled units, from per-unit float[U] sums (an IoU: ∩ over ∪)."""
    num, den = np.asarray(numerators, dtype=np.float64), np.asarray(denominators, dtype=np.float64)
    if num.shape != den.shape or num.ndim != 1:
        raise ValueError(f"numerators {num.shape} and denominators {den.shape} must be equal 1-D per-unit sums")
    return bootstrap_interval(_ratio(num, den), num.size, resamples, confidence, seed)


def mean_interval(
    values: Sequence[float] | np.ndarray,
    units: Sequence[str],
    resamples: int = DEFAULT_RESAMPLES,
    confidence: float = DEFAULT_CONFIDENCE,
    seed: int = 0,
) -> Interval:
    """The mean of per-item ``values`` with its interval, items grouped by their ``units`` (log names)."""
    v = np.asarray(values, dtype=np.float64)
    if v.ndim != 1 or v.size != len(units) or v.size == 0:
        raise ValueError(f"need one unit per value and at least one value, got {v.size} values and {len(units)} units")
    if not np.isfinite(v).all():
        raise ValueError("values must be finite")
    index, names = unit_index(units)
    return ratio_interval(
        np.bincount(index, v, len(names)), np.bincount(index, None, len(names)).astype(np.float64), resamples, confidence, seed
    )


def paired_mean_difference(
    a: Sequence[float] | np.ndarray,
    b: Sequence[float] | np.ndarray,
    units: Sequence[str],
    resamples: int = DEFAULT_RESAMPLES,
    confidence: float = DEFAULT_CONFIDENCE,
    seed: int = 0,
) -> Interval:
    """Mean of ``a − b`` over paired items (the same scenario scored twice), resampled by unit."""
    da, db = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if da.shape != db.shape:
        raise ValueError(f"paired values must have one shape, got {da.shape} and {db.shape}")
    return mean_interval(da - db, units, resamples, confidence, seed)
