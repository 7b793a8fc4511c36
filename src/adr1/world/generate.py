"""``adr1 generate``: simulate procedural logs and store their windows as Scenarios.

Each log ``i`` of a run with seed ``S`` is drawn from ``SeedSequence([S, i, attempt])`` and
is therefore independent of every other log, of the number of worker processes and of
interruptions: a rerun with the same arguments skips logs already stored and writes the
same bytes for the rest; the summary in ``dataset.json`` is recomputed from the manifest, so
it too is the same. Splits are assigned per log (never per window), 80/10/10; on top of
those, ``test_logs`` held-out logs (drawn from ``SeedSequence([S, HELD_OUT, j, attempt])``)
go to the test split. Every test log is cut at ``test_stride`` keyframes (default 12, 6 s), so
that its windows share no keyframe; train and val logs at ``stride``.
"""

from __future__ import annotations

import os
import time
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import shapely
from tqdm import tqdm

from adr1.data.clip import HISTORY, PLAN_POSES
from adr1.data.parallel import ordered_map
from adr1.data.store import DatasetStore, write_item
from adr1.data.store_summary import CLASS_COUNTS_KEY, class_fractions, current_frame_counts, stored_class_counts
from adr1.occupancy.grid import GridSpec, grid_preset
from adr1.train.run import require_same_run
from adr1.world.clips import anchor_keyframes, anchors_for, clip_id, cut_scenario, lane_polygons
from adr1.world.simulate import ExpertFailure, Log, WorldConfig, log_duration_steps, simulate_log

MAX_ATTEMPTS = 8
"""Draws per log before giving up (a draw is discarded when the expert's drive is unsafe)."""
SPLIT_BLOCK = 10
"""Logs are split in blocks of ten consecutive indices: eight train, one val, one test."""
TEST_STRIDE = HISTORY + PLAN_POSES
"""Keyframes between test-window anchors: a window spans keyframes a-3 .. a+8, so at 12 (6 s) no two share a keyframe."""
HELD_OUT = 0x7E57
"""Entropy word that sets the held-out test logs' seeds apart from the block logs' ones."""


def log_name(seed: int, index: int) -> str:
    """Stored name of log ``index`` of a run with ``seed``."""
    return f"s{seed}-log{index:05d}"


def held_out_name(seed: int, index: int) -> str:
    """Stored name of held-out test log ``index`` of a run with ``seed``."""
    return f"s{seed}-test{index:05d}"


def planned_logs(seed: int, logs: int, test_logs: int) -> list[tuple[str, str, tuple[int, ...]]]:
    """``(name, split, entropy)`` of every log of a run: ``logs`` block logs, then ``test_logs`` held-out test logs."""
    return [(log_name(seed, i), log_split(seed, i), (seed, i)) for i in range(logs)] + [
        (held_out_name(seed, j), "test", (seed, HELD_OUT, j)) for j in range(test_logs)
    ]


def log_split(seed: int, index: int) -> str:
    """The split of a log: 80 / 10 / 10 % exactly over every block of ten logs.

    In each block of ``SPLIT_BLOCK`` consecutive log indices, a draw seeded by ``(seed,
    block)`` puts one val and one test log among the block's first three, so any run of three
    or more logs has all three splits; a log's split never depends on how many logs are asked
    for, so extending a dataset keeps the splits of the logs it already has.
    """
    block, offset = divmod(index, SPLIT_BLOCK)
    val, test = np.random.default_rng([seed, block, 7]).permutation(3)[:2]
    return "val" if offset == val else "test" if offset == test else "train"


def expected_ids(name: str, config: WorldConfig, stride: int) -> list[str]:
    """Ids of every window log ``name`` yields when cut every ``stride`` keyframes (known without simulating it)."""
    return [clip_id(name, a) for a in anchors_for(log_duration_steps(config.duration), stride)]


def simulate_drawn_log(name: str, entropy: tuple[int, ...], config: WorldConfig) -> tuple[Log, int, int]:
    """``(log, its seed, draws)``: the first safe drive of ``SeedSequence([*entropy, attempt])``, attempt = 0, 1, ..."""
    for attempt in range(MAX_ATTEMPTS):
        log_seed = int(np.random.SeedSequence([*entropy, attempt]).generate_state(1)[0])
        try:
            return simulate_log(log_seed, config), log_seed, attempt + 1
        except ExpertFailure:
            continue
    raise RuntimeError(f"log {name}: the expert failed in {MAX_ATTEMPTS} draws; this is a bug in the world")


def _one_log(job: tuple[str, GridSpec, str, str, tuple[int, ...], WorldConfig, int]) -> dict[str, Any]:
    root, grid, name, split, entropy, config, stride = job
    log, log_seed, attempts = simulate_drawn_log(name, entropy, config)
    lanes = lane_polygons(log)
    tree = shapely.STRtree([p.polygon for p in log.scenery.prisms]) if log.scenery.prisms else None
    extra = {
        "log": name,
        "log_seed": log_seed,
        "topology": log.topology,
        "long_tail": log.families[0] if log.families else "none",
        "rejected_draws": attempts - 1,
    }
    entries = []
    for a in anchor_keyframes(log, stride):
        scenario = cut_scenario(log, name, a, grid, lanes, tree)
        entries.append(write_item(root, grid, scenario, split, {**extra, CLASS_COUNTS_KEY: current_frame_counts(scenario.clip)}))
    return {"entries": entries}


def _open_store(root: Path, grid: GridSpec, preset: str, run_config: dict[str, Any]) -> DatasetStore:
    """The dataset at ``root`` opened for writing: created, or reopened if made with the same settings."""
    if not (root / "dataset.json").exists():
        return DatasetStore.create(root, grid, f"procedural-{preset}", run_config)
    store = DatasetStore.open(root, writable=True)
    try:
        grid.require_same(store.grid, f"dataset {root}")
        # the number of logs may grow between runs; everything else must match
        require_same_run(store.config, run_config, root / "dataset.json", "a dataset")
    except BaseException:
        store.close()
        raise
    return store


def generate(
    out: str | os.PathLike[str],
    preset: str,
    logs: int,
    seed: int,
    workers: int | None = None,
    stride: int = 2,
    config: WorldConfig = WorldConfig(),
    progress: bool = True,
    test_logs: int = 0,
    test_stride: int = TEST_STRIDE,
) -> dict[str, Any]:
    """Generate (or resume) a procedural dataset at ``out``; returns the run summary.

    The summary stored in ``dataset.json`` describes the whole dataset (recomputed from the
    manifest); the returned one adds this run's ``new_logs``, ``new_clips`` and timing.

    ``logs`` block logs are split 8 / 1 / 1 (train / val / test) per block of ten and
    ``test_logs`` more go to the test split; test logs are cut every ``test_stride``
    keyframes, the others every ``stride``.
    """
    if logs < 1:
        raise ValueError(f"--logs must be at least 1, got {logs}")
    if test_logs < 0:
        raise ValueError(f"--test-logs must be at least 0, got {test_logs}")
    for flag, value in (("--stride", stride), ("--test-stride", test_stride)):
        if value < 1:
            raise ValueError(f"{flag} must be at least 1, got {value}")
    grid = grid_preset(preset)
    run_config = {
        "generator": "adr1.world",
        "preset": preset,
        "seed": seed,
        "stride": stride,
        "test_stride": test_stride,
        "world": config.to_dict(),
    }
    root = Path(out)
    with _open_store(root, grid, preset, run_config) as store:
        jobs = []
        for name, split, entropy in planned_logs(seed, logs, test_logs):
            log_stride = test_stride if split == "test" else stride
            if not all(store.has(x) for x in expected_ids(name, config, log_stride)):
                jobs.append((str(root), grid, name, split, entropy, config, log_stride))
        workers = max(1, min(workers or os.cpu_count() or 1, len(jobs) or 1))
        start = time.perf_counter()
        new_clips = 0
        bar = tqdm(total=len(jobs), desc=f"generate {preset}", unit="log", disable=not progress)
        for result in ordered_map(_one_log, jobs, workers):
            for entry in result["entries"]:
                new_clips += not store.has(entry["id"])
                store.commit(entry)
            bar.update(1)
            bar.set_postfix(clips=len(store.entries()))
        bar.close()
        seconds = time.perf_counter() - start
        per_log = {e["log"]: e for e in store.entries()}.values()
        hist = stored_class_counts(store)
        stored = {
            "logs": len(per_log),
            "clips": len(store.entries()),
            "splits": store.splits(),
            "logs_per_split": dict(Counter(e["split"] for e in per_log)),
            "rejected_expert_draws": sum(e["rejected_draws"] for e in per_log),
            "topologies": dict(sorted(Counter(e["topology"] for e in per_log).items())),
            "long_tail": dict(sorted(Counter(e["long_tail"] for e in per_log).items())),
            "class_counts_current_frame": hist.tolist(),
            "class_fractions_current_frame": class_fractions(hist),
        }
        store.update_summary(stored)
        return {
            **stored,
            "new_logs": len(jobs),
            "new_clips": new_clips,
            "seconds": round(seconds, 2),
            "clips_per_second": round(new_clips / seconds, 3) if seconds > 0 and new_clips else None,
        }


def format_summary(summary: dict[str, Any], root: str | os.PathLike[str]) -> str:
    """A human-readable summary of a generation run."""
    lines = [
        f"dataset {root}: {summary['clips']} windows from {summary['logs']} logs ({summary['new_clips']} new from"
        f" {summary['new_logs']} logs simulated in {summary['seconds']} s)",
        "splits: " + ", ".join(f"{k} {v}" for k, v in summary["splits"].items()),
        "logs per split: " + ", ".join(f"{k} {summary['logs_per_split'].get(k, 0)}" for k in summary["splits"]),
        f"expert draws rejected: {summary['rejected_expert_draws']}",
    ]
    if summary["topologies"]:
        lines.append("topologies (logs): " + ", ".join(f"{k} {v}" for k, v in summary["topologies"].items()))
        lines.append("long-tail events (logs): " + ", ".join(f"{k} {v}" for k, v in summary["long_tail"].items()))
    if summary["class_fractions_current_frame"]:
        lines.append("class histogram of current frames, % of voxels:")
        fr = summary["class_fractions_current_frame"]
        lines.extend(f"  {name:<22s}{100 * v:8.3f}" for name, v in fr.items() if v > 0)
    return "\n".join(lines)
