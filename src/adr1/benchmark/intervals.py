"""RFB intervals and paired comparisons, computed from the per-clip counts an ``rfb.json`` carries.

Every clip record (``per_clip`` in ``rfb.json``, written by :class:`~adr1.benchmark.metrics.RFBMetrics`)
holds the clip's ``id``, its source ``log``, its ``failure_type`` and its sufficient statistics:
``g_iou`` {``intersection``, ``union``} over classes 0..16, ``f_iou`` {``intersection``,
``union``}, ``daf`` {``iou_sum``, ``instances``}, ``surface`` {``intersection``, ``union``} over the
ground classes 11..14, and ``safety_penalty`` (or ``None``). A benchmark metric is a function of
the counts summed over clips, so summing them per log and resampling logs with replacement
(:mod:`adr1.stats`, a cluster bootstrap: clips of one log are not independent) gives its 95 %
interval, and evaluating two results under the same resampled logs gives the interval of their
paired difference on the clips they share.

Groups: ``failure`` (every failure clip: the headline), ``offroad``, ``static``, ``dynamic`` and
``safe`` (the safe originals, reported apart). Metrics: ``g_iou`` (mean over the classes seen in
the resample), ``f_iou``, ``daf`` (mean instance IoU), ``surface`` (mean over the ground classes
seen) and ``risk_flagged`` (share of clips whose safety penalty exceeds the threshold), all in
percent. A group's units are the logs that hold its clips.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from adr1.stats import Interval, bootstrap_interval

GROUPS: tuple[str, ...] = ("failure", "offroad", "static", "dynamic", "safe")
HEADLINE_METRICS: tuple[str, ...] = ("g_iou", "f_iou", "daf", "surface", "risk_flagged")
_FAILURE_KINDS = ("offroad", "static", "dynamic")


@dataclass(frozen=True)
class ClipCounts:
    """The per-clip records of one result as arrays, row n = clip n."""

    ids: list[str]
    logs: list[str]
    types: np.ndarray
    sums: dict[str, tuple[np.ndarray, np.ndarray]]
    """metric -> (numerators, denominators): float[N, C] for the class means, float[N] for the ratios."""


def _field(record: dict[str, Any], path: str, where: str) -> Any:
    value: Any = record
    for key in path.split("."):
        if not isinstance(value, dict) or key not in value:
            raise ValueError(f"{where}: field {path!r} is missing")
        value = value[key]
    return value


def clip_counts(records: Sequence[dict[str, Any]], threshold: float, where: str = "per_clip") -> ClipCounts:
    """The records of ``per_clip`` as :class:`ClipCounts`; ``threshold`` is the risk threshold flags are taken at."""
    if not records:
        raise ValueError(f"{where}: no clips")
    cols: dict[str, list[Any]] = {k: [] for k in ("gi", "gu", "fi", "fu", "ds", "dn", "si", "su", "flag", "scored")}
    ids, logs, types = [], [], []
    for n, r in enumerate(records):
        at = f"{where}[{n}]"
        ids.append(str(_field(r, "id", at)))
        logs.append(str(_field(r, "log", at)))
        types.append(str(_field(r, "failure_type", at)))
        for key, path in (
            ("gi", "g_iou.intersection"),
            ("gu", "g_iou.union"),
            ("fi", "f_iou.intersection"),
            ("fu", "f_iou.union"),
            ("ds", "daf.iou_sum"),
            ("dn", "daf.instances"),
            ("si", "surface.intersection"),
            ("su", "surface.union"),
        ):
            cols[key].append(_field(r, path, at))
        penalty = _field(r, "safety_penalty", at)
        cols["flag"].append(0.0 if penalty is None else float(float(penalty) > threshold))
        cols["scored"].append(0.0 if penalty is None else 1.0)
    if len(set(ids)) != len(ids):
        raise ValueError(f"{where}: clip ids repeat")
    try:
        a = {k: np.asarray(v, dtype=np.float64) for k, v in cols.items()}
    except ValueError as err:
        raise ValueError(f"{where}: counts of unequal length ({err})") from None
    sums = {
        "g_iou": (a["gi"], a["gu"]),
        "f_iou": (a["fi"], a["fu"]),
        "daf": (a["ds"], a["dn"]),
        "surface": (a["si"], a["su"]),
        "risk_flagged": (a["flag"], a["scored"]),
    }
    return ClipCounts(ids, logs, np.asarray(types), sums)


def group_rows(types: np.ndarray, group: str) -> np.ndarray:
    """bool[N]: the clips of ``group`` (``failure`` = every failure type, ``safe`` = ``none``)."""
    if group == "failure":
        return np.isin(types, _FAILURE_KINDS)
    if group == "safe":
        return types == "none"
    if group in _FAILURE_KINDS:
        return types == group
    raise ValueError(f"unknown RFB group {group!r}; choose one of {list(GROUPS)}")


def metric_statistic(counts: ClipCounts, metric: str, rows: np.ndarray, units: list[str]) -> Callable[[np.ndarray], np.ndarray]:
    """The statistic weights float[R, U] -> percent float[R] of ``metric`` on the clips ``rows`` bool[N].

    Column u of the weights is log ``units[u]``; every clip of ``rows`` must belong to one of them.
    """
    lookup = {name: u for u, name in enumerate(units)}
    unit = np.array([lookup[counts.logs[i]] for i in np.flatnonzero(rows)], dtype=np.int64)
    num, den = (np.zeros((len(units), *v.shape[1:])) for v in counts.sums[metric])
    np.add.at(num, unit, counts.sums[metric][0][rows])
    np.add.at(den, unit, counts.sums[metric][1][rows])

    def statistic(weights: np.ndarray) -> np.ndarray:
        n, d = weights @ num, weights @ den
        seen = d > 0
        ratio = np.where(seen, n / np.where(seen, d, 1.0), 0.0)
        if ratio.ndim == 1:
            return np.where(seen, 100.0 * ratio, np.nan)
        classes = seen.sum(axis=1)
        return np.where(classes > 0, 100.0 * ratio.sum(axis=1) / np.maximum(classes, 1), np.nan)

    return statistic


def _as_dict(interval: Interval) -> dict[str, Any] | None:
    return interval.to_dict() if np.isfinite(interval.value) else None


def _interval(statistic: Callable[[np.ndarray], np.ndarray], n_units: int) -> dict[str, Any] | None:
    return _as_dict(bootstrap_interval(statistic, n_units))


def _difference(a: Callable[[np.ndarray], np.ndarray], b: Callable[[np.ndarray], np.ndarray]) -> Callable[[np.ndarray], np.ndarray]:
    """The statistic ``a(w) - b(w)`` of bootstrap weights ``w``."""
    return lambda w: a(w) - b(w)


def headline_intervals(records: Sequence[dict[str, Any]], threshold: float) -> dict[str, dict[str, Any]]:
    """``{group: {"clips", "logs", metric: interval dict or None}}`` for every group and headline metric.

    An interval dict is :meth:`adr1.stats.Interval.to_dict` in percent; ``None`` where the group
    has no clips or the metric nothing to measure.
    """
    out: dict[str, dict[str, Any]] = {}
    counts = clip_counts(records, threshold) if records else None
    for group in GROUPS:
        rows = group_rows(counts.types, group) if counts else np.zeros(0, bool)
        entry: dict[str, Any] = {"clips": int(rows.sum()), "logs": 0}
        if counts is not None and rows.any():
            names = sorted({counts.logs[i] for i in np.flatnonzero(rows)})
            entry["logs"] = len(names)
            for metric in HEADLINE_METRICS:
                entry[metric] = _interval(metric_statistic(counts, metric, rows, names), len(names))
        else:
            entry.update(dict.fromkeys(HEADLINE_METRICS))
        out[group] = entry
    return out


def _label(result: dict[str, Any]) -> str:
    dataset = result.get("dataset", {})
    return f"{result.get('model', '?')} on {dataset.get('path', '?') if isinstance(dataset, dict) else dataset}"


def compare_rfb(a: dict[str, Any], b: dict[str, Any], labels: tuple[str, str] | None = None) -> dict[str, Any]:
    """The paired difference A − B of every headline metric on the clips both results scored, with its interval.

    ``a`` and ``b`` are ``rfb.json`` contents; ``labels`` name them in messages and in the output
    (default: model and dataset path; pass the file paths). Refuses (``ValueError`` naming both)
    results in different frames or under different configurations, results without ``per_clip``
    counts, with no clip in common, or whose common clips disagree on log or failure type.

    Returns ``{"a", "b", "frame", "clips", "logs", "difference": "a - b, percentage points",
    "groups": {group: {"clips", "logs", metric: interval dict or None}}}``: each interval dict
    (:meth:`adr1.stats.Interval.to_dict`) holds the difference of A's and B's metric, both
    computed on the common clips of the group under the same resampled logs.
    """
    la, lb = labels or (_label(a), _label(b))
    both = f"{la} and {lb}"
    if a.get("frame") != b.get("frame"):
        raise ValueError(f"{both}: scored in different frames ({a.get('frame')!r} vs {b.get('frame')!r}); rerun one with --frame")
    ca, cb = a.get("config"), b.get("config")
    if ca != cb:
        keys = sorted(k for k in set(ca or {}) | set(cb or {}) if (ca or {}).get(k) != (cb or {}).get(k))
        raise ValueError(f"{both}: scored under different RFB configurations (differing keys {keys})")
    threshold = float((ca or {}).get("risk_threshold", 1.0))
    counts = []
    for result, label in ((a, la), (b, lb)):
        if "per_clip" not in result:
            raise ValueError(f"{label}: holds no per_clip counts (written before intervals existed); rerun adr1 rfb")
        counts.append(clip_counts(result["per_clip"], threshold, f"{label}: per_clip"))
    ka, kb = counts
    index_b = {cid: n for n, cid in enumerate(kb.ids)}
    common = [(n, index_b[cid]) for n, cid in enumerate(ka.ids) if cid in index_b]
    if not common:
        raise ValueError(f"{both}: no clip in common, so there is nothing to pair")
    rows_a = np.array([n for n, _ in common])
    rows_b = np.array([m for _, m in common])
    for n, m in common:
        if ka.logs[n] != kb.logs[m] or ka.types[n] != kb.types[m]:
            raise ValueError(
                f"{both}: clip {ka.ids[n]!r} has log/failure type {ka.logs[n]}/{ka.types[n]} in one and "
                f"{kb.logs[m]}/{kb.types[m]} in the other"
            )
    types = ka.types[rows_a]
    groups: dict[str, dict[str, Any]] = {}
    for group in GROUPS:
        member = group_rows(types, group)
        entry: dict[str, Any] = {"clips": int(member.sum()), "logs": 0}
        if member.any():
            names = sorted({ka.logs[i] for i in rows_a[member]})
            entry["logs"] = len(names)
            mask_a = np.zeros(len(ka.ids), bool)
            mask_a[rows_a[member]] = True
            mask_b = np.zeros(len(kb.ids), bool)
            mask_b[rows_b[member]] = True
            for metric in HEADLINE_METRICS:
                sa = metric_statistic(ka, metric, mask_a, names)
                sb = metric_statistic(kb, metric, mask_b, names)
                entry[metric] = _interval(_difference(sa, sb), len(names))
        else:
            entry.update(dict.fromkeys(HEADLINE_METRICS))
        groups[group] = entry
    return {
        "a": la,
        "b": lb,
        "frame": a.get("frame"),
        "clips": len(common),
        "logs": len({ka.logs[n] for n in rows_a}),
        "difference": "a - b, percentage points",
        "groups": groups,
    }
