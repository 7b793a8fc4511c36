"""Where an RFB run spends its time, per clip, for each non-learned world model.

For the first ``--clips`` clips of a dataset store, one process times every stage of
:func:`adr1.benchmark.run_rfb`'s loop: loading the clip (the baseline every ratio is
against), cutting its :class:`History`, ``imagine`` (G = 1), the reward call that gives the
risk score, and the metric update (G-IoU, f-IoU, DAF, forecasting, risk). Each figure is the
median over the clips of one stage's time. Run from the repository root, on a store made by
``adr1 generate``:

    python benchmarks/rfb_speed.py --data /tmp/rfb_src --out docs/benchmarks/rfb.md
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

import numpy as np

from adr1.benchmark import RFBConfig, RFBMetrics
from adr1.data import DatasetStore
from adr1.reward import compute_rewards
from adr1.world_model import History, check_imagination, world_model_by_name
from report import command_line, load_average, machine_line, report_text, write_report

MODELS = ("copy-last", "constant-velocity", "oracle")
STAGES = ("load clip", "history", "imagine", "reward", "metrics")
Result = TypeVar("Result")


def time_stages(store: DatasetStore, model_name: str, ids: list[str]) -> dict[str, float]:
    """Median milliseconds per clip of each stage of the RFB loop."""
    model = world_model_by_name(model_name, data=store)
    config = RFBConfig(frame="anchor")  # the loop below times the anchor-frame path: no frame conversion
    metrics = RFBMetrics(config)
    times: dict[str, list[float]] = {s: [] for s in STAGES}

    def timed(stage: str, fn: Callable[[], Result]) -> Result:
        start = time.perf_counter()
        out = fn()
        times[stage].append(1e3 * (time.perf_counter() - start))
        return out

    for clip_id in ids:
        clip = timed("load clip", lambda: store.load_clip(clip_id))
        trajectories = clip.ego_poses[clip.history :].astype(np.float64)[None]
        history = timed("history", lambda: History.from_clip(clip))
        imagination = timed("imagine", lambda: model.imagine(history, trajectories))
        check_imagination(imagination, clip.grid, trajectories, model_name)
        reward = timed(
            "reward", lambda: compute_rewards(imagination.semantics, trajectories, clip.grid, clip.route, clip.speed_limit, config.reward)
        )
        timed("metrics", lambda: metrics.update(clip, imagination.semantics[0], trajectories[0], float(reward.safety_penalty[0])))
    return {s: statistics.median(v) for s, v in times.items()}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, required=True, help="dataset store folder")
    parser.add_argument("--clips", type=int, default=60, help="clips timed per model (the first ones of the store)")
    parser.add_argument("--out", type=Path, default=None, help="write the table and the command to this markdown file")
    args = parser.parse_args(argv)

    load_before = load_average()
    store = DatasetStore.open(args.data)
    ids = [e["id"] for e in store.entries()][: args.clips]
    if not ids:
        print(f"{args.data}: no clips", file=sys.stderr)
        return 1
    header = (
        "| model | " + " | ".join(f"{s} (ms)" for s in STAGES) + " | total (ms) | " + " | ".join(f"{s} / load" for s in STAGES[1:]) + " |"
    )
    rows = [header, "|" + "---|" * (2 * len(STAGES) + 1)]
    for name in MODELS:
        t = time_stages(store, name, ids)
        rows.append(
            f"| {name} | "
            + " | ".join(f"{t[s]:.1f}" for s in STAGES)
            + f" | {sum(t.values()):.1f} | "
            + " | ".join(f"{t[s] / t['load clip']:.2f}x" for s in STAGES[1:])
            + " |"
        )
    table = "\n".join(rows)
    print(table)
    if args.out is not None:
        body = [
            f"The RFB loop's stages timed on the first {len(ids)} clips of `{args.data}` (dataset `{store.name}`,"
            f" {', '.join(f'{k} {v}' for k, v in store.config.items() if not isinstance(v, dict))};"
            f" grid {store.grid.describe()}), G = 1, one process; each figure is the median over the clips."
            " Ratios are against loading the clip from its compressed `.npz` (measured in the same loop)."
            " The oracle's `imagine` loads the clip a second time to read its true future.",
            "",
            table,
        ]
        write_report(
            args.out, report_text("RFB speed: where the time per clip goes", body, machine_line(load_before), command_line(__file__, argv))
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
