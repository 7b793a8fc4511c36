"""Tabulate the main job's ``results.json`` (``bash scripts/main.sh``, i.e. ``adr1 demo``) into ``docs/results.md``.

    bash scripts/main.sh && python benchmarks/main_results.py --run runs/demo --out docs/results.md
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from report import command_line, write_report


def _f(v: float | None, scale: float = 1.0, digits: int = 1) -> str:
    return "n/a" if v is None else f"{scale * v:.{digits}f}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--run", type=Path, default=Path("runs/demo"))
    parser.add_argument("--out", type=Path, default=Path("docs/results.md"))
    args = parser.parse_args(argv)
    results = json.loads((args.run / "results.json").read_text())
    c = results["config"]
    minutes = sum(results["stages"].values()) / 60
    lines = ["# Results of the main job", "",
             f"`bash scripts/main.sh` = `adr1 demo --out {args.run} --seed {results['seed']}` ({c['logs']} procedural logs, tiny "
             f"presets, {minutes:.0f} min on this 2-core CPU), tabulated by `{command_line(__file__, argv)}`. "
             "The demo's own report is `index.html` in the same folder.", "",
             "Stage times (s): " + ", ".join(f"{k} {v:.0f}" for k, v in results["stages"].items()) + ".", "",
             "## Risk Foreseeing Benchmark", "",
             f"Held-out RFB pool ({next(iter(results['rfb'].values()))['clips']} clips). Percent. Learned models: tokenizer "
             f"{c['tokenizer_steps']} steps, each world model {c['world_model_steps']} steps of {c['world_model_batch']} clips.", "",
             "| world model | G-IoU | f-IoU | DAF | risk recall | false alarm | AUROC | mIoU 1 s / 3 s | IoU 1 s / 3 s |",
             "|---|---|---|---|---|---|---|---|---|"]
    for name, r in results["rfb"].items():
        f, k = r["forecast"], r["risk"]
        lines.append(f"| {name} | {r['g_iou']:.2f} | {r['f_iou']:.2f} | {r['daf']:.2f} | {_f(k['recall'])} | {_f(k['false_alarm'])} | "
                     f"{_f(k['auroc'])} | {_f(f['miou']['1s'])} / {_f(f['miou']['3s'])} | {_f(f['iou']['1s'])} / {_f(f['iou']['3s'])} |")
    lines += ["", "## PDM score", "",
              f"Held-out test scenarios. ×100 as in NAVSIM tables; collision rate in percent. Diffusion planners pre-trained "
              f"{c['policy_steps']} steps; GRPO {c['refine_steps']} steps of {c['refine_batch']} scenarios × G = {c['refine_group']}.", "",
              "| planner | NC | DAC | TTC | C | EP | PDMS | collision % |", "|---|---|---|---|---|---|---|---|"]
    for name, r in results["pdm"].items():
        lines.append(f"| {name} | " + " | ".join(_f(r[k], 100) for k in ("nc", "dac", "ttc", "comfort", "ep", "pdms"))
                     + f" | {r['collision_rate']:.1f} |")
    lines += ["", "## The issues' bars", "", "| check | value | met |", "|---|---|---|"]
    for bar in results["bars"]:
        lines.append(f"| {bar['check']} | {_f(bar['value'], digits=2)} | {'yes' if bar['met'] else '**no**'} |")
    lines += ["", "RFB bars are ratios (IWM / optimistic) or differences in points; planner bars are PDMS points.", "",
              "## Why the bars are missed at this budget", "",
              "- The learned world models are bounded by their tokenizer. After this tokenizer budget it reconstructs ground "
              "and vegetation but no objects and no ego (measured as the \"tokenizer ceiling\" in "
              "[world_model_results.md](world_model_results.md)). Both learned models therefore score f-IoU and DAF 0. With "
              "the fidelity loss on, the IWM chases an ego its decoder never draws: its token accuracy falls, and it "
              "imagines every clip as unsafe (risk false alarms 100 %).",
              "- GRPO sees little signal. A critic that imagines no obstacles gives flat safety terms, so the reward "
              "differences among candidates come from progress and velocity. The oracle critic has the true obstacles, "
              "but few sampled candidates collide in these few steps (see docs/refine.md). PDMS moves by less than "
              "one test scenario; one scenario is 2.2 points of a rate here.",
              "- So the table shows the machinery end to end. The comparison the issues ask for needs a tokenizer "
              "trained for thousands of steps (a GPU job) before the world models and the refinement are rerun.", ""]
    write_report(args.out, "\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
