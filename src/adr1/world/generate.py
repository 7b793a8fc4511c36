"""``adr1 generate``: simulate procedural logs and store their windows as Scenarios.

Each log ``i`` of a run with seed ``S`` is drawn from ``SeedSequence([S, i, attempt])`` and
is therefore independent of every other log, of the number of worker processes and of
interruptions: a rerun with the same arguments skips logs already stored and writes the
same bytes for the rest. Splits are assigned per log (never per window), 80/10/10.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import time
from collections import Counter
from dataclasses import asdict
from pathlib import Path
from typing import Any, Iterator

import numpy as np
import shapely
from tqdm import tqdm

from adr1.data.store import DatasetStore, write_item
from adr1.occupancy.classes import CLASS_NAMES, NUM_CLASSES
from adr1.occupancy.grid import GridSpec, grid_preset
from adr1.world.clips import anchor_keyframes, clip_id, cut_scenario, lane_polygons
from adr1.world.simulate import ExpertFailure, WorldConfig, simulate_log

MAX_ATTEMPTS = 8
"""Draws per log before giving up (a draw is discarded when the expert's drive is unsafe)."""
SPLIT_FRACTIONS = (("train", 0.8), ("val", 0.1), ("test", 0.1))


def log_name(seed: int, index: int) -> str:
    """Stored name of log ``index`` of a run with ``seed``."""
    return f"s{seed}-log{index:05d}"


def log_split(seed: int, index: int) -> str:
    """The split of a log, a deterministic function of ``(seed, index)``."""
    u = np.random.default_rng([seed, index, 7]).random()
    edge = 0.0
    for name, frac in SPLIT_FRACTIONS:
        edge += frac
        if u < edge:
            return name
    return SPLIT_FRACTIONS[-1][0]


def expected_ids(seed: int, index: int, config: WorldConfig, stride: int) -> list[str]:
    """Ids of every window a log yields (known without simulating it)."""
    n_kf = int(round(config.duration / 0.5))
    anchors = range(3, n_kf - 8 + 1, stride)
    return [clip_id(log_name(seed, index), a) for a in anchors]


def _one_log(job: tuple[str, GridSpec, int, int, WorldConfig, int]) -> dict[str, Any]:
    root, grid, seed, index, config, stride = job
    attempts = 0
    for attempt in range(MAX_ATTEMPTS):
        attempts += 1
        log_seed = int(np.random.SeedSequence([seed, index, attempt]).generate_state(1)[0])
        try:
            log = simulate_log(log_seed, config)
            break
        except ExpertFailure:
            continue
    else:
        raise RuntimeError(f"log {index}: the expert failed in {MAX_ATTEMPTS} draws; this is a bug in the world")
    name = log_name(seed, index)
    split = log_split(seed, index)
    lanes = lane_polygons(log)
    tree = shapely.STRtree([p.polygon for p in log.scenery.prisms]) if log.scenery.prisms else None
    entries, hist = [], np.zeros(NUM_CLASSES, dtype=np.int64)
    for a in anchor_keyframes(log, stride):
        scenario = cut_scenario(log, name, a, grid, lanes, tree)
        clip = scenario.clip
        hist += np.bincount(clip.semantics[clip.history - 1].ravel(), minlength=NUM_CLASSES)
        entries.append(write_item(root, grid, scenario, split, {"log": name, "log_seed": log_seed}))
    return {"entries": entries, "rejected_draws": attempts - 1, "topology": log.topology, "families": log.families,
            "histogram": hist, "actors": int(log.actor_ids.size)}


def _pool_map(jobs: list, workers: int) -> Iterator[dict[str, Any]]:
    if workers <= 1:
        yield from map(_one_log, jobs)
        return
    ctx = mp.get_context("fork" if "fork" in mp.get_all_start_methods() else "spawn")
    with ctx.Pool(workers) as pool:
        yield from pool.imap(_one_log, jobs)


def generate(out: str | os.PathLike[str], preset: str, logs: int, seed: int, workers: int | None = None, stride: int = 2,
             config: WorldConfig = WorldConfig(), progress: bool = True) -> dict[str, Any]:
    """Generate (or resume) a procedural dataset at ``out``; returns the run summary."""
    if logs < 1:
        raise ValueError(f"--logs must be at least 1, got {logs}")
    if stride < 1:
        raise ValueError(f"--stride must be at least 1, got {stride}")
    grid = grid_preset(preset)
    run_config = {"generator": "adr1.world", "preset": preset, "logs": logs, "seed": seed, "stride": stride,
                  "world": {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(config).items()}}
    root = Path(out)
    store = DatasetStore.open(root) if (root / "dataset.json").exists() else DatasetStore.create(root, grid, f"procedural-{preset}", run_config)
    grid.require_same(store.grid, f"dataset {root}")
    pending = [i for i in range(logs) if not all(store.has(x) for x in expected_ids(seed, i, config, stride))]
    workers = max(1, min(workers or os.cpu_count() or 1, len(pending) or 1))
    jobs = [(str(root), grid, seed, i, config, stride) for i in pending]
    start = time.perf_counter()
    topologies, families = Counter(), Counter()
    hist = np.zeros(NUM_CLASSES, dtype=np.int64)
    rejected, new_clips = 0, 0
    bar = tqdm(total=len(jobs), desc=f"generate {preset}", unit="log", disable=not progress)
    for result in _pool_map(jobs, workers):
        for entry in result["entries"]:
            store.commit(entry)
        new_clips += len(result["entries"])
        rejected += result["rejected_draws"]
        topologies[result["topology"]] += 1
        families.update(result["families"] or ["none"])
        hist += result["histogram"]
        bar.update(1)
        bar.set_postfix(clips=len(store.entries()))
    bar.close()
    seconds = time.perf_counter() - start
    summary = {
        "logs": logs, "clips": len(store.entries()), "splits": store.splits(), "new_logs": len(jobs), "new_clips": new_clips,
        "seconds": round(seconds, 2), "clips_per_second": round(new_clips / seconds, 3) if seconds > 0 and new_clips else None,
        "rejected_expert_draws": rejected, "topologies": dict(topologies), "long_tail": dict(families),
        "class_fractions_current_frame": {CLASS_NAMES[c]: float(hist[c] / hist.sum()) for c in range(NUM_CLASSES)} if hist.sum() else {},
    }
    store.update_summary(summary)
    return summary


def format_summary(summary: dict[str, Any], root: str | os.PathLike[str]) -> str:
    """A human-readable summary of a generation run."""
    lines = [f"dataset {root}: {summary['clips']} windows ({summary['new_clips']} new from {summary['new_logs']} logs"
             f" in {summary['seconds']} s)",
             "splits: " + ", ".join(f"{k} {v}" for k, v in summary["splits"].items()),
             f"expert draws rejected: {summary['rejected_expert_draws']}"]
    if summary["topologies"]:
        lines.append("topologies (new logs): " + ", ".join(f"{k} {v}" for k, v in sorted(summary["topologies"].items())))
        lines.append("long-tail (new logs): " + ", ".join(f"{k} {v}" for k, v in sorted(summary["long_tail"].items())))
    if summary["class_fractions_current_frame"]:
        lines.append("class histogram of current frames (new logs), % of voxels:")
        fr = summary["class_fractions_current_frame"]
        lines.extend(f"  {name:<22s}{100 * v:8.3f}" for name, v in fr.items() if v > 0)
    return "\n".join(lines)
