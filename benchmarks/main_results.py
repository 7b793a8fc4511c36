"""Tabulate the outputs of the main job (``bash scripts/main.sh``) into ``docs/results.md``.

    bash scripts/main.sh && python benchmarks/main_results.py --run runs/main --out docs/results.md
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from report import command_line, write_report

WORLD_MODELS = ("copy-last", "constant-velocity", "oracle")
PLANNERS = ("constant-velocity", "ego-mlp", "rule-based", "expert")


def _fmt(v: float | None) -> str:
    return "n/a" if v is None else f"{v:.2f}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--run", type=Path, default=Path("runs/main"))
    parser.add_argument("--out", type=Path, default=Path("docs/results.md"))
    args = parser.parse_args(argv)
    lines = ["# Results of the main job", "",
             f"Measured by `bash scripts/main.sh` (defaults: `SEED=0`, `LOGS=40`, tiny preset), tabulated by `{command_line(__file__, argv)}`.",
             "The learned world models and the refined planners join these tables with their issues.", "",
             "## Risk Foreseeing Benchmark, non-learned world models", "",
             f"RFB pool `{args.run}/counterfactual/rfb`: failure clips from held-out logs and their safe originals. Percent.", "",
             "| world model | G-IoU | f-IoU | DAF | mIoU 1 s / 2 s / 3 s | IoU 1 s / 2 s / 3 s | risk recall | false alarm | AUROC |",
             "|---|---|---|---|---|---|---|---|---|"]
    clips = 0
    for name in WORLD_MODELS:
        r = json.loads((args.run / "rfb" / name / "rfb.json").read_text())
        f, k = r["forecast"], r["risk"]
        clips = r["clips"]
        lines.append(f"| {name} | {r['g_iou']:.2f} | {r['f_iou']:.2f} | {r['daf']:.2f} | "
                     + " / ".join(_fmt(f["miou"][h]) for h in ("1s", "2s", "3s")) + " | "
                     + " / ".join(_fmt(f["iou"][h]) for h in ("1s", "2s", "3s"))
                     + f" | {_fmt(k['recall'])} | {_fmt(k['false_alarm'])} | {_fmt(k['auroc'])} |")
    lines += ["", f"{clips} clips; the per-failure-type rows are in each `rfb.json`. The non-learned models stamp the ego",
              "along the commanded trajectory into a world that does not react, so they are impartial by construction;",
              "the learned optimistic model is the one expected to miss failures.", "",
              "## PDM score, baseline planners", "",
              f"Held-out split `test` of `{args.run}/data`. ×100 like NAVSIM tables; collision rate in percent.", "",
              "| planner | NC | DAC | TTC | C | EP | PDMS | collision % | scenarios |", "|---|---|---|---|---|---|---|---|---|"]
    for name in PLANNERS:
        r = json.loads((args.run / "pdm" / name / "pdm.json").read_text())
        lines.append(f"| {name} | " + " | ".join(f"{100 * r[k]:.1f}" for k in ("nc", "dac", "ttc", "comfort", "ep", "pdms"))
                     + f" | {r['collision_rate']:.1f} | {len(r['per_scenario'])} |")
    lines += ["", "`expert` scores the logged expert trajectory (a reference row, not a planner). The rule-based planner",
              "is also EP's reference, so its EP is 1 whenever its plan is safe; it plans on a constant-velocity",
              "forecast, so cut-ins and hard-braking leaders still catch it.", ""]
    write_report(args.out, "\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
