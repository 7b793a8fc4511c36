"""The curated PDM evaluation split (NAVSIM's rule) against the uncurated one, beside NAVSIM's navtest.

Generates a procedural dataset with held-out test logs (non-overlapping windows), curates its
held-out splits (``adr1 curate``: keep a window when constant velocity scores PDMS < 0.8 and the
expert >= 0.8), trains the ego-status MLP on the train split as ``adr1 demo`` does, and scores
constant velocity, the ego-MLP, the rule-based planner and the expert on the curated test split
and on every test window. Writes ``docs/benchmarks/curated_split.md`` and the section between
the curated-split markers of ``docs/pdm.md``. From the repository root:

    python benchmarks/curated_split.py --logs 30 --test-logs 200 --seed 0
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import Counter
from dataclasses import replace
from itertools import pairwise
from pathlib import Path

from adr1.data.store import DatasetStore
from adr1.planning.curate import curate
from adr1.planning.curation import REASONS, UNCURATED
from adr1.planning.evaluate import EXPERT, evaluate
from adr1.planning.evaluation_result import PDM_DIFFERENCE_COLUMNS, PDM_SUB_SCORE_COLUMNS, PDMS_COLUMNS
from adr1.planning.pdm_summary import compare_pdm
from adr1.planning.registry import pretraining, trainer
from adr1.table import Column, Table
from adr1.world.generate import generate
from report import ROOT, command_block, command_line, load_average, machine_line, splice, write_report

NAVSIM_NAVTEST = {"constant-velocity": 20.6, "ego-mlp": 65.6, "rule-based": 89.1, "expert": 94.8}
"""PDMS on NAVSIM navtest (AD-R1's table, NAVSIM's paper): constant velocity, ego-status MLP, PDM-Closed, human."""
ROWS = {
    "constant-velocity": "constant velocity",
    "ego-mlp": "ego-status MLP",
    "rule-based": "rule-based (PDM-Closed on navtest)",
    "expert": "expert (human on navtest)",
}
MARKERS = ("<!-- curated-split:begin -->", "<!-- curated-split:end -->")


def command_mix(store: DatasetStore, ids: list[str]) -> dict[str, float]:
    """Share of windows by driving command (NAVSIM's rule: the expert's final lateral offset beyond ±2 m)."""
    counts = Counter(store.load_clip(i).command for i in ids)
    return {c: counts.get(c, 0) / max(len(ids), 1) for c in ("left", "straight", "right")}


def kept_by(store: DatasetStore, doc: dict, key: str) -> list[str]:
    """Table rows: test windows and kept windows by the manifest's ``key`` (``topology`` or ``long_tail``)."""
    counts: dict[str, Counter] = {}
    for e in store.entries("test"):
        verdict = doc["scenarios"][e["id"]]["reasons"]
        counts.setdefault(str(e[key]), Counter())["kept" if not verdict else "dropped"] += 1
    return [
        f"| {value} | {c['kept'] + c['dropped']} | {c['kept']} | {c['kept'] / (c['kept'] + c['dropped']):.2f} |"
        for value, c in sorted(counts.items())
    ]


SPLITS = {"curated": "test", "uncurated": "test" + UNCURATED}
"""The two evaluations of every planner: the curated test split and every test window."""
ROW_COLUMNS = (
    Column("NAVSIM navtest PDMS", "navtest"),
    *(c.nested("curated", "curated") for c in PDMS_COLUMNS),
    *(c.nested("curated") for c in PDM_SUB_SCORE_COLUMNS),
    *(c.nested("uncurated", "uncurated") for c in PDMS_COLUMNS),
)
PAIRED_COLUMNS = tuple(c.nested(label, label) for label in SPLITS for c in PDM_DIFFERENCE_COLUMNS[2:4])


def planner_table(results: dict, planners: list[str]) -> str:
    """PDM score ×100 of each planner on the curated split and on every test window, beside NAVSIM navtest's PDMS."""
    rows = {ROWS[n]: {"navtest": NAVSIM_NAVTEST[n], **{label: results[n, split] for label, split in SPLITS.items()}} for n in planners}
    return Table.of(rows, ROW_COLUMNS, "planner").to_markdown()


def paired_table(results: dict, pairs: list[tuple[str, str]]) -> str:
    """PDMS of A minus B (×100) on the same curated and uncurated test windows, one row per pair."""
    rows = {
        f"{ROWS[a].split(' (')[0]} − {ROWS[b].split(' (')[0]}": {
            label: compare_pdm(results[a, split], results[b, split], a, b) for label, split in SPLITS.items()
        }
        for a, b in pairs
    }
    return Table.of(rows, PAIRED_COLUMNS, "A − B").to_markdown()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--logs", type=int, default=30, help="block logs (8 train / 1 val / 1 test per ten)")
    parser.add_argument("--test-logs", type=int, default=200, help="held-out test logs")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--mlp-steps", type=int, default=1000, help="ego-MLP training steps (the demo's mlp_steps)")
    parser.add_argument("--work", type=Path, default=Path("/tmp/curated_split"), help="dataset and checkpoints (resumed)")
    parser.add_argument("--report", type=Path, default=ROOT / "docs" / "benchmarks" / "curated_split.md")
    parser.add_argument("--pdm-doc", type=Path, default=ROOT / "docs" / "pdm.md", help="doc whose marked section is replaced")
    args = parser.parse_args(argv)
    load = load_average()
    quiet = lambda _: None  # noqa: E731

    start = time.perf_counter()
    summary = generate(
        args.work / "data", "tiny", logs=args.logs, seed=args.seed, workers=args.workers, progress=False, test_logs=args.test_logs
    )
    seconds_generate = time.perf_counter() - start
    store = DatasetStore.open(args.work / "data")
    start = time.perf_counter()
    doc = curate(store, progress=False, announce=quiet)
    seconds_curate = time.perf_counter() - start
    start = time.perf_counter()
    settings = replace(pretraining("ego-mlp"), steps=args.mlp_steps, seed=args.seed)
    mlp = trainer("ego-mlp")(store, args.work / "ego-mlp", settings=settings, progress=False)
    seconds_train = time.perf_counter() - start
    planners = {
        "constant-velocity": "constant-velocity",
        "ego-mlp": str(args.work / "ego-mlp"),
        "rule-based": "rule-based",
        "expert": EXPERT,
    }
    results = {}
    start = time.perf_counter()
    for name, planner in planners.items():
        for split in ("test", "test" + UNCURATED):
            results[name, split] = evaluate(planner, store, args.work / "pdm" / split / name, split=split, progress=False, announce=quiet)
    seconds_evaluate = time.perf_counter() - start
    if not results["expert", "test"]["curated"]:
        raise SystemExit(f"the curation of {store.root} keeps no test window; generate more test logs")

    test = doc["splits"]["test"]
    all_ids = [e["id"] for e in store.entries("test") if e["kind"] == "scenario"]
    mixes = {
        "curated test": command_mix(store, test["kept_ids"]),
        "every test window": command_mix(store, all_ids),
        "train windows": command_mix(store, [e["id"] for e in store.entries("train")]),
    }
    curated_order = sorted(planners, key=lambda n: results[n, "test"]["pdms"])
    lines = [
        f"Dataset: `generate(..., logs={args.logs}, test_logs={args.test_logs}, seed={args.seed})` at the `tiny` preset "
        f"({summary['clips']} windows; windows per split {summary['splits']}; logs per split {summary['logs_per_split']}; "
        f"test windows every 12 keyframes, so no two share a keyframe). Curated by `adr1 curate` (NAVSIM's rule: keep a "
        "window when constant velocity scores PDMS < 0.8 and the expert >= 0.8). The ego-MLP trained "
        f"{args.mlp_steps} steps on the train split (final train L1 {mlp['final_loss']:.3f}).",
        "",
        "| split | windows (logs) | kept (logs) | dropped | extrapolable | expert fails | both |",
        "|---|---|---|---|---|---|---|",
    ]
    for split, info in doc["splits"].items():
        reasons = " | ".join(str(info["dropped_by_reason"][r]) for r in REASONS)
        lines.append(
            f"| {split} | {info['windows']} ({info['logs']}) | **{info['kept']}** ({info['kept_logs']}) | {info['dropped']} | "
            f"{reasons} | {info['dropped_for_both']} |"
        )
    lines += [
        "",
        "*extrapolable*: constant velocity scores ≥ 0.8; *expert fails*: the expert scores < 0.8 (a window can be "
        "dropped for both). Test windows kept, by the log's topology and long-tail family:",
        "",
        "| topology | windows | kept | share |",
        "|---|---|---|---|",
        *kept_by(store, doc, "topology"),
        "",
        "| long-tail family | windows | kept | share |",
        "|---|---|---|---|",
        *kept_by(store, doc, "long_tail"),
        "",
        "PDM score ×100 on the curated test split (NC … EP and collision % there too) and on every test window "
        "(uncurated), beside NAVSIM navtest's PDMS for the same kinds of rows:",
        "",
        planner_table(results, list(planners)),
    ]
    navtest_order = sorted(planners, key=NAVSIM_NAVTEST.__getitem__)
    lines += [
        "",
        f"Order on the curated split, worst to best: {' < '.join(ROWS[n].split(' (')[0] for n in curated_order)} "
        "(navtest: constant velocity < ego-status MLP < PDM-Closed < human). Intervals are 95 % bootstrap intervals "
        "resampled by log. Each step of navtest's order as a paired difference on the same windows (PDMS ×100):",
        "",
        paired_table(results, [(a, b) for b, a in pairwise(navtest_order)]),
        "",
        "Driving-command mix of the windows (NAVSIM's rule, share left / straight / right):",
        "",
        "| windows | left | straight | right |",
        "|---|---|---|---|",
    ]
    lines += [f"| {k} | {v['left']:.2f} | {v['straight']:.2f} | {v['right']:.2f} |" for k, v in mixes.items()]
    lines += [
        "",
        f"Time: generate {seconds_generate:.0f} s ({summary['new_logs']} logs simulated, {args.workers} workers), "
        f"curate {seconds_curate:.0f} s, "
        f"ego-MLP training {seconds_train:.0f} s, 8 evaluations {seconds_evaluate:.0f} s.",
    ]
    command = command_line(__file__, argv)
    text = "\n".join(
        [
            "# The curated PDM split",
            "",
            *lines,
            "",
            machine_line(load),
            "",
            *command_block(command),
            "",
        ]
    )
    print(text)
    write_report(args.report, text)
    section = "\n".join(["", f"Measured by `{command}` ({args.report.relative_to(ROOT).as_posix()} has the machine line).", "", *lines, ""])
    write_report(args.pdm_doc, splice(args.pdm_doc.read_text(encoding="utf-8"), MARKERS, section, str(args.pdm_doc)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
