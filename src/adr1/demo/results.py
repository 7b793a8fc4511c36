"""The demo's last stage: ``results.json``, the pictures, and the HTML report ``index.html``.

``results.json`` holds ``seed``, ``config``, ``stages`` (seconds per stage), ``rfb`` (every
``rfb.json`` without its per-clip counts, keyed by world model; ego-centred, headline on failure
clips), ``pdm`` (every ``pdm.json`` without its per-scenario rows, keyed by planner; refined
planners are ``<planner>+<variant>``; the curated test split), ``pdm_uncurated`` (the baselines on
every test window), ``rfb_comparisons`` (paired RFB differences on the same
clips, :data:`RFB_PAIRS`), ``pdm_comparisons`` (paired differences on the same test scenarios:
each refined planner against its IL start, the critics against each other), all with intervals
resampled by log, and ``bars``: the checks the report states, each with the numbers it compares.
"""

from __future__ import annotations

import json
from datetime import datetime
from pathlib import Path
from typing import Any

from adr1.benchmark import compare_rfb
from adr1.benchmark.report import CHART_FILE
from adr1.io.atomic import atomic_write_bytes
from adr1.demo.pipeline import RFB_MODELS, UNCURATED_ROWS, Demo
from adr1.planning.pdm_summary import compare_pdm
from adr1.viz.report import Figure, Section, Table, rows_from_results, write_html_report

RFB_HEADLINE = [("G-IoU", "g_iou"), ("f-IoU", "f_iou"), ("DAF", "daf"), ("surface", "surface")]
"""The RFB's headline metrics on failure clips, each shown with its interval."""
RFB_COLUMNS = [("risk recall", "risk.recall"), ("false alarm", "risk.false_alarm"), ("AUROC", "risk.auroc"),
               ("mIoU 1 s", "forecast.miou.1s"), ("mIoU 3 s", "forecast.miou.3s"), ("IoU 1 s", "forecast.iou.1s"),
               ("IoU 3 s", "forecast.iou.3s")]
RFB_PAIRS = (("iwm", "optimistic"), ("iwm", "copy-last"), ("iwm", "warp-last"), ("optimistic", "copy-last"),
             ("warp-last", "copy-last"))
"""``(A, B)`` rows of the paired RFB table."""
PDM_COLUMNS = [("NC", "nc"), ("DAC", "dac"), ("TTC", "ttc"), ("C", "comfort"), ("EP", "ep"), ("PDMS", "pdms")]


def collect(demo: Demo) -> dict[str, Any]:
    """The contents of ``results.json`` (see the module docstring)."""
    state = json.loads((demo.out / "demo.json").read_text())
    full_rfb = {name: json.loads((demo.rfb(name) / "rfb.json").read_text()) for name in RFB_MODELS}
    rfb = {name: {k: v for k, v in result.items() if k != "per_clip"} for name, result in full_rfb.items()}
    full = {name: json.loads((demo.pdm(name) / "pdm.json").read_text()) for name in demo.evaluated_planners()}
    pdm = {name: {k: v for k, v in result.items() if k != "per_scenario"} for name, result in full.items()}
    uncurated = {name: json.loads((demo.pdm_uncurated(name) / "pdm.json").read_text()) for name in UNCURATED_ROWS}
    comparisons = [compare_pdm(full[a], full[b], a, b) for a, b in planner_pairs(demo)]
    return {"seed": demo.seed, "config": demo.config.to_dict(), "stages": state["stages"], "rfb": rfb, "pdm": pdm,
            "rfb_comparisons": [compare_rfb(full_rfb[a], full_rfb[b], (a, b)) for a, b in RFB_PAIRS],
            "pdm_uncurated": {name: {k: v for k, v in r.items() if k != "per_scenario"} for name, r in uncurated.items()},
            "pdm_comparisons": comparisons, "bars": bars(rfb, pdm, comparisons, demo)}


def planner_pairs(demo: Demo) -> list[tuple[str, str]]:
    """``(A, B)`` rows of the paired PDM table: each refined planner against its IL start, and the critics against each other."""
    pairs = [(f"{p}+{v}", p) for p, v in demo.config.refinements]
    for planner in demo.config.planners:
        variants = {v for p, v in demo.config.refinements if p == planner}
        pairs += [(f"{planner}+{a}", f"{planner}+{b}") for a, b in (("iwm", "optimistic"), ("oracle", "iwm"))
                  if {a, b} <= variants]
    return pairs


def bars(rfb: dict[str, Any], pdm: dict[str, Any], comparisons: list[dict[str, Any]], demo: Demo) -> list[dict[str, Any]]:
    """The checks the report states: the IWM against the optimistic model on the RFB, refined planners against their start.

    ``comparisons`` are the paired PDM comparisons of :func:`planner_pairs`: a planner check is met only
    when the paired PDMS difference's 95 % interval lies above 0 (and, against the IL planner, collisions fall).
    """
    out = []
    opt, iwm = rfb["optimistic"], rfb["iwm"]
    ratio = {k: (iwm[k] / opt[k] if iwm[k] is not None and opt[k] else None) for k in ("f_iou", "daf")}
    out.append({"check": "IWM f-IoU >= 2x optimistic", "value": ratio["f_iou"], "met": bool(ratio["f_iou"] and ratio["f_iou"] >= 2)})
    out.append({"check": "IWM DAF >= 1.5x optimistic", "value": ratio["daf"], "met": bool(ratio["daf"] and ratio["daf"] >= 1.5)})
    g = None if iwm["g_iou"] is None or opt["g_iou"] is None else iwm["g_iou"] - opt["g_iou"]
    out.append({"check": "IWM G-IoU not below optimistic", "value": g, "met": g is not None and g >= 0})
    for comparison in comparisons:
        a, b, d = comparison["a"], comparison["b"], comparison["difference"]["pdms"]
        bounded = d["low"] is not None
        check = {"value": 100 * d["value"], "interval": [100 * d["low"], 100 * d["high"]] if bounded else None,
                 "met": bounded and d["low"] > 0}
        if b in demo.config.planners:
            fewer = pdm[a]["collision_rate"] < pdm[b]["collision_rate"]
            check.update(check=f"{a} beats its IL start {b} (paired PDMS interval above 0) with fewer collisions",
                         collisions=[pdm[b]["collision_rate"], pdm[a]["collision_rate"]], met=check["met"] and fewer)
        else:
            check["check"] = f"{a} beats {b} (paired PDMS interval above 0)"
        out.append(check)
    return out


def curation_text(result: dict[str, Any]) -> str:
    """What the split of a ``pdm.json`` is: the curation's counts, or why it is not curated."""
    c = result["curation"]
    if not c["curated"]:
        return f"NOT curated ({c['note']}); intervals resampled by log"
    reasons = ", ".join(f"{k.replace('_', ' ')} {v}" for k, v in c["dropped_by_reason"].items())
    return (f"NAVSIM's rule kept {c['kept']} of {c['windows']} windows (dropped: {reasons}; "
            f"{c['dropped_for_both']} for both); intervals resampled by log")


def pdm_result_table(results: dict[str, Any], caption: str) -> Table:
    """One row per ``pdm.json`` (×100): sub-scores, PDMS with its interval, collisions, scenario and log counts."""
    rows = rows_from_results(results, PDM_COLUMNS, scale=100.0)
    for row, result in zip(rows, results.values()):
        row += [interval_text(result["intervals"]["pdms"], 100.0), result["collision_rate"], result["scenarios"], result["logs"]]
    return Table(["planner", *(c for c, _ in PDM_COLUMNS), "PDMS 95 % CI", "collision %", "scenarios", "logs"], rows,
                 digits=1, caption=caption, highlight={"PDMS": "higher", "collision %": "lower"})


def rfb_result_tables(results: dict[str, Any]) -> list[Table]:
    """The RFB headline (failure clips, with intervals), the safe originals apart, and the paired differences."""
    headline_rows, safe_rows = [], []
    for name, r in results["rfb"].items():
        ci = r["intervals"]["failure"]
        headline_rows.append([name, *(x for _, key in RFB_HEADLINE for x in (r[key], interval_text(ci[key])))])
        safe = r["safe"]
        safe_rows.append([name, safe["count"], *(safe[key] for _, key in RFB_HEADLINE), r["risk"]["false_alarm"]])
    headline_rows = [row + extra[1:] for row, extra in zip(headline_rows, rows_from_results(results["rfb"], RFB_COLUMNS))]
    frame = next(iter(results["rfb"].values()))["frame"]
    columns = [x for c, _ in RFB_HEADLINE for x in (c, f"{c} 95 % CI")]
    headline = Table(["world model", *columns, *(c for c, _ in RFB_COLUMNS)], headline_rows, digits=1,
                     caption=f"Risk Foreseeing Benchmark on the failure clips of held-out logs ({frame}-centred frames, "
                             "percent); intervals resampled by log; risk detection uses the safe originals too",
                     highlight={c: "higher" for c, _ in RFB_HEADLINE})
    safe = Table(["world model", "safe clips", *(c for c, _ in RFB_HEADLINE), "false alarm"], safe_rows, digits=1,
                 caption="The same models on the safe originals of the failure clips (reported apart from the headline)")
    paired = Table(["A", "B", "clips", *columns],
                   [[c["a"], c["b"], c["groups"]["failure"]["clips"],
                     *(x for _, key in RFB_HEADLINE for x in _difference_cells(c["groups"]["failure"][key]))]
                    for c in results["rfb_comparisons"]],
                   digits=1, caption="Paired differences A − B on the same failure clips (percentage points): an interval "
                                     "that holds 0 is noise")
    return [headline, safe, paired]


def _difference_cells(interval: dict[str, Any] | None) -> tuple[float | None, str]:
    return (None, "n/a") if interval is None else (interval["value"], interval_text(interval))


def interval_text(interval: dict[str, Any] | list[float] | None, scale: float = 1.0) -> str:
    """``[low, high]`` of an interval dict (``low``/``high``) or pair, times ``scale``; ``n/a`` without bounds."""
    if interval is None:
        return "n/a"
    low, high = (interval["low"], interval["high"]) if isinstance(interval, dict) else interval
    if low is None or high is None:
        return "n/a"
    return f"[{scale * low:.1f}, {scale * high:.1f}]"


def _figures(folder: Path, pattern: str, caption: str) -> list[Figure]:
    return [Figure(p, f"{caption}: {p.stem}") for p in sorted(folder.glob(pattern))]


def failure_case_pictures(demo: Demo, results: dict[str, Any], limit: int = 3) -> list[Figure]:
    """For test scenarios where an IL planner collides or leaves the road: its plan and each refined plan over the true future."""
    from adr1.data.store import DatasetStore
    from adr1.planning.interface import PlannerInput
    from adr1.planning.registry import planner_by_name
    from adr1.viz.plans import plan_comparison_png

    store = DatasetStore.open(demo.data)
    figures = []
    for planner in demo.config.planners:
        refined = [v for p, v in demo.config.refinements if p == planner]
        rows = json.loads((demo.pdm(planner) / "pdm.json").read_text())["per_scenario"]
        failing = [sid for sid, row in rows.items() if row["nc"] < 1 or row["dac"] < 1][:limit]
        planners = {planner: planner_by_name(str(demo.policy(planner))),
                    **{f"+{v}": planner_by_name(str(demo.refined(planner, v))) for v in refined}}
        for sid in failing:
            scenario = store.load_scenario(sid)
            inp = PlannerInput.from_scenario(scenario)
            plans = {label: p.plan(inp) for label, p in planners.items()}
            path = demo.pictures / "plans" / f"{planner}-{sid}.png"
            plan_comparison_png(scenario, plans, path, title=f"{planner} on {sid}")
            figures.append(Figure(path, f"{planner} (IL) and its refined versions on {sid}, over the true future"))
    return figures


def write_results(demo: Demo) -> Path:
    """Write ``results.json``, the pictures and ``index.html``; returns the report's path."""
    from adr1.benchmark.qualitative import imagination_figures
    from adr1.data.store import DatasetStore
    from adr1.world_model import load_world_model

    results = collect(demo)
    atomic_write_bytes(demo.out / "results.json", (json.dumps(results, indent=1, allow_nan=False) + "\n").encode())
    models = {name: load_world_model(str(demo.world_model(name))) for name in ("optimistic", "iwm")}
    imagined = imagination_figures(DatasetStore.open(demo.counterfactual / "rfb"), models, demo.pictures / "imagination")
    rfb_tables = rfb_result_tables(results)
    pdm_table = pdm_result_table(results["pdm"], "PDM score (×100) on the curated test split, against the true future; "
                                 + curation_text(next(iter(results["pdm"].values()))))
    uncurated_table = pdm_result_table(results["pdm_uncurated"], "The baselines on every test window (uncurated), to "
                                       "show what curation changes")
    paired_table = Table(["A", "B", "scenarios", "A − B PDMS", "95 % CI", "A − B collisions (pp)", "95 % CI "],
                         [[c["a"], c["b"], c["scenarios"], 100 * c["difference"]["pdms"]["value"],
                           interval_text(c["difference"]["pdms"], 100.0), 100 * c["difference"]["collision"]["value"],
                           interval_text(c["difference"]["collision"], 100.0)] for c in results["pdm_comparisons"]],
                         digits=1, caption="Paired differences on the same test scenarios (×100): an interval that holds 0 "
                                           "is noise, not a result")
    bar_table = Table(["check", "value", "interval", "met"],
                      [[b["check"], b["value"], interval_text(b.get("interval")), b["met"]] for b in results["bars"]],
                      caption="Checks (ratios for the RFB, paired PDMS points for the planners)")
    curves = [Figure(demo.tokenizer / "loss_curve.png", "tokenizer"),
              *(Figure(demo.world_model(n) / "loss_curve.png", f"world model {n}") for n in ("optimistic", "iwm"))]
    refine_curves = [Figure(demo.refined(p, v) / "refine_curves.png", f"GRPO {p} with {v}") for p, v in demo.config.refinements]
    c = demo.config
    sections = [
        Section("Pipeline", f"{c.logs} procedural logs (seed {demo.seed}), {c.train_clips} counterfactual training clips and "
                "an RFB pool from held-out logs; every stage's wall time below.",
                tables=[Table(["stage", "seconds"], [[k, v] for k, v in results["stages"].items()], digits=0)]),
        Section("Counterfactual failures", "Unsafe trajectories synthesised from safe logs (off-road, static, dynamic).",
                figures=_figures(demo.pictures / "counterfactual", "*.png", "gallery")
                + _figures(demo.pictures / "counterfactual", "*.gif", "future")),
        Section("World models", "The optimistic baseline is the same model trained on real data only, without TAG and the "
                "fidelity loss; the IWM adds counterfactual data (80:20), TAG and the fidelity loss.",
                tables=rfb_tables,
                figures=[Figure(p, f"imagined vs true future: {p.stem}") for p in imagined]
                + [Figure(demo.rfb(n) / CHART_FILE, f"RFB per failure type: {n}") for n in RFB_MODELS] + curves),
        Section("Planning", "IL planners, and the same planners refined by GRPO with each critic, scored against the true "
                "future.", tables=[pdm_table, paired_table, bar_table, uncurated_table],
                figures=failure_case_pictures(demo, results) + refine_curves),
    ]
    elapsed = sum(results["stages"].values())
    return write_html_report(demo.out / "index.html", "adr1 demo: AD-R1 on the procedural world", sections,
                             meta={"seed": str(demo.seed), "output": str(demo.out), "results": "results.json",
                                   "written": datetime.now().isoformat(timespec="seconds"),
                                   "stages before this page": f"{elapsed / 60:.1f} min",
                                   "command": f"adr1 demo --seed {demo.seed} --out {demo.out}"})
