"""The acceptance checks of a run, each with the numbers it compares: stated once, rendered by every report.

A check is a JSON-ready dict: ``check`` (what is claimed), ``value`` (the measured ratio or
difference; ``None`` where it is undefined), ``met`` (bool) and, for the planner checks,
``interval`` (the 95 % log-bootstrap interval of the paired PDMS difference, ×100, or ``None``
with too few logs) and ``collisions`` (the IL planner's and the refined planner's collision
rates, percent). The RFB checks take ``rfb.json`` contents (percent), the planner checks paired
comparisons from :func:`adr1.planning.pdm_summary.compare_pdm`.
"""

from __future__ import annotations

from collections.abc import Collection, Mapping, Sequence
from typing import Any

from adr1.table import Column

RFB_RATIO_BARS: tuple[tuple[str, float], ...] = (("f_iou", 2.0), ("daf", 1.5))
"""The IWM's f-IoU and DAF must reach these multiples of the optimistic baseline's."""
RISK_RECALL_AT_LEAST, FALSE_ALARM_AT_MOST = 80.0, 10.0
"""The risk-detection bar (percent): recall at least this at false alarms at most that."""
CHECK_COLUMNS: tuple[Column, ...] = (
    Column("value", "value", digits=2),
    Column("interval", "interval", shown="interval"),
    Column("met", "met"),
)
"""The columns of a table of checks, one row per check (its ``check`` text as the row label)."""
_NAMES = {"f_iou": "f-IoU", "daf": "DAF"}


def rfb_checks(optimistic: Mapping[str, Any], iwm: Mapping[str, Any]) -> list[dict[str, Any]]:
    """The IWM against the optimistic baseline on the RFB headline: f-IoU ≥ 2×, DAF ≥ 1.5×, G-IoU not below."""
    out = []
    for key, bar in RFB_RATIO_BARS:
        ratio = iwm[key] / optimistic[key] if iwm[key] is not None and optimistic[key] else None
        out.append({"check": f"IWM {_NAMES[key]} >= {bar:g}x optimistic", "value": ratio, "met": bool(ratio is not None and ratio >= bar)})
    g = None if iwm["g_iou"] is None or optimistic["g_iou"] is None else iwm["g_iou"] - optimistic["g_iou"]
    out.append({"check": "IWM G-IoU not below optimistic", "value": g, "met": g is not None and g >= 0})
    return out


def risk_check(iwm: Mapping[str, Any]) -> dict[str, Any]:
    """Risk recall ≥ 80 % at ≤ 10 % false alarms; ``value`` is the recall (percent)."""
    recall, false_alarm = iwm["risk"]["recall"], iwm["risk"]["false_alarm"]
    return {
        "check": f"IWM risk recall >= {RISK_RECALL_AT_LEAST:g} % at <= {FALSE_ALARM_AT_MOST:g} % false alarms "
        f"(false alarms {'n/a' if false_alarm is None else f'{false_alarm:.1f}'} %)",
        "value": recall,
        "met": recall is not None and false_alarm is not None and recall >= RISK_RECALL_AT_LEAST and false_alarm <= FALSE_ALARM_AT_MOST,
    }


def planner_checks(
    comparisons: Sequence[Mapping[str, Any]],
    pdm: Mapping[str, Mapping[str, Any]],
    il_planners: Collection[str],
    null_controls: Collection[str] = (),
) -> list[dict[str, Any]]:
    """One check per paired comparison A − B: met when the paired PDMS interval lies above 0.

    Against an IL planner (``B`` in ``il_planners``) the refined planner must also collide less
    often (``pdm`` holds both evaluations' ``collision_rate``). A null control (``A`` in
    ``null_controls``: the run with shuffled advantages) is checked the other way: met when it
    does *not* beat its IL start, its paired interval reaching 0 or below.
    """
    out = []
    for comparison in comparisons:
        a, b, d = comparison["a"], comparison["b"], comparison["difference"]["pdms"]
        bounded = d["low"] is not None
        check = {
            "value": 100 * d["value"],
            "interval": [100 * d["low"], 100 * d["high"]] if bounded else None,
            "met": bounded and d["low"] > 0,
        }
        if b in il_planners and a in null_controls:
            check.update(
                check=f"null control {a} does not beat its IL start {b} (paired PDMS interval not above 0)",
                met=bounded and not d["low"] > 0,
            )
        elif b in il_planners:
            fewer = pdm[a]["collision_rate"] < pdm[b]["collision_rate"]
            check.update(
                check=f"{a} beats its IL start {b} (paired PDMS interval above 0) with fewer collisions",
                collisions=[pdm[b]["collision_rate"], pdm[a]["collision_rate"]],
                met=check["met"] and fewer,
            )
        else:
            check["check"] = f"{a} beats {b} (paired PDMS interval above 0)"
        out.append(check)
    return out
