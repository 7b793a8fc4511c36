"""Hand-made ``pdm.json`` and ``rfb.json`` contents: every field the typed results require, numbers chosen by the test."""

from __future__ import annotations

from typing import Any

from adr1.benchmark.intervals import headline_intervals
from adr1.data.clip import FAILURE_TYPES
from adr1.planning.comfort import COMFORT_CHECKS
from adr1.planning.pdm_summary import summarise


def pdm_row(pdms: float, log: str, collision: bool = False) -> dict[str, Any]:
    """A per-scenario row whose sub-scores are 1 but EP = PDMS = ``pdms``."""
    return {
        "nc": 1.0,
        "dac": 1.0,
        "ttc": 1.0,
        "comfort": 1.0,
        "ep": pdms,
        "pdms": pdms,
        "collision": collision,
        "comfort_checks": dict.fromkeys(COMFORT_CHECKS, True),
        "log": log,
    }


def pdm_result(planner: str, rows: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """A ``pdm.json`` of ``rows`` (keyed by scenario id), summarised by :func:`summarise`; an uncurated test split."""
    return {
        "planner": planner,
        "planner_class": "test",
        "dataset": "/nowhere",
        "split": "test",
        "requested_split": "test",
        "curated": False,
        "curation": {"curated": False, "note": "hand-made"},
        "scenarios": len(rows),
        **summarise(list(rows.values())),
        "config": {"scorer": {"tracker": "lqr"}},
        "per_scenario": rows,
    }


def rfb_clip(
    clip_id: str, log: str, failure_type: str, f_iou_hits: int, f_iou_union: int = 10, safety_penalty: float | None = 0.0
) -> dict[str, Any]:
    """A ``per_clip`` record whose counts are zero but f-IoU's ``f_iou_hits`` / ``f_iou_union``."""
    return {
        "id": clip_id,
        "log": log,
        "failure_type": failure_type,
        "g_iou": {"intersection": [0] * 17, "union": [0] * 17},
        "f_iou": {"intersection": f_iou_hits, "union": f_iou_union},
        "daf": {"iou_sum": 0.0, "instances": 0},
        "surface": {"intersection": [0] * 4, "union": [0] * 4},
        "safety_penalty": safety_penalty,
    }


def rfb_result(
    model: str, per_clip: list[dict[str, Any]], frame: str = "ego", threshold: float = 1.0, **headline: float | None
) -> dict[str, Any]:
    """An ``rfb.json`` of ``per_clip`` with its real intervals; headline metrics ``None`` unless given in ``headline``."""
    row = {"g_iou": None, "f_iou": None, "daf": None, "surface": None, "risk_flagged": None}
    counts = {kind: sum(c["failure_type"] == kind for c in per_clip) for kind in FAILURE_TYPES}
    return {
        "model": model,
        "model_frame": frame,
        "dataset": {"path": "/nowhere", "name": "hand-made", "split": None},
        "units": "percent",
        "frame": frame,
        "headline": "failure clips",
        "g_iou": headline.get("g_iou"),
        "g_iou_per_class": {},
        "f_iou": headline.get("f_iou"),
        "daf": headline.get("daf"),
        "daf_instances": 0,
        "surface": headline.get("surface"),
        "surface_per_class": {},
        "forecast": {"miou": {"1s": None}, "iou": {"1s": None}},
        "safe": {**row, "count": counts["none"], "daf_instances": 0},
        "risk": {"recall": None, "false_alarm": None, "auroc": None, "threshold": threshold},
        "per_failure_type": {kind: {**row, "count": n, "daf_instances": 0} for kind, n in counts.items()},
        "intervals": headline_intervals(per_clip, threshold),
        "clips": len(per_clip),
        "failure_clips": len(per_clip) - counts["none"],
        "safe_clips": counts["none"],
        "logs": len({c["log"] for c in per_clip}),
        "clips_leaving_grid": 0,
        "per_clip": per_clip,
        "config": {"frame": frame, "risk_threshold": threshold},
    }
