"""Speed of Counterfactual Synthesis at both grid presets, and the share of time in each step.

For each preset a small procedural source store is generated first (not timed). Then, in the
same process: the *copy baseline* loads ``--clips`` source clips and stores them unchanged in
a fresh store (the I/O floor of any stage that reads and writes clips), and
:func:`adr1.counterfactual.synthesize` fills a training pool of ``--clips`` counterfactual
clips from the same source (RFB off). Synthesis is reported as clips per second, as a time
ratio against the copy baseline, and as the share of its time spent in each step (read the
source, decompose, select targets, build and limit-check trajectories, re-stamp the ego,
verify the failure, write). Run from the repository root:

    python benchmarks/synthesis_speed.py --out docs/benchmarks/synthesis.md
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

from adr1.counterfactual import synthesize
from adr1.counterfactual.synthesize import STEPS
from adr1.data import DatasetStore
from adr1.world.generate import generate
from report import command_line, load_average, machine_line, report_text, write_report

PRESETS = ("tiny", "occ3d")


def copy_baseline(source: DatasetStore, root: Path, count: int) -> float:
    """Seconds to load ``count`` train clips of ``source`` and store them unchanged under ``root``."""
    store = DatasetStore.create(root, source.grid, "copy-baseline")
    ids = [e["id"] for e in source.entries(split="train")[:count]]
    start = time.perf_counter()
    for clip_id in ids:
        store.add(source.load_clip(clip_id), "train")
    return time.perf_counter() - start


def run_preset(preset: str, logs: int, clips: int, seed: int, work: Path) -> dict:
    src = work / f"{preset}-source"
    generate(src, preset, logs=logs, seed=seed, workers=1, stride=2, progress=False)
    source = DatasetStore.open(src)
    available = source.splits()["train"]
    if available < clips:
        raise SystemExit(f"{preset}: only {available} train windows for {clips} clips; raise --{preset}-logs")
    copy_s = copy_baseline(source, work / f"{preset}-copy", clips)
    summary = synthesize(src, work / f"{preset}-pool", train_clips=clips, rfb_clips=0, seed=seed, progress=False)["train"]
    return {
        "preset": preset,
        "grid": "x".join(map(str, source.grid.shape)),
        "clips": summary["new_clips"],
        "copy_s": copy_s,
        "synth_s": summary["seconds"],
        "summary": summary,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tiny-logs", type=int, default=3, help="procedural logs of the tiny source store")
    parser.add_argument("--occ3d-logs", type=int, default=3, help="procedural logs of the occ3d source store")
    parser.add_argument("--tiny-clips", type=int, default=36, help="counterfactual clips synthesised at tiny")
    parser.add_argument("--occ3d-clips", type=int, default=12, help="counterfactual clips synthesised at occ3d")
    parser.add_argument("--seed", type=int, default=21, help="seed of the source logs and of synthesis (21: its first logs are train)")
    parser.add_argument("--out", type=Path, default=None, help="write the tables and the command to this markdown file")
    args = parser.parse_args(argv)

    load_before = load_average()
    results = []
    with tempfile.TemporaryDirectory(prefix="adr1-synthesis-bench-") as tmp:
        for preset in PRESETS:
            logs, clips = getattr(args, f"{preset}_logs"), getattr(args, f"{preset}_clips")
            results.append(run_preset(preset, logs, clips, args.seed, Path(tmp)))
    rows, shares = [], []
    for r in results:
        s = r["summary"]
        synth_rate, copy_rate = r["clips"] / r["synth_s"], r["clips"] / r["copy_s"]
        mix = "/".join(str(s["accepted"][m]) for m in ("dynamic", "static", "offroad"))
        rows.append(
            f"| {r['preset']} {r['grid']} | {r['clips']} ({mix}) | {copy_rate:.2f} | {synth_rate:.2f}"
            f" | {r['synth_s'] / r['copy_s']:.2f}x | {s['candidates_tried'] / r['clips']:.1f}"
            f" | {s['sources']['used']} of {s['sources']['available']} |"
        )
        shares.append(
            f"| {r['preset']} | "
            + " | ".join(f"{100 * s['step_share'][k]:.1f} %" for k in STEPS)
            + f" | {sum(s['step_seconds'].values()) / r['clips'] * 1e3:.0f} |"
        )
    table = "\n".join(
        [
            "| grid | clips (dynamic/static/offroad) | copy baseline (clips/s) | synthesis (clips/s)"
            " | synthesis time / copy time | candidates tried per clip | source clips used |",
            "|---|---|---|---|---|---|---|",
            *rows,
        ]
    )
    share_table = "\n".join(["| grid | " + " | ".join(STEPS) + " | ms per clip |", "|---|" + "---|" * (len(STEPS) + 1), *shares])
    print(table)
    print()
    print(share_table)
    if args.out is not None:
        body = [
            "Counterfactual clips synthesised per second by `adr1.counterfactual.synthesize` (training pool only,"
            " one process, default `SynthesisConfig`, mix 40/30/30), against a copy baseline measured in the same"
            " process on the same source store: load the same number of source clips and store them unchanged"
            " (validation, deterministic compressed npz, sha256, fsync). The source stores are procedural"
            f" (`adr1.world.generate`, seed {args.seed}, stride 2), generated before timing.",
            "",
            table,
            "",
            "Share of synthesis time per step (`load`: read the source clip; `decompose`; `targets`: target"
            " selection; `trajectory`: blending model and limit checks of every candidate; `render`: re-stamping"
            " the ego channel; `verify`: geometric failure checks; `write`: storing the accepted clip):",
            "",
            share_table,
            "",
            "Synthesis proper (decompose, targets, trajectory, render, verify) takes "
            + ", ".join(f"{100 * sum(r['summary']['step_share'][k] for k in STEPS[1:-1]):.1f} % ({r['preset']})" for r in results)
            + " of the time; the rest is reading and writing clips.",
        ]
        write_report(args.out, report_text("Counterfactual synthesis speed", body, machine_line(load_before), command_line(__file__, argv)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
