"""Each GRPO choice of issue 12 measured against the one before it, with the oracle critic: docs/benchmarks/grpo_choices.md.

    python benchmarks/grpo_choices.py --demo runs/demo --out docs/benchmarks/grpo_choices.md

On a finished demo, diffusion-drive's IL policy is refined with the oracle critic (the true future,
so only the reward and GRPO are judged) under each variant below: 100 steps of 4 scenarios × G = 16
at GRPO seed 0 unless the variant says otherwise. Every refined policy is PDM-scored on the curated
test split; each row gives its paired difference with the IL start and with the variant it changes
(95 % intervals resampled by log), what the training run logged (the deterministic plan's and the
sampled chains' PDMS over the last 10 steps, the anchor entropy) and its reward's alignment with
PDMS over the run (:mod:`adr1.rl.alignment`). Runs and evaluations already in ``<demo>/grpo-choices``
are reused.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from adr1.data.store import DatasetStore
from adr1.demo.config import DemoConfig
from adr1.demo.folder import Demo
from adr1.planning.evaluate import RESULT_FILE, evaluate
from adr1.planning.evaluation_result import PDMEvaluation
from adr1.planning.pdm_summary import compare_pdm
from adr1.rl.config import RefineConfig
from adr1.rl.metrics import run_alignment
from adr1.rl.refine import refine
from adr1.train.metrics import METRICS_FILE
from report import command_line, write_report

PLANNER = "diffusion-drive"
BUDGET = {"steps": 100, "batch_size": 4, "group": 16, "anchor_temperature": 1.0, "start_noise_scale": 1.0}
"""Every run's settings before its variant's: the budget, and the policy's own sampler (RefineConfig's defaults are the
measured choices, τ = 2 and the start noise halved)."""
CURATED = {"train_scenarios": "curated"}
TAU = {**CURATED, "anchor_temperature": 2.0}


@dataclass(frozen=True)
class Variant:
    """A run: its RefineConfig fields (over :data:`BUDGET`) and the variant it is compared with."""

    name: str
    fields: dict[str, Any] = field(default_factory=dict)
    against: str | None = None


VARIANTS: tuple[Variant, ...] = (
    Variant("before", {"reward": "six-terms", "horizon": 6, "tracked": False}),
    Variant("aligned reward", {}, "before"),
    Variant("curated train scenarios", CURATED, "aligned reward"),
    Variant("null control of it", {**CURATED, "shuffle_advantages": True}, "curated train scenarios"),
    Variant("std floor 1", {**CURATED, "advantage_std_floor": 1.0}, "curated train scenarios"),
    Variant("batch normalisation", {**CURATED, "advantage_norm": "batch"}, "curated train scenarios"),
    Variant("entropy bonus β = 0.1", {**CURATED, "entropy_weight": 0.1}, "curated train scenarios"),
    Variant("deterministic plan in the group", {**CURATED, "include_deterministic": True}, "curated train scenarios"),
    Variant("anchor τ = 2", TAU, "curated train scenarios"),
    Variant("τ = 2, start noise × 0.5", {**TAU, "start_noise_scale": 0.5}, "anchor τ = 2"),
    Variant("τ = 2, start noise × 0.25", {**TAU, "start_noise_scale": 0.25}, "τ = 2, start noise × 0.5"),
    Variant("τ = 2, start noise × 0.5, η = 0.5", {**TAU, "start_noise_scale": 0.5, "eta": 0.5}, "τ = 2, start noise × 0.5"),
    Variant(
        "null control of τ = 2, start noise × 0.5",
        {**TAU, "start_noise_scale": 0.5, "shuffle_advantages": True},
        "τ = 2, start noise × 0.5",
    ),
    Variant("τ = 2, 40 steps of 2 × G = 8", {**TAU, "steps": 40, "batch_size": 2, "group": 8}, "anchor τ = 2"),
)
DESCRIPTIONS = {
    "before": "the reward as it was: the six terms, the plan's poses 1-6, the box as it is; every train scenario",
    "aligned reward": "the aligned reward (tracked plan over 4 s, TTC, comfort, half-voxel margin; docs/reward.md)",
    "curated train scenarios": "GRPO only on the train scenarios NAVSIM's rule keeps (constant velocity < 0.8, expert >= 0.8)",
}


def slug(name: str) -> str:
    """An ASCII folder name for a variant name."""
    text = name.lower().replace("τ", "tau").replace("η", "eta").replace("×", "x")
    return "-".join("".join(c if c.isascii() and c.isalnum() else " " for c in text).split())


def measured(demo: Demo, variant: Variant) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """The evaluation and the training records of ``variant``, refined and evaluated if not done yet."""
    folder = demo.out / "grpo-choices" / slug(variant.name)
    pdm = folder.with_name(folder.name + ".pdm")
    if not (pdm / RESULT_FILE).is_file():
        config = RefineConfig(**{**BUDGET, "seed": 0, "checkpoint_every": 1000, **variant.fields})
        refine(demo.policy(PLANNER), "oracle", demo.data, folder, config)
        evaluate(str(folder), DatasetStore.open(demo.data), pdm, references=demo.references)
    records = [json.loads(line) for line in (folder / METRICS_FILE).read_text().splitlines()]
    return PDMEvaluation.from_json(pdm / RESULT_FILE).to_dict(), records


def difference(a: dict[str, Any], b: dict[str, Any]) -> str:
    d = compare_pdm(a, b, "a", "b")["difference"]["pdms"]
    mark = "" if d["low"] <= 0 <= d["high"] else " **"
    return f"{100 * d['value']:+.1f} [{100 * d['low']:+.1f}, {100 * d['high']:+.1f}]{mark}"


def last(records: list[dict[str, Any]], key: str, n: int = 10) -> str:
    values = [r[key] for r in records[-n:] if r.get(key) is not None]
    return f"{sum(values) / len(values):.2f}" if values else "n/a"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--demo", type=Path, default=Path("runs/demo"))
    parser.add_argument("--out", type=Path, default=Path("docs/benchmarks/grpo_choices.md"))
    args = parser.parse_args(argv)
    state = json.loads((args.demo / "demo.json").read_text())
    demo = Demo(args.demo.resolve(), DemoConfig.from_dict(state["config"], f"{args.demo / 'demo.json'}: key 'config'"), state["seed"])
    il = PDMEvaluation.from_json(demo.pdm(PLANNER) / RESULT_FILE).to_dict()
    results = {v.name: measured(demo, v) for v in VARIANTS}
    rows = []
    for v in VARIANTS:
        pdm, records = results[v.name]
        align = run_alignment(records).summary()
        rows.append(
            f"| {v.name} | {100 * pdm['pdms']:.1f} | {pdm['collision_rate']:.1f} | {difference(pdm, il)} | "
            + (f"{difference(pdm, results[v.against][0])} vs {v.against}" if v.against else "—")
            + f" | {last(records, 'deterministic_pdms')} | {last(records, 'pdms_mean')} | {last(records, 'anchor_entropy')} | "
            f"{100 * align['collision_recall']:.0f} / {100 * align['offroad_recall']:.0f} / {align['spearman']:.2f} |"
        )
    lines = [
        "# GRPO choices, each against the one before it (oracle critic)",
        "",
        f"Measured by `{command_line(__file__, argv)}`. IL start: the demo's {PLANNER}, PDMS {100 * il['pdms']:.1f}, "
        f"collisions {il['collision_rate']:.1f} % on the curated test split ({il['scenarios']} scenarios, {il['logs']} logs). "
        f"Every run: GRPO seed 0, {BUDGET['steps']} steps of {BUDGET['batch_size']} train scenarios × G = {BUDGET['group']}, "
        "the policy's own sampler (τ = 1, the start noise unscaled), unless its name says otherwise; oracle critic. "
        "Differences are paired on the test scenarios (×100, 95 % interval "
        "resampled by log; ** where the interval excludes 0). Training columns are means over the last 10 steps of the "
        "run's own log: the PDM score (true future) of the deterministic plan `adr1 evaluate` scores and of the sampled "
        "chains GRPO learns from, and the anchor-choice entropy (nats). Alignment: the run's collision recall (%), "
        "drivable-area recall (%) and within-group Spearman of reward and PDMS over every candidate it scored.",
        "",
        *(f"- *{k}*: {d}." for k, d in DESCRIPTIONS.items()),
        "",
        "| variant | PDMS | coll. % | − IL | − the variant it changes | train det. PDMS | train sampled PDMS | anchor entropy | "
        "alignment coll / DA / Spearman |",
        "|---|---|---|---|---|---|---|---|---|",
        *rows,
    ]
    write_report(args.out, "\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
