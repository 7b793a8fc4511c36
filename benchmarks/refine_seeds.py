"""Does GRPO with the oracle critic beat its null control at every seed? The seed table of docs/refine_results.md.

    python benchmarks/refine_seeds.py --demo runs/demo --out docs/refine_results.md

On a finished demo, the refinement of diffusion-drive with the oracle critic and its null control
(the same run with the advantages shuffled) are repeated at GRPO seeds 1 and 2 with the demo's own
refinement settings (seed 0 is the demo's own run; the IL policy, the data and the critic are the
demo's at every seed: the seed draws the scenario order and every sampled chain). Every refined
policy is PDM-scored on the curated test split, and each row is a paired difference on the same
scenarios with its 95 % interval resampled by log. Finished runs and evaluations are reused.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from adr1.data.store import DatasetStore
from adr1.demo.config import DemoConfig
from adr1.demo.folder import Demo
from adr1.demo.pipeline import refine_config
from adr1.planning.evaluate import RESULT_FILE, evaluate
from adr1.planning.evaluation_result import PDMEvaluation
from adr1.planning.pdm_summary import compare_pdm
from adr1.rl.refine import refine
from adr1.stats.bootstrap import paired_mean_difference
from report import command_line, write_report

PLANNER = "diffusion-drive"
VARIANTS = ("oracle", "null")


def run(demo: Demo, variant: str, seed: int) -> Path:
    """The refined planner of ``variant`` at GRPO ``seed`` (the demo's own folder at the demo's seed), refined and evaluated."""
    if seed == demo.seed:
        folder, pdm = demo.refined(PLANNER, variant), demo.pdm(f"{PLANNER}+{variant}")
    else:
        folder = demo.out / "refined-seeds" / f"{PLANNER}-{variant}-seed{seed}"
        pdm = demo.out / "pdm-seeds" / f"{PLANNER}+{variant}-seed{seed}"
    if not (pdm / RESULT_FILE).is_file():
        refine(demo.policy(PLANNER), demo.critic(variant), demo.data, folder, replace(refine_config(demo, variant), seed=seed))
        evaluate(str(folder), DatasetStore.open(demo.data), pdm, references=demo.references)
    return pdm / RESULT_FILE


def pdms_row(comparison: dict[str, Any]) -> str:
    """``+x.x [lo, hi]`` ×100 of the paired PDMS difference."""
    d = comparison["difference"]["pdms"]
    return f"{100 * d['value']:+.1f} [{100 * d['low']:+.1f}, {100 * d['high']:+.1f}]"


def verdict(comparison: dict[str, Any]) -> str:
    d = comparison["difference"]["pdms"]
    return "above 0" if d["low"] > 0 else ("below 0" if d["high"] < 0 else "noise")


def pooled(per_seed: list[tuple[dict[str, Any], dict[str, Any]]], il: dict[str, Any]) -> list[str]:
    """The three paired differences (oracle − IL, null − IL, oracle − null) of the per-scenario PDMS averaged over the seeds."""
    ids = sorted(il["per_scenario"])
    logs = [il["per_scenario"][i]["log"] for i in ids]

    def mean(k: int) -> np.ndarray:
        return np.mean([[run[k]["per_scenario"][i]["pdms"] for i in ids] for run in per_seed], axis=0)

    base = np.array([il["per_scenario"][i]["pdms"] for i in ids])
    cells = []
    for a, b in ((mean(0), base), (mean(1), base), (mean(0), mean(1))):
        iv = paired_mean_difference(a, b, logs).scaled(100.0)
        verdict = "above 0" if iv.low > 0 else ("below 0" if iv.high < 0 else "noise")
        cells.append(f"{iv.value:+.1f} [{iv.low:+.1f}, {iv.high:+.1f}] ({verdict})")
    return cells


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--demo", type=Path, default=Path("runs/demo"))
    parser.add_argument("--out", type=Path, default=Path("docs/refine_results.md"))
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    args = parser.parse_args(argv)
    state = json.loads((args.demo / "demo.json").read_text())
    demo = Demo(args.demo.resolve(), DemoConfig.from_dict(state["config"], f"{args.demo / 'demo.json'}: key 'config'"), state["seed"])
    load = lambda path: PDMEvaluation.from_json(path).to_dict()  # noqa: E731
    il = load(demo.pdm(PLANNER) / RESULT_FILE)
    rows, per_seed, null_gains = [], [], []
    for seed in args.seeds:
        oracle, null = (load(run(demo, v, seed)) for v in VARIANTS)
        per_seed.append((oracle, null))
        pairs = [compare_pdm(oracle, il, "oracle", "IL"), compare_pdm(null, il, "null", "IL"), compare_pdm(oracle, null, "oracle", "null")]
        if verdict(pairs[1]) == "above 0":
            null_gains.append(f"{seed} ({pdms_row(pairs[1])})")
        rows.append(
            f"| {seed} | {100 * oracle['pdms']:.1f} | {oracle['collision_rate']:.1f} | {100 * null['pdms']:.1f} | "
            f"{null['collision_rate']:.1f} | " + " | ".join(f"{pdms_row(c)} ({verdict(c)})" for c in pairs) + " |"
        )
    rows.append(f"| mean of the {len(args.seeds)} seeds | | | | | " + " | ".join(pooled(per_seed, il)) + " |")
    c = demo.config
    lines = [
        "# GRPO refinement with the oracle critic against its null control, over seeds",
        "",
        f"Measured by `{command_line(__file__, argv)}` on the demo in `{args.demo}` (its IL {PLANNER}: PDMS "
        f"{100 * il['pdms']:.1f}, collisions {il['collision_rate']:.1f} % on the curated test split of {il['scenarios']} "
        f"scenarios from {il['logs']} logs). Every refinement: {c.refine_steps} GRPO steps of {c.refine_batch} curated "
        f"train scenarios × G = {c.refine_group}, the demo's settings; the null control is the same run with the "
        "advantages shuffled over the batch. PDMS ×100 and collision rate (%) on the curated test split; differences are "
        "paired on the same scenarios, 95 % intervals resampled by log. The last row averages each scenario's difference over "
        "the seeds before resampling the logs.",
        "",
        "| GRPO seed | oracle PDMS | oracle coll. % | null PDMS | null coll. % | oracle − IL | null − IL | oracle − null |",
        "|---|---|---|---|---|---|---|---|",
        *rows,
        "",
        (
            f"The null control beat its IL start at seed(s) {', '.join(null_gains)}: the updates alone, without the critic's "
            "credit, moved PDMS there, so only the oracle's margin over its null control is the critic's."
            if null_gains
            else "The null control did not beat its IL start at any seed."
        ),
    ]
    write_report(args.out, "\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
