"""The full refinement table (every critic for every planner) and the reward ablation, on a finished demo.

    python benchmarks/refine_ablation.py --demo runs/demo --out docs/refine_results.md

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

from report import command_line, write_report

from adr1.demo.config import DemoConfig
from adr1.demo.pipeline import Demo, evaluate_stage, refine_stage

CRITICS = ("optimistic", "iwm-no-4d", "iwm", "oracle")
ABLATIONS = ("iwm-without-safety", "iwm-without-comfort", "iwm-without-progress")
COLUMNS = ("nc", "dac", "ttc", "comfort", "ep", "pdms")


def row(label: str, r: dict) -> str:
    return f"| {label} | " + " | ".join(f"{100 * r[k]:.1f}" for k in COLUMNS) + f" | {r['collision_rate']:.1f} |"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--demo", type=Path, default=Path("runs/demo"))
    parser.add_argument("--out", type=Path, default=Path("docs/refine_results.md"))
    args = parser.parse_args(argv)
    state = json.loads((args.demo / "demo.json").read_text())
    stored = state["config"]
    base = DemoConfig(**{**stored, "planners": tuple(stored["planners"]),
                         "refinements": tuple(tuple(r) for r in stored["refinements"])})
    first = base.planners[0]
    wanted = tuple((p, c) for p in base.planners for c in CRITICS) + tuple((first, a) for a in ABLATIONS)
    demo = Demo(args.demo, replace(base, refinements=wanted), state["seed"])
    refine_stage(demo)
    evaluate_stage(demo)
    pdm = {name: json.loads((demo.pdm(name) / "pdm.json").read_text()) for name in demo.evaluated_planners()}
    head = ["| planner | NC | DAC | TTC | C | EP | PDMS | collision % |", "|---|---|---|---|---|---|---|---|"]
    lines = ["# GRPO refinement: every critic, and the reward ablation", "",
             f"Measured by `{command_line(__file__, argv)}` on the demo in `{args.demo}` (seed {state['seed']}; "
             f"{base.refine_steps} GRPO steps of {base.refine_batch} scenarios × G = {base.refine_group} for every row). "
             "PDM score ×100 on the held-out test scenarios, against the true future; collision rate in percent.", "",
             "## Baselines, IL planners and their refinements", "", *head]
    lines.extend(row(name, pdm[name]) for name in ("constant-velocity", "ego-mlp", "rule-based", "expert"))
    for planner in base.planners:
        lines.append(row(f"**{planner}** (IL)", pdm[planner]))
        lines += [row(f"{planner} + GRPO, critic {critic}", pdm[f"{planner}+{critic}"]) for critic in CRITICS]
    lines += ["", f"## Reward ablation ({first}, IWM critic)", "", *head, row("full reward", pdm[f"{first}+iwm"])]
    lines += [row(ablation.replace("iwm-", "").replace("-", " "), pdm[f"{first}+{ablation}"]) for ablation in ABLATIONS]
    write_report(args.out, "\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
