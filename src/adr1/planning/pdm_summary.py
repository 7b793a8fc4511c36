"""Averages of per-scenario PDM rows with log-bootstrap intervals, and paired comparisons of two evaluations.

A row is what :meth:`adr1.planning.pdm.PDMResult.row` gives for one scenario, plus ``log`` (the
driving log the scenario was cut from: the independent unit of every interval). Means are over
scenarios, as in NAVSIM; intervals resample logs (:mod:`adr1.stats`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from adr1.planning.comfort import COMFORT_CHECKS
from adr1.planning.evaluation_result import SUMMARY_SCORES
from adr1.planning.pdm import SUB_SCORES
from adr1.stats import DEFAULT_CONFIDENCE, DEFAULT_RESAMPLES, mean_interval, paired_mean_difference


def _values(rows: list[dict[str, Any]], key: str) -> np.ndarray:
    return np.array([float(r[key]) for r in rows], dtype=np.float64)


def _logs(rows: list[dict[str, Any]], where: str) -> list[str]:
    missing = [i for i, r in enumerate(rows) if "log" not in r]
    if missing:
        raise ValueError(
            f"{where}: per-scenario row {missing[0]} has no 'log' field (written before intervals existed; re-run the evaluation)"
        )
    return [str(r["log"]) for r in rows]


def summarise(rows: list[dict[str, Any]], where: str = "evaluation", resamples: int = DEFAULT_RESAMPLES, seed: int = 0) -> dict[str, Any]:
    """Means of every sub-score over ``rows``, ``collision_rate`` (%), comfort check rates, and ``intervals``.

    ``intervals[k]`` is the 95 % log-bootstrap interval of the mean of ``k`` (``collision`` as a
    share in [0, 1]); ``logs`` counts the independent units.
    """
    if not rows:
        raise ValueError(f"{where}: no scenarios to summarise")
    logs = _logs(rows, where)
    intervals = {k: mean_interval(_values(rows, k), logs, resamples, seed=seed).to_dict() for k in SUMMARY_SCORES}
    out: dict[str, Any] = {k: intervals[k]["value"] for k in SUB_SCORES}
    out["collision_rate"] = 100.0 * intervals["collision"]["value"]
    out["comfort_checks"] = {c: float(np.mean([r["comfort_checks"][c] for r in rows])) for c in COMFORT_CHECKS}
    out["logs"] = len(set(logs))
    out["intervals"] = intervals
    return out


def compare_pdm(
    a: dict[str, Any], b: dict[str, Any], a_name: str = "A", b_name: str = "B", resamples: int = DEFAULT_RESAMPLES, seed: int = 0
) -> dict[str, Any]:
    """The paired difference A − B of every summary score over the scenarios both evaluations scored.

    ``a`` and ``b`` are ``pdm.json`` contents. Refused (``ValueError`` naming both) when they share no
    scenario, were scored with different scorer settings, or disagree on a scenario's log.
    """
    pair = f"{a_name} and {b_name}"
    for name, result in ((a_name, a), (b_name, b)):
        if not isinstance(result.get("per_scenario"), dict):
            raise ValueError(f"{name}: no 'per_scenario' rows; is it a pdm.json?")
    scorer_a, scorer_b = a.get("config", {}).get("scorer"), b.get("config", {}).get("scorer")
    if scorer_a != scorer_b:
        raise ValueError(f"{pair} were scored with different PDM scorer settings (config.scorer); compare like with like")
    common = sorted(set(a["per_scenario"]) & set(b["per_scenario"]))
    if not common:
        raise ValueError(f"{pair} have no scenario in common; a paired comparison needs the same scenarios")
    rows_a = [a["per_scenario"][i] for i in common]
    rows_b = [b["per_scenario"][i] for i in common]
    logs = _logs(rows_a, a_name)
    other = _logs(rows_b, b_name)
    clash = next((i for i, la, lb in zip(common, logs, other) if la != lb), None)
    if clash is not None:
        raise ValueError(f"{pair} disagree on the log of scenario {clash!r}: not the same dataset")
    diffs = {
        k: paired_mean_difference(_values(rows_a, k), _values(rows_b, k), logs, resamples, seed=seed).to_dict() for k in SUMMARY_SCORES
    }
    return {
        "kind": "pdm",
        "a": a_name,
        "b": b_name,
        "planners": [a.get("planner"), b.get("planner")],
        "scenarios": len(common),
        "logs": len(set(logs)),
        "only_in_a": len(a["per_scenario"]) - len(common),
        "only_in_b": len(b["per_scenario"]) - len(common),
        "confidence": DEFAULT_CONFIDENCE,
        "difference": diffs,
    }
