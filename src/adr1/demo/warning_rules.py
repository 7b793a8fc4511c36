"""What the demo's report warns about: learned rows that do worse than a trivial reference, and critics that do not discriminate.

:func:`result_warnings` reads a ``results.json`` dict (:mod:`adr1.demo.results`) and returns one
warning per finding, each a dict ``rule``, ``row`` and ``message`` (one line of plain text with the
numbers). The rules:

- ``below-reference``: a learned RFB row (a world model) below copy-last or warp-last on a headline
  metric; a learned PDM row (an IL or refined planner) below constant velocity, a refined planner below
  its IL start or below the null control of its budget. Compared on the point values; where the two
  rows have a paired comparison its interval is quoted, and called noise when it holds 0.
- ``false-alarms``: a learned world model flagging at least :data:`FALSE_ALARM_LIMIT` of the safe
  clips as risky (RFB), or a refinement's critic calling at least that share of the collision-free
  (on-road) candidates colliding (off-road).
- ``degenerate-critic``: a refinement whose critic's collision share (candidates with a collision
  term) is at least :data:`DEGENERATE_SHARE` at every GRPO step, or at most ``1 - DEGENERATE_SHARE`` at every
  step while PDM saw candidates collide and the critic's collision recall is below one half.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from adr1.benchmark.result import RFB_HEADLINE
from adr1.demo.config import NULL_VARIANTS, REFINE_CRITICS
from adr1.demo.folder import BASELINE_PLANNERS

TRIVIAL_RFB = ("copy-last", "warp-last")
"""Trivial RFB references: the last history frame copied, or warped by the ego's motion."""
RFB_REFERENCES = (*TRIVIAL_RFB, "constant-velocity", "oracle")
"""RFB rows that are not learned world models."""
TRIVIAL_PLANNER = "constant-velocity"
"""The trivial PDM reference every learned planner must beat."""
FALSE_ALARM_LIMIT = 0.5
"""Share of safe clips flagged (RFB) or of harmless candidates penalised (GRPO) from which a warning is given."""
DEGENERATE_SHARE = 0.99
"""A critic whose collision share stays at or above this (or at or below ``1 -`` this) at every step is degenerate."""
_NAMES = {key: header for header, key in RFB_HEADLINE}


def _warning(rule: str, row: str, message: str) -> dict[str, str]:
    return {"rule": rule, "row": row, "message": message}


def _interval(low: float | None, high: float | None, value: float, scale: float) -> str:
    if low is None or high is None:
        return f"paired difference {scale * value:+.1f} (no interval)"
    noise = ": within noise, the interval holds 0" if low <= 0 <= high else ""
    return f"paired difference {scale * value:+.1f} [{scale * low:+.1f}, {scale * high:+.1f}]{noise}"


def rfb_warnings(results: Mapping[str, Any]) -> list[dict[str, str]]:
    """``below-reference`` and ``false-alarms`` findings of the RFB rows (``results['rfb']``, percent)."""
    rfb = results["rfb"]
    paired = {(c["a"], c["b"]): c["groups"]["failure"] for c in results.get("rfb_comparisons", [])}
    out = []
    for model in (m for m in rfb if m not in RFB_REFERENCES):
        row = rfb[model]
        for reference in (r for r in TRIVIAL_RFB if r in rfb):
            below = [k for k in _NAMES if row.get(k) is not None and rfb[reference].get(k) is not None and row[k] < rfb[reference][k]]
            if not below:
                continue
            parts = []
            for key in below:
                text = f"{_NAMES[key]} {row[key]:.1f} < {rfb[reference][key]:.1f}"
                d = (paired.get((model, reference)) or {}).get(key)
                if d is not None:
                    text += f" ({_interval(d['low'], d['high'], d['value'], 1.0)})"
                parts.append(text)
            out.append(
                _warning("below-reference", model, f"RFB: {model} does worse than {reference}, a trivial reference: " + "; ".join(parts))
            )
        false_alarm = (row.get("risk") or {}).get("false_alarm")
        if false_alarm is not None and false_alarm >= 100 * FALSE_ALARM_LIMIT:
            out.append(
                _warning(
                    "false-alarms",
                    model,
                    f"RFB: {model} flags {false_alarm:.0f} % of the safe clips as risky (≥ {100 * FALSE_ALARM_LIMIT:.0f} % false alarms): "
                    "its risk signal does not tell safe from unsafe",
                )
            )
    return out


def _null_control(variant: str) -> str:
    return "null-short" if REFINE_CRITICS.get(variant, {}).get("budget") == "short" else "null"


def pdm_warnings(results: Mapping[str, Any]) -> list[dict[str, str]]:
    """``below-reference`` findings of the learned PDM rows (``results['pdm']``, PDMS in [0, 1], shown ×100)."""
    pdm = results["pdm"]
    paired = {(c["a"], c["b"]): c["difference"]["pdms"] for c in results.get("pdm_comparisons", [])}
    out = []
    for name in (n for n in pdm if n not in BASELINE_PLANNERS):
        references = [(TRIVIAL_PLANNER, "a trivial reference")]
        planner, _, variant = name.partition("+")
        if variant and variant not in NULL_VARIANTS:
            references += [(planner, "its IL start"), (f"{planner}+{_null_control(variant)}", "its null control")]
        for reference, what in references:
            if reference not in pdm or pdm[name]["pdms"] is None or pdm[reference]["pdms"] is None:
                continue
            if pdm[name]["pdms"] < pdm[reference]["pdms"]:
                text = (
                    f"PDMS: {name} scores {100 * pdm[name]['pdms']:.1f}, below {reference} ({what}) at {100 * pdm[reference]['pdms']:.1f}"
                )
                d = paired.get((name, reference))
                if d is not None:
                    text += f"; {_interval(d['low'], d['high'], d['value'], 100.0)}"
                out.append(_warning("below-reference", name, text))
    return out


def critic_warnings(results: Mapping[str, Any]) -> list[dict[str, str]]:
    """``false-alarms`` and ``degenerate-critic`` findings of the GRPO runs (``results['refinements']``)."""
    out = []
    for name, run in results.get("refinements", {}).items():
        alignment = run.get("alignment") or {}
        for key, harmless, what in (
            ("collision_false_alarms", "collision-free", "colliding"),
            ("offroad_false_alarms", "on-road", "off-road"),
        ):
            share = alignment.get(key)
            if share is not None and share >= FALSE_ALARM_LIMIT:
                out.append(
                    _warning(
                        "false-alarms",
                        name,
                        f"GRPO {name}: its critic calls {100 * share:.0f} % of the {harmless} candidates {what} "
                        f"(≥ {100 * FALSE_ALARM_LIMIT:.0f} % false alarms)",
                    )
                )
        share = run.get("collision_share")
        if not share or share.get("min") is None:
            continue
        steps = f"{run.get('steps')} step{'' if run.get('steps') == 1 else 's'}"
        if share["min"] >= DEGENERATE_SHARE:
            verdict = f"at least {DEGENERATE_SHARE:.2f} at every one of its {steps}: it calls (nearly) every candidate a collision"
        elif share["max"] <= 1 - DEGENERATE_SHARE and (alignment.get("collision_recall") or 0.0) < 0.5 and alignment.get("collisions"):
            # Only when the candidates did collide (PDM's judgement): a right critic on a collision-free set says 0 too.
            verdict = (
                f"at most {1 - DEGENERATE_SHARE:.2f} at every one of its {steps} while {alignment['collisions']} of its candidates"
                " collided: it calls (nearly) no candidate a collision"
            )
        else:
            continue
        out.append(
            _warning(
                "degenerate-critic", name, f"GRPO {name}: degenerate critic, the share of candidates with a collision penalty is {verdict}"
            )
        )
    return out


def result_warnings(results: Mapping[str, Any]) -> list[dict[str, str]]:
    """Every finding of the rules in the module docstring, RFB first, then PDM, then the critics."""
    return rfb_warnings(results) + pdm_warnings(results) + critic_warnings(results)
