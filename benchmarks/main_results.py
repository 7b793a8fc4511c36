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

from report import command_line, write_report

READING = ("<!-- reading:begin -->", "<!-- reading:end -->")
HEADLINE = (("G-IoU", "g_iou"), ("f-IoU", "f_iou"), ("DAF", "daf"), ("surface", "surface"))
SCORES = ("nc", "dac", "ttc", "comfort", "ep")


def _f(v: float | None, scale: float = 1.0, digits: int = 1) -> str:
    return "n/a" if v is None else f"{scale * v:.{digits}f}"


def _ci(interval: dict[str, Any] | None, scale: float = 1.0) -> str:
    if not interval or interval.get("low") is None:
        return "n/a"
    return f"[{scale * interval['low']:.1f}, {scale * interval['high']:.1f}]"


def _pdm_rows(results: dict[str, Any]) -> list[str]:
    rows = ["| planner | NC | DAC | TTC | C | EP | PDMS [95 % CI] | collision % | scenarios (logs) |", "|---|---|---|---|---|---|---|---|---|"]
    for name, r in results.items():
        rows.append(f"| {name} | " + " | ".join(_f(r[k], 100) for k in SCORES)
                    + f" | **{_f(r['pdms'], 100)}** {_ci(r['intervals']['pdms'], 100)} | {r['collision_rate']:.1f} "
                      f"| {r['scenarios']} ({r['logs']}) |")
    return rows


def _reading(out: Path) -> str:
    if out.is_file():
        text = out.read_text(encoding="utf-8")
        if READING[0] in text and READING[1] in text:
            return READING[0] + text.split(READING[0], 1)[1].split(READING[1], 1)[0] + READING[1]
    return "\n".join([READING[0], "(to be written by whoever reads these numbers)", READING[1]])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--run", type=Path, default=Path("runs/demo"))
    parser.add_argument("--out", type=Path, default=Path("docs/results.md"))
    args = parser.parse_args(argv)
    results = json.loads((args.run / "results.json").read_text())
    c = results["config"]
    minutes = sum(results["stages"].values()) / 60
    first_rfb = next(iter(results["rfb"].values()))
    curation = next(iter(results["pdm"].values()))["curation"]
    dropped = ", ".join(f"{k.replace('_', ' ')} {v}" for k, v in curation.get("dropped_by_reason", {}).items())
    lines = ["# Results of the main job", "",
             f"`bash scripts/main.sh` = `adr1 demo --out {args.run} --seed {results['seed']}` ({c['logs']} procedural logs and "
             f"{c['test_logs']} held-out test logs, tiny presets, {minutes:.0f} min on this 2-core CPU), tabulated by "
             f"`{command_line(__file__, argv)}`. The demo's own report is `index.html` in the same folder. Every interval is "
             "a 95 % bootstrap interval resampled by log; a paired difference whose interval holds 0 is noise.", "",
             "Stage times (s): " + ", ".join(f"{k} {v:.0f}" for k, v in results["stages"].items()) + ".", "",
             "## Risk Foreseeing Benchmark", "",
             f"Held-out RFB pool: {first_rfb['failure_clips']} failure clips and {first_rfb['safe_clips']} safe originals from "
             f"{first_rfb['logs']} logs, scored in {first_rfb['frame']}-centred frames; the headline is the failure clips. "
             f"Percent. Learned models: tokenizer {c['tokenizer_steps']} steps, each world model {c['world_model_steps']} "
             f"steps of {c['world_model_batch']} clips (both imagine in the anchor frame; their imagination is warped "
             "into the ego frames).", "",
             "| world model | " + " | ".join(f"{n} [95 % CI]" for n, _ in HEADLINE) + " | risk recall | false alarm | AUROC |",
             "|---|" + "---|" * (len(HEADLINE) + 3)]
    for name, r in results["rfb"].items():
        ci, k = r["intervals"]["failure"], r["risk"]
        lines.append(f"| {name} | " + " | ".join(f"{_f(r[key])} {_ci(ci[key])}" for _, key in HEADLINE)
                     + f" | {_f(k['recall'])} | {_f(k['false_alarm'])} | {_f(k['auroc'])} |")
    lines += ["", "Paired differences A − B on the same failure clips (percentage points):", "",
              "| A − B | " + " | ".join(n for n, _ in HEADLINE) + " |", "|---|" + "---|" * len(HEADLINE)]
    for comp in results["rfb_comparisons"]:
        g = comp["groups"]["failure"]
        lines.append(f"| {comp['a']} − {comp['b']} | " + " | ".join(
            "n/a" if g[key] is None else f"{g[key]['value']:+.1f} {_ci(g[key])}" for _, key in HEADLINE) + " |")
    lines += ["", "## PDM score", "",
              f"The curated test split: NAVSIM's rule kept {curation.get('kept', 'n/a')} of {curation.get('windows', 'n/a')} "
              f"windows (dropped: {dropped or curation.get('note', 'n/a')}). ×100 as in NAVSIM tables; plans tracked by NAVSIM's LQR "
              f"controller. Diffusion planners pre-trained {c['policy_steps']} steps; GRPO {c['refine_steps']} steps of "
              f"{c['refine_batch']} scenarios × G = {c['refine_group']}.", "", *_pdm_rows(results["pdm"]), "",
              "Paired differences on the same curated scenarios (PDMS ×100, collision share in points):", "",
              "| A − B | scenarios (logs) | PDMS | collisions |", "|---|---|---|---|"]
    for comp in results["pdm_comparisons"]:
        d = comp["difference"]
        lines.append(f"| {comp['a']} − {comp['b']} | {comp['scenarios']} ({comp['logs']}) | {100 * d['pdms']['value']:+.1f} "
                     f"{_ci(d['pdms'], 100)} | {100 * d['collision']['value']:+.1f} {_ci(d['collision'], 100)} |")
    lines += ["", "The baselines on every test window (uncurated):", "", *_pdm_rows(results["pdm_uncurated"]), "",
              "## Checks", "", "| check | value | interval | met |", "|---|---|---|---|"]
    for bar in results["bars"]:
        interval = bar.get("interval")
        shown = "n/a" if interval is None else f"[{interval[0]:.1f}, {interval[1]:.1f}]"
        lines.append(f"| {bar['check']} | {_f(bar['value'], digits=2)} | {shown} | {'yes' if bar['met'] else '**no**'} |")
    lines += ["", "RFB checks are ratios (IWM / optimistic) or differences in points; planner checks are paired PDMS "
              "points, met only when the interval lies above 0.", "", "## Reading", "", _reading(args.out), ""]
    write_report(args.out, "\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
