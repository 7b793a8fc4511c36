"""Reading two result files, pairing them with the comparison of their kind, and a table of the result."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from adr1.benchmark import HEADLINE_METRICS, compare_rfb
from adr1.benchmark.result import RFBResult
from adr1.io.fields import ResultFileError
from adr1.io.json_file import read_json_object
from adr1.planning.evaluation_result import PDMEvaluation
from adr1.planning.pdm_summary import compare_pdm
from adr1.stats import DEFAULT_CONFIDENCE


def result_kind(result: dict[str, Any], where: str) -> str:
    """``pdm`` for an ``adr1 evaluate`` result, ``rfb`` for an ``adr1 rfb`` result."""
    if "planner" in result and "per_scenario" in result:
        return "pdm"
    if "model" in result and "g_iou" in result:
        return "rfb"
    raise ValueError(f"{where}: neither a pdm.json (planner, per_scenario) nor an rfb.json (model, g_iou)")


def compare_files(a: str | os.PathLike[str], b: str | os.PathLike[str]) -> dict[str, Any]:
    """The paired comparison A − B of two result files of the same kind (see :mod:`adr1.compare`)."""
    results = [read_json_object(Path(p), ResultFileError, "no such result file") for p in (a, b)]
    kinds = [result_kind(r, str(p)) for r, p in zip(results, (a, b))]
    if kinds[0] != kinds[1]:
        raise ValueError(f"{a} is a {kinds[0]} result and {b} a {kinds[1]} result; compare files of one kind")
    if kinds[0] == "pdm":
        pa, pb = (PDMEvaluation.from_dict(r, str(p)).to_dict() for r, p in zip(results, (a, b)))
        return compare_pdm(pa, pb, str(a), str(b))
    ra, rb = (RFBResult.from_dict(r, str(p)).to_dict() for r, p in zip(results, (a, b)))
    return _rfb_comparison(ra, rb, str(a), str(b))


def _rfb_comparison(a: dict[str, Any], b: dict[str, Any], a_name: str, b_name: str) -> dict[str, Any]:
    """:func:`adr1.benchmark.compare_rfb` in the layout of a PDM comparison: ``difference`` keyed ``group.metric``."""
    c = compare_rfb(a, b, (a_name, b_name))
    difference = {
        f"{group}.{metric}": entry[metric] for group, entry in c["groups"].items() if entry["clips"] for metric in HEADLINE_METRICS
    }
    return {
        "kind": "rfb",
        "a": a_name,
        "b": b_name,
        "models": [a.get("model"), b.get("model")],
        "frame": c["frame"],
        "clips": c["clips"],
        "logs": c["logs"],
        "only_in_a": len(a["per_clip"]) - c["clips"],
        "only_in_b": len(b["per_clip"]) - c["clips"],
        "confidence": DEFAULT_CONFIDENCE,
        "difference": difference,
        "groups": c["groups"],
    }


def verdict(difference: dict[str, Any], higher_is_better: bool = True) -> str:
    """``A better``, ``B better`` or ``noise`` for one difference interval (``low``/``high`` of A − B).

    Without bounds (a single log) there is no verdict: ``too few logs``.
    """
    if difference["low"] is None or difference["high"] is None:
        return "too few logs"
    low, high = float(difference["low"]), float(difference["high"])
    if low > 0.0:
        return "A better" if higher_is_better else "B better"
    if high < 0.0:
        return "B better" if higher_is_better else "A better"
    return "noise"


LOWER_IS_BETTER = frozenset({"collision", "safe.risk_flagged"})
"""Scores where a smaller value is the better one (a safe clip flagged as risky is a false alarm)."""


def format_comparison(comparison: dict[str, Any]) -> str:
    """A table: each score's paired difference A − B (×100, percentage points), its interval and the verdict."""
    scale = 100.0 if comparison["kind"] == "pdm" else 1.0
    unit = "×100" if comparison["kind"] == "pdm" else "percentage points"
    items = "scenarios" if comparison["kind"] == "pdm" else "clips"
    frame = (
        f" ({comparison['frame']}-centred frames)"
        if comparison.get("frame") == "ego"
        else (f" ({comparison['frame']} frame)" if comparison.get("frame") else "")
    )
    lines = [
        f"A = {comparison['a']}",
        f"B = {comparison['b']}",
        f"{comparison[items]} common {items}{frame} from {comparison['logs']} logs "
        f"(only in A: {comparison['only_in_a']}, only in B: {comparison['only_in_b']}); "
        f"A − B in {unit}, {100 * comparison['confidence']:.0f} % interval resampled by log",
        "",
    ]
    head = f"{'score':<22s}{'A − B':>9s}{'interval':>20s}  verdict"
    lines += [head, "-" * len(head)]
    for name, d in comparison["difference"].items():
        if d is None:
            lines.append(f"{name:<22s}{'n/a':>9s}")
            continue
        ci = "n/a" if d["low"] is None else f"[{scale * d['low']:+.2f}, {scale * d['high']:+.2f}]"
        lines.append(f"{name:<22s}{scale * d['value']:+9.2f}{ci:>20s}  {verdict(d, name not in LOWER_IS_BETTER)}")
    return "\n".join(lines)
