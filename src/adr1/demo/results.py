"""The demo's last stage: ``results.json``, the pictures, and the HTML report ``index.html``.

``results.json`` holds ``seed``, ``config``, ``stages`` (seconds per stage), ``rfb`` (every
``rfb.json``, keyed by world model) and ``pdm`` (every ``pdm.json`` without its per-scenario
rows, keyed by planner; refined planners are ``<planner>+<variant>``), and ``bars``: the issue's
checks, each with the numbers it compares.
"""

from __future__ import annotations

import json
from datetime import datetime
from pathlib import Path
from typing import Any

from adr1.benchmark.report import CHART_FILE
from adr1.data.npz import atomic_write_bytes
from adr1.demo.pipeline import RFB_MODELS, Demo
from adr1.viz.report import Figure, Section, Table, rows_from_results, write_html_report

RFB_COLUMNS = [("G-IoU", "g_iou"), ("f-IoU", "f_iou"), ("DAF", "daf"), ("risk recall", "risk.recall"),
               ("false alarm", "risk.false_alarm"), ("AUROC", "risk.auroc"), ("mIoU 1 s", "forecast.miou.1s"),
               ("mIoU 3 s", "forecast.miou.3s"), ("IoU 1 s", "forecast.iou.1s"), ("IoU 3 s", "forecast.iou.3s")]
PDM_COLUMNS = [("NC", "nc"), ("DAC", "dac"), ("TTC", "ttc"), ("C", "comfort"), ("EP", "ep"), ("PDMS", "pdms")]


def collect(demo: Demo) -> dict[str, Any]:
    """The contents of ``results.json`` (see the module docstring)."""
    state = json.loads((demo.out / "demo.json").read_text())
    rfb = {name: json.loads((demo.rfb(name) / "rfb.json").read_text()) for name in RFB_MODELS}
    pdm = {}
    for name in demo.evaluated_planners():
        result = json.loads((demo.pdm(name) / "pdm.json").read_text())
        result.pop("per_scenario")
        pdm[name] = result
    return {"seed": demo.seed, "config": demo.config.to_dict(), "stages": state["stages"], "rfb": rfb, "pdm": pdm,
            "bars": bars(rfb, pdm, demo)}


def bars(rfb: dict[str, Any], pdm: dict[str, Any], demo: Demo) -> list[dict[str, Any]]:
    """The issues' bars: the IWM against the optimistic model on the RFB, and refined planners against their IL planner."""
    out = []
    opt, iwm = rfb["optimistic"], rfb["iwm"]
    ratio = {k: (iwm[k] / opt[k] if opt[k] else None) for k in ("f_iou", "daf")}
    out.append({"check": "IWM f-IoU >= 2x optimistic", "value": ratio["f_iou"], "met": bool(ratio["f_iou"] and ratio["f_iou"] >= 2)})
    out.append({"check": "IWM DAF >= 1.5x optimistic", "value": ratio["daf"], "met": bool(ratio["daf"] and ratio["daf"] >= 1.5)})
    out.append({"check": "IWM G-IoU not below optimistic", "value": iwm["g_iou"] - opt["g_iou"], "met": iwm["g_iou"] >= opt["g_iou"]})
    for planner, variant in demo.config.refinements:
        il, refined = pdm[planner], pdm[f"{planner}+{variant}"]
        gain = 100 * (refined["pdms"] - il["pdms"])
        fewer = refined["collision_rate"] < il["collision_rate"]
        out.append({"check": f"{planner}+{variant}: PDMS +1 over IL and fewer collisions", "value": gain,
                    "collisions": [il["collision_rate"], refined["collision_rate"]], "met": gain >= 1 and fewer})
    for planner in demo.config.planners:
        names = {v: f"{planner}+{v}" for p, v in demo.config.refinements if p == planner}
        if {"iwm", "optimistic"} <= set(names):
            gain = 100 * (pdm[names["iwm"]]["pdms"] - pdm[names["optimistic"]]["pdms"])
            out.append({"check": f"{planner}: IWM critic beats the optimistic critic", "value": gain, "met": gain > 0})
        if {"iwm", "oracle"} <= set(names):
            gap = 100 * (pdm[names["oracle"]]["pdms"] - pdm[names["iwm"]]["pdms"])
            out.append({"check": f"{planner}: the oracle critic bounds the IWM from above", "value": gap, "met": gap >= 0})
    return out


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
            scenario = store.load(sid)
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
    rfb_table = Table(["world model", *(c for c, _ in RFB_COLUMNS)], rows_from_results(results["rfb"], RFB_COLUMNS),
                      caption="Risk Foreseeing Benchmark on held-out logs (percent)",
                      highlight={"f-IoU": "higher", "DAF": "higher", "G-IoU": "higher"})
    pdm_rows = rows_from_results(results["pdm"], PDM_COLUMNS, scale=100.0)
    for row, name in zip(pdm_rows, results["pdm"]):
        row.append(results["pdm"][name]["collision_rate"])
    pdm_table = Table(["planner", *(c for c, _ in PDM_COLUMNS), "collision %"], pdm_rows, digits=1,
                      caption="PDM score (×100) on the held-out test scenarios, against the true future",
                      highlight={"PDMS": "higher", "collision %": "lower"})
    bar_table = Table(["check", "value", "met"], [[b["check"], b["value"], b["met"]] for b in results["bars"]],
                      caption="The issues' bars (ratios for the RFB, PDMS points for the planners)")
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
                tables=[rfb_table],
                figures=[Figure(p, f"imagined vs true future: {p.stem}") for p in imagined]
                + [Figure(demo.rfb(n) / CHART_FILE, f"RFB per failure type: {n}") for n in RFB_MODELS] + curves),
        Section("Planning", "IL planners, and the same planners refined by GRPO with each critic, scored against the true "
                "future.", tables=[pdm_table, bar_table],
                figures=failure_case_pictures(demo, results) + refine_curves),
    ]
    elapsed = sum(results["stages"].values())
    return write_html_report(demo.out / "index.html", "adr1 demo: AD-R1 on the procedural world", sections,
                             meta={"seed": str(demo.seed), "output": str(demo.out), "results": "results.json",
                                   "written": datetime.now().isoformat(timespec="seconds"),
                                   "stages before this page": f"{elapsed / 60:.1f} min",
                                   "command": f"adr1 demo --seed {demo.seed} --out {demo.out}"})
