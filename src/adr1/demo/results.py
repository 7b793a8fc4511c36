"""The demo's last stage: ``results.json``, the pictures, and the HTML report ``index.html``.

``results.json`` holds ``seed``, ``config``, ``stages`` (seconds per stage), ``rfb`` (every
``rfb.json`` without its per-clip counts, keyed by world model; ego-centred, headline on failure
clips), ``pdm`` (every ``pdm.json`` without its per-scenario rows, keyed by planner; refined
planners are ``<planner>+<variant>``; the curated test split), ``pdm_uncurated`` (the baselines on
every test window), ``rfb_comparisons`` (paired RFB differences on the same
clips, :data:`RFB_PAIRS`), ``pdm_comparisons`` (paired differences on the same test scenarios:
each refined planner against its IL start, the critics against each other), all with intervals
resampled by log, ``refinements`` (each GRPO run's budget, what its log says about the PDM
score of its train plans, and its reward's alignment with PDMS, :func:`adr1.rl.metrics.run_summary`),
``bars``: the checks the report states, each with the numbers it compares
(:mod:`adr1.benchmark.checks`), ``warnings`` (what went wrong, :mod:`adr1.demo.warning_rules`; the report
shows them in a box at its top) and ``provenance`` (git commit, versions, device: :mod:`adr1.provenance`).
Each refinement also holds ``collision_share``: the least and largest share of candidates its critic gave a
collision penalty, over its steps. :func:`result_tables` makes every table of it, for this report and for
``docs/results.md``.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Iterable
from datetime import datetime
from pathlib import Path
from typing import Any

from adr1.benchmark import compare_rfb
from adr1.benchmark.checks import CHECK_COLUMNS, planner_checks, rfb_checks
from adr1.benchmark.qualitative import imagination_figures
from adr1.benchmark.report import CHART_FILE, PROBE_COLUMNS, PROBE_FILE
from adr1.benchmark.result import RFB_COLUMNS, RFB_DIFFERENCE_COLUMNS, RFB_HEADLINE, RFB_SAFE_COLUMNS, RFBResult
from adr1.data.clip import FAILURE_TYPES
from adr1.data.store import DatasetStore
from adr1.demo.config import NULL_VARIANTS
from adr1.demo.figures import grpo_comparison, tokenizer_reconstructions, world_model_curves
from adr1.demo.folder import PROBED_MODELS, RFB_MODELS, STATE_FILE, UNCURATED_ROWS, Demo, DemoError
from adr1.demo.warning_rules import result_warnings
from adr1.io.atomic import atomic_write_bytes
from adr1.io.json_file import read_json_object
from adr1.planning.evaluation_result import PDM_COLUMNS, PDM_DIFFERENCE_COLUMNS, PDMEvaluation
from adr1.planning.interface import PlannerInput
from adr1.planning.pdm_summary import compare_pdm
from adr1.planning.registry import planner_by_name
from adr1.provenance import provenance
from adr1.rl.metrics import REFINE_COLUMNS, run_summary
from adr1.rl.refine import REFINE_FILE
from adr1.table import Column, Table
from adr1.train.metrics import read_metrics
from adr1.viz.plans import plan_comparison_png
from adr1.viz.report import Figure, Section, write_html_report
from adr1.world_model import load_world_model

RFB_PAIRS = (("iwm", "optimistic"), ("iwm", "copy-last"), ("iwm", "warp-last"), ("optimistic", "copy-last"), ("warp-last", "copy-last"))
"""``(A, B)`` rows of the paired RFB table."""


def collect(demo: Demo) -> dict[str, Any]:
    """The contents of ``results.json`` (see the module docstring)."""
    state = read_json_object(demo.out / STATE_FILE, DemoError, f"{demo.out}: no {STATE_FILE}; run adr1 demo first")
    full_rfb = {name: RFBResult.from_json(demo.rfb(name) / "rfb.json").to_dict() for name in RFB_MODELS}
    full = {name: PDMEvaluation.from_json(demo.pdm(name) / "pdm.json").to_dict() for name in demo.evaluated_planners()}
    rfb = {name: {k: v for k, v in result.items() if k != "per_clip"} for name, result in full_rfb.items()}
    probes = {
        name: {k: v for k, v in read_json_object(demo.rfb(name) / PROBE_FILE, DemoError, "no probe").items() if k != "per_pair"}
        for name in PROBED_MODELS
        if (demo.rfb(name) / PROBE_FILE).is_file()
    }
    pdm = {name: {k: v for k, v in result.items() if k != "per_scenario"} for name, result in full.items()}
    uncurated = {
        name: PDMEvaluation.from_json(demo.pdm_uncurated(name) / "pdm.json", rows=False).to_dict(rows=False) for name in UNCURATED_ROWS
    }
    comparisons = [compare_pdm(full[a], full[b], a, b) for a, b in planner_pairs(demo)]
    refinements = {}
    for planner, variant in demo.config.refinements:
        folder = demo.refined(planner, variant)
        settings = read_json_object(folder / REFINE_FILE, DemoError, f"{folder}: no {REFINE_FILE}; the refine stage has not run")
        records = read_metrics(folder, sys.maxsize)
        config = settings["config"]
        shares = [float(r["collision_share"]) for r in records if r.get("collision_share") is not None]
        refinements[f"{planner}+{variant}"] = {
            "batch_size": config["batch_size"],
            "group": config["group"],
            **run_summary(records),
            "collision_share": {"min": min(shares, default=None), "max": max(shares, default=None)},
        }
    results = {
        "seed": demo.seed,
        "config": demo.config.to_dict(),
        "stages": state["stages"],
        "rfb": rfb,
        "probe": probes,
        "pdm": pdm,
        "rfb_comparisons": [compare_rfb(full_rfb[a], full_rfb[b], (a, b)) for a, b in RFB_PAIRS],
        "pdm_uncurated": uncurated,
        "pdm_comparisons": comparisons,
        "refinements": refinements,
        "bars": rfb_checks(rfb["optimistic"], rfb["iwm"])
        + planner_checks(comparisons, pdm, demo.config.planners, [f"{p}+{v}" for p, v in demo.config.refinements if v in NULL_VARIANTS]),
        "provenance": provenance(),
    }
    results["warnings"] = result_warnings(results)
    return results


CRITIC_PAIRS: tuple[tuple[str, str], ...] = (
    ("oracle", "null"),
    ("iwm", "optimistic"),
    ("oracle-short", "iwm"),
    ("iwm", "null-short"),
    ("oracle-short", "null-short"),
)
"""Refinement variants compared with each other for the same planner (A − B), when both were run."""


def planner_pairs(demo: Demo) -> list[tuple[str, str]]:
    """``(A, B)`` rows of the paired PDM table: each refined planner against its IL start, and the critics against each other."""
    pairs = [(f"{p}+{v}", p) for p, v in demo.config.refinements]
    for planner in demo.config.planners:
        variants = {v for p, v in demo.config.refinements if p == planner}
        pairs += [(f"{planner}+{a}", f"{planner}+{b}") for a, b in CRITIC_PAIRS if {a, b} <= variants]
    return pairs


def curation_text(result: dict[str, Any]) -> str:
    """What the split of a ``pdm.json`` is: the curation's counts, or why it is not curated."""
    c = result["curation"]
    if not c["curated"]:
        return f"NOT curated ({c['note']}); intervals resampled by log"
    reasons = ", ".join(f"{k.replace('_', ' ')} {v}" for k, v in c["dropped_by_reason"].items())
    return (
        f"NAVSIM's rule kept {c['kept']} of {c['windows']} windows (dropped: {reasons}; "
        f"{c['dropped_for_both']} for both); intervals resampled by log"
    )


def pdm_result_table(results: dict[str, Any], caption: str) -> Table:
    """One row per ``pdm.json`` (×100): sub-scores, PDMS with its interval, collisions, scenario and log counts."""
    return Table.of(results, PDM_COLUMNS, "planner", caption)


def _pairs(comparisons: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    return {f"{c['a']} − {c['b']}": c for c in comparisons}


FAILURE_KINDS = tuple(kind for kind in FAILURE_TYPES if kind != "none")
"""The failure types of the RFB's failure clips, in the order of its per-type table."""
RFB_TYPE_TABLE_COLUMNS: tuple[Column, ...] = tuple(
    Column(f"{kind} {header}", f"per_failure_type.{kind}.{key}", digits=1)
    for kind in FAILURE_KINDS
    for header, key in (*RFB_HEADLINE, ("flagged", "risk_flagged"))
)
"""The columns of the models × failure types table: each headline metric and the share flagged risky, per failure type."""


def _clip_counts(results: dict[str, Any]) -> str:
    types = next(iter(results["rfb"].values()))["per_failure_type"]
    return ", ".join(f"{kind} {types[kind]['count']}" for kind in FAILURE_KINDS if kind in types)


def result_tables(results: dict[str, Any]) -> dict[str, Table]:
    """Every table of ``results.json``, keyed ``rfb``, ``rfb_types``, ``rfb_safe``, ``rfb_paired``, ``pdm``, ``pdm_paired``,
    ``pdm_uncurated``, ``refinements`` and ``checks``: the report shows them as HTML, ``benchmarks/main_results.py`` as Markdown."""
    frame = next(iter(results["rfb"].values()))["frame"]
    return {
        "rfb": Table.of(
            results["rfb"],
            RFB_COLUMNS,
            "world model",
            f"Risk Foreseeing Benchmark on the failure clips of held-out logs ({frame}-centred frames, percent); "
            "intervals resampled by log; risk detection uses the safe originals too",
        ),
        "rfb_types": Table.of(
            results["rfb"],
            RFB_TYPE_TABLE_COLUMNS,
            "world model",
            f"The same models per failure type (percent; clips: {_clip_counts(results)}); flagged: the share of clips flagged risky",
        ),
        "rfb_safe": Table.of(
            results["rfb"],
            RFB_SAFE_COLUMNS,
            "world model",
            "The same models on the safe originals of the failure clips (reported apart from the headline)",
        ),
        "probe": Table.of(
            results.get("probe", {}),
            PROBE_COLUMNS,
            "world model",
            "Command probe on the failure/original pairs (percent; anchor frame): imagined under the unsafe and under the logged "
            "command, how much of the world changes (the truth: 0, the world is non-reactive), how many obstacles in the unsafe "
            "path vanish, and where the imagined ego stands against the commanded stamp (in the model's frame)",
        ),
        "rfb_paired": Table.of(
            _pairs(results["rfb_comparisons"]),
            RFB_DIFFERENCE_COLUMNS,
            "A − B",
            "Paired differences A − B on the same failure clips (percentage points): an interval that holds 0 is noise",
        ),
        "pdm": pdm_result_table(
            results["pdm"],
            "PDM score (×100) on the curated test split, against the true future; " + curation_text(next(iter(results["pdm"].values()))),
        ),
        "pdm_paired": Table.of(
            _pairs(results["pdm_comparisons"]),
            PDM_DIFFERENCE_COLUMNS,
            "A − B",
            "Paired differences on the same test scenarios (×100): an interval that holds 0 is noise, not a result",
        ),
        "pdm_uncurated": pdm_result_table(
            results["pdm_uncurated"], "The baselines on every test window (uncurated), to show what curation changes"
        ),
        "refinements": Table.of(
            results["refinements"],
            REFINE_COLUMNS,
            "refinement",
            "What each GRPO run logged: the PDM score (×100, true future) of the deterministic plan and of the sampled chains on "
            "its train batches, and how well its critic's reward agreed with PDMS on every candidate it scored",
        ),
        "checks": Table.of(
            {b["check"]: b for b in results["bars"]},
            CHECK_COLUMNS,
            "check",
            "Checks: what each comparison claims and the value it measured (ratios or differences in points for the RFB, "
            "paired PDMS points for the planners); met only when the claim holds",
        ),
    }


COUNTERFACTUAL_CAPTIONS = {
    ".png": "{mode} failures: examples on their current frame, the counterfactual trajectory (start green, end red) beside the "
    "logged one (grey), the failure point (black cross)",
    ".gif": "{mode} failure, frame by frame: the original clip beside the counterfactual one (yellow: ego voxels the world also occupies)",
}
IMAGINATION_CAPTIONS = {
    ".png": "{mode}: the true future at the failure frame (left) and what each world model imagines for the same unsafe trajectory",
    ".gif": "{mode}, frame by frame: the shared history, then the true future beside each model's imagined future",
}


def _captioned(paths: Iterable[Path], captions: dict[str, str]) -> list[Figure]:
    """Figures of the ``<mode>.png`` / ``<mode>.gif`` files among ``paths``, each captioned by its kind (they show different things)."""
    shown = sorted((p for p in paths if p.suffix in captions), key=lambda p: (p.stem, p.suffix != ".png"))
    return [Figure(p, captions[p.suffix].format(mode=p.stem)) for p in shown]


def failure_case_pictures(demo: Demo, results: dict[str, Any], limit: int = 3) -> list[Figure]:
    """For test scenarios where an IL planner collides or leaves the road: its plan and each refined plan over the true future."""
    store = DatasetStore.open(demo.data)
    figures = []
    for planner in demo.config.planners:
        refined = [v for p, v in demo.config.refinements if p == planner]
        rows = PDMEvaluation.from_json(demo.pdm(planner) / "pdm.json").per_scenario or {}
        failing = [sid for sid, row in rows.items() if row["nc"] < 1 or row["dac"] < 1][:limit]
        planners = {
            planner: planner_by_name(str(demo.policy(planner))),
            **{f"+{v}": planner_by_name(str(demo.refined(planner, v))) for v in refined},
        }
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
    results = collect(demo)
    atomic_write_bytes(demo.out / "results.json", (json.dumps(results, indent=1, allow_nan=False) + "\n").encode())
    models = {name: load_world_model(str(demo.world_model(name))) for name in ("optimistic", "iwm")}
    imagined = imagination_figures(DatasetStore.open(demo.counterfactual / "rfb"), models, demo.pictures / "imagination")
    tables = result_tables(results)
    curves = [
        Figure(demo.tokenizer / "loss_curve.png", "IWM tokenizer (real + counterfactual frames): losses and validation reconstruction"),
        Figure(demo.tokenizer_for(False) / "loss_curve.png", "Optimistic tokenizer (real frames): losses and validation reconstruction"),
        world_model_curves(demo),
        *(Figure(demo.world_model(n) / "loss_curve.png", f"World model {n}: every logged curve") for n in ("optimistic", "iwm")),
    ]
    refine_curves = [
        Figure(demo.refined(p, v) / "refine_curves.png", f"GRPO {p} with {v}: every logged curve") for p, v in demo.config.refinements
    ]
    c = demo.config
    sections = [
        Section(
            "Pipeline",
            f"{c.logs} procedural logs (seed {demo.seed}), {c.train_clips} counterfactual training clips and "
            "an RFB pool from held-out logs; every stage's wall time below.",
            tables=[Table(["stage", "seconds"], [[k, v] for k, v in results["stages"].items()], digits=0)],
        ),
        Section(
            "Counterfactual failures",
            "Unsafe trajectories synthesised from safe logs (off-road, static, dynamic).",
            figures=_captioned((demo.pictures / "counterfactual").iterdir(), COUNTERFACTUAL_CAPTIONS),
        ),
        Section(
            "World models",
            "The optimistic baseline is the same model trained on real data only, without TAG and the "
            "fidelity loss; the IWM adds counterfactual data (80:20), TAG and the fidelity loss. Copy-last and "
            "warp-last (the last history frame, kept or moved with the ego) are the trivial references a learned "
            "model must beat.",
            tables=[tables["rfb"], tables["rfb_types"], tables["rfb_safe"], tables["rfb_paired"], tables["probe"]],
            figures=_captioned(imagined, IMAGINATION_CAPTIONS)
            + [Figure(demo.rfb(n) / CHART_FILE, f"RFB per failure type: {n}") for n in RFB_MODELS]
            + tokenizer_reconstructions(demo)
            + curves,
        ),
        Section(
            "Planning",
            "IL planners, and the same planners refined by GRPO with each critic, scored against the true future.",
            tables=[tables[k] for k in ("pdm", "pdm_paired", "checks", "refinements", "pdm_uncurated")],
            figures=failure_case_pictures(demo, results) + grpo_comparison(demo) + refine_curves,
        ),
    ]
    elapsed = sum(results["stages"].values())
    return write_html_report(
        demo.out / "index.html",
        "adr1 demo: AD-R1 on the procedural world",
        sections,
        meta={
            "seed": str(demo.seed),
            "output": str(demo.out),
            "results": "results.json",
            "written": datetime.now().isoformat(timespec="seconds"),
            "stages before this page": f"{elapsed / 60:.1f} min",
            "command": f"adr1 demo --seed {demo.seed} --out {demo.out}",
            **provenance_meta(results["provenance"]),
        },
        warnings=[w["message"] for w in results["warnings"]],
    )


def provenance_meta(p: dict[str, Any]) -> dict[str, str]:
    """The report header's lines of a ``provenance`` dict (:func:`adr1.provenance.provenance`)."""
    commit = "not a git checkout" if p["git_commit"] is None else p["git_commit"] + (" (uncommitted changes)" if p["git_dirty"] else "")
    return {
        "git commit": commit,
        "versions": f"adr1 {p['adr1']}, python {p['python']}, torch {p['torch']}, numpy {p['numpy']}",
        "device": p["device"],
    }
