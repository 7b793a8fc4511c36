"""The full refinement table (every critic for every planner) and the reward ablation, on a finished demo.

    python benchmarks/refine_ablation.py --demo runs/demo --out docs/benchmarks/refine_ablation.md

Runs, with the demo's own settings (seed, steps, group, batch), the refinements the demo did not:
each IL planner refined with the optimistic world model, the IWM without the 3D/4D terms, the
full IWM and the oracle; and the first planner with the IWM without each reward group. Every
refined planner is PDM-scored on the demo's held-out test scenarios; finished runs are reused.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path

from adr1.demo.config import DemoConfig
from adr1.demo.folder import Demo
from adr1.demo.pipeline import evaluate_stage, refine_stage
from adr1.planning.evaluation_result import PDM_COLUMNS, PDMEvaluation
from adr1.table import Table
from report import command_line, write_report

CRITICS = ("optimistic", "iwm-no-4d", "iwm", "oracle")
ABLATIONS = ("iwm-without-safety", "iwm-without-comfort", "iwm-without-progress")
BASELINES = ("constant-velocity", "ego-mlp", "rule-based", "expert")


def tables(pdm: dict[str, dict], planners: tuple[str, ...]) -> list[str]:
    """The two Markdown tables: baselines, IL planners and every refinement; then the first planner's reward ablation."""
    rows = {name: pdm[name] for name in BASELINES}
    for planner in planners:
        rows[f"{planner} (IL)"] = pdm[planner]
        rows.update({f"{planner} + GRPO, critic {critic}": pdm[f"{planner}+{critic}"] for critic in CRITICS})
    first = planners[0]
    ablation = {"full reward": pdm[f"{first}+iwm"], **{a.replace("iwm-", "").replace("-", " "): pdm[f"{first}+{a}"] for a in ABLATIONS}}
    return [
        "## Baselines, IL planners and their refinements",
        "",
        Table.of(rows, PDM_COLUMNS, "planner").to_markdown(),
        "",
        f"## Reward ablation ({first}, IWM critic)",
        "",
        Table.of(ablation, PDM_COLUMNS, "reward").to_markdown(),
    ]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--demo", type=Path, default=Path("runs/demo"))
    parser.add_argument("--out", type=Path, default=Path("docs/benchmarks/refine_ablation.md"))
    args = parser.parse_args(argv)
    state = json.loads((args.demo / "demo.json").read_text())
    base = DemoConfig.from_dict(state["config"], f"{args.demo / 'demo.json'}: key 'config'")
    first = base.planners[0]
    wanted = tuple((p, c) for p in base.planners for c in CRITICS) + tuple((first, a) for a in ABLATIONS)
    demo = Demo(args.demo, replace(base, refinements=wanted), state["seed"])
    refine_stage(demo)
    evaluate_stage(demo)
    pdm = {name: PDMEvaluation.from_json(demo.pdm(name) / "pdm.json", rows=False).to_dict(rows=False) for name in demo.evaluated_planners()}
    lines = [
        "# GRPO refinement: every critic, and the reward ablation",
        "",
        f"Measured by `{command_line(__file__, argv)}` on the demo in `{args.demo}` (seed {state['seed']}; "
        f"{base.refine_steps} GRPO steps of {base.refine_batch} scenarios × G = {base.refine_group} for every row). "
        "PDM score ×100 on the held-out test scenarios, against the true future; collision rate in percent.",
        "",
        *tables(pdm, base.planners),
    ]
    write_report(args.out, "\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
