"""Tabulate the main job's ``results.json`` (``bash scripts/main.sh``, i.e. ``adr1 demo``) into ``docs/results.md``.

    bash scripts/main.sh && python benchmarks/main_results.py --run runs/demo --out docs/results.md

Only the numbers are generated; the reading of them, between the ``reading`` markers of the
existing page, is written by people and kept as it is.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from adr1.demo.results import curation_text, result_tables
from report import command_line, marked, write_report

READING = ("<!-- reading:begin -->", "<!-- reading:end -->")
PLACEHOLDER = "\n(to be written by whoever reads these numbers)\n"


def reading(out: Path) -> str:
    """The people's reading between the :data:`READING` markers of the existing page (a placeholder without one)."""
    kept = marked(out.read_text(encoding="utf-8"), READING) if out.is_file() else None
    return READING[0] + (PLACEHOLDER if kept is None else kept) + READING[1]


def page(results: dict[str, Any], run: Path, command: str, kept_reading: str) -> str:
    """``docs/results.md`` for the demo's ``results.json``: numbers and tables, then the people's reading."""
    c = results["config"]
    tables = {k: t.to_markdown() for k, t in result_tables(results).items()}
    minutes = sum(results["stages"].values()) / 60
    first_rfb = next(iter(results["rfb"].values()))
    lines = [
        "# Results of the main job",
        "",
        f"`bash scripts/main.sh` = `adr1 demo --out {run} --seed {results['seed']}` ({c['logs']} procedural logs and "
        f"{c['test_logs']} held-out test logs, tiny presets, {minutes:.0f} min on this 2-core CPU), tabulated by "
        f"`{command}`. The demo's own report is `index.html` in the same folder. Every interval is "
        "a 95 % bootstrap interval resampled by log; a paired difference whose interval holds 0 is noise.",
        "",
        "Stage times (s): " + ", ".join(f"{k} {v:.0f}" for k, v in results["stages"].items()) + ".",
        "",
        "## Risk Foreseeing Benchmark",
        "",
        f"Held-out RFB pool: {first_rfb['failure_clips']} failure clips and {first_rfb['safe_clips']} safe originals from "
        f"{first_rfb['logs']} logs, scored in {first_rfb['frame']}-centred frames; the headline is the failure clips. "
        f"Percent. Learned models: one tokenizer each ({c['tokenizer_steps']} steps of {c['tokenizer_batch']} frames; the IWM's on "
        f"real and counterfactual frames, the optimistic model's on real frames), each world model {c['world_model_steps']} "
        f"steps of {c['world_model_batch']} clips; they imagine in the "
        + " and ".join(sorted({results["rfb"][m]["model_frame"] for m in ("optimistic", "iwm")}))
        + " frame (an imagination in another frame than the scoring one is warped into it).",
        "",
        tables["rfb"],
        "",
        "Per failure type:",
        "",
        tables["rfb_types"],
        "",
        "The safe originals, reported apart:",
        "",
        tables["rfb_safe"],
        "",
        "Paired differences A − B on the same failure clips (percentage points):",
        "",
        tables["rfb_paired"],
        "",
        "Command probe (the same models imagined under the unsafe and the logged command; percent, anchor frame):",
        "",
        tables["probe"],
        "",
        "## PDM score",
        "",
        f"The curated test split: {curation_text(next(iter(results['pdm'].values())))}. ×100 as in NAVSIM tables; "
        f"plans tracked by NAVSIM's LQR controller. Diffusion planners pre-trained {c['policy_steps']} steps; GRPO "
        f"{c['refine_steps']} steps of {c['refine_batch']} {c['refine_scenarios']} train scenarios × G = {c['refine_group']} "
        f"(the learned critics, and the `-short` oracle and null control beside them: {c['short_refine_steps']} steps of "
        f"{c['short_refine_batch']} × G = {c['short_refine_group']}); `null` is the null control, the same run with its "
        "advantages shuffled.",
        "",
        tables["pdm"],
        "",
        "Paired differences on the same curated scenarios (PDMS ×100, collision share in points):",
        "",
        tables["pdm_paired"],
        "",
        "What each GRPO run logged (its train batches; PDMS ×100 against the true future) and how its critic's reward "
        "agreed with PDMS on every candidate it scored:",
        "",
        tables["refinements"],
        "",
        "The baselines on every test window (uncurated):",
        "",
        tables["pdm_uncurated"],
        "",
        "## Warnings",
        "",
        "What the report's warning box says (rule: message):",
        "",
        *([f"- {w['rule']}: {w['message']}" for w in results.get("warnings", [])] or ["- none"]),
        "",
        "## Checks",
        "",
        tables["checks"],
        "",
        "RFB checks are ratios (IWM / optimistic) or differences in points; planner checks are paired PDMS "
        "points, met only when the interval lies above 0.",
        "",
        "## Reading",
        "",
        kept_reading,
        "",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--run", type=Path, default=Path("runs/demo"))
    parser.add_argument("--out", type=Path, default=Path("docs/results.md"))
    args = parser.parse_args(argv)
    results = json.loads((args.run / "results.json").read_text())
    write_report(args.out, page(results, args.run, command_line(__file__, argv), reading(args.out)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
