"""The two counterfactual dataset stores: the training pool and the Risk Foreseeing Benchmark.

``synthesize(data, out, ...)`` reads a source store of safe clips (Scenarios from
``adr1 generate`` or Clips from the Occ3D importer) and writes

* ``out/train`` — the counterfactual training pool: failure clips (kind ``clip``, split
  ``train``) made from source clips of the source store's ``train`` split;
* ``out/rfb`` — the Risk Foreseeing Benchmark: failure clips made from source clips of the
  held-out ``val`` and ``test`` splits, plus every safe source clip they were made from
  (failure ``none``), each keeping its source split.

Source clips are grouped by log (manifest key ``log``; a clip without one is its own log).
The two groups must not share a log, so the benchmark's logs are disjoint from the training
pool's and — since the world model trains on the source store's ``train`` split — from
everything the world model sees.

Filling a pool: source clips are visited in a seeded order; each visit makes at most one
clip, of the failure mode furthest below its quota (dynamic / static / off-road, paper
40 / 30 / 30 %), trying the next mode if that search fails. If the sources run out, further
passes allow a second and third clip of a different mode from the same source. A source clip
whose own future already shows a failure is skipped. Every clip depends only on
``(seed, source id, mode)``, so a rerun with the same arguments resumes an interrupted run and
writes identical files; growing ``--train-clips`` or ``--rfb-clips`` extends a pool.

Manifest lines of failure clips carry ``log``, ``source_id``, ``role`` (failure / safe),
``planned_frame`` (k* as a clip frame index), ``target_label``, ``agent_id``,
``offroad_frame`` (first off-road frame or -1) and the candidates rejected before it
(``rejected``, ``limit_violations``), so the summary of a resumed run counts them too. The
summary stored in ``dataset.json`` holds only what the pool is (recomputed on every run, the
same for a resumed run as for an uninterrupted one); this run's new clips and timings
(:data:`RUN_KEYS`) are returned and printed, not stored.
"""

from __future__ import annotations

import os
import time
from collections import Counter, defaultdict
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from adr1.counterfactual.config import FAILURE_MODES, PAPER_MIX, SynthesisConfig, check_mix, quotas
from adr1.counterfactual.decompose import decompose
from adr1.counterfactual.synthesize import STEPS, Attempt, StepTimer, counterfactual_id, synthesize_clip
from adr1.counterfactual.verify import REJECTION_REASONS, failure_frames
from adr1.data.clip import Clip
from adr1.data.store import SPLITS, DatasetStore, StoreError
from adr1.occupancy.ego import NAVSIM_EGO, EgoSpec
from adr1.occupancy.grid import grid_preset

POOLS: tuple[str, ...] = ("train", "rfb")
DEFAULT_SPLITS: dict[str, tuple[str, ...]] = {"train": ("train",), "rfb": ("val", "test")}
"""Source splits each pool draws from: training pool from train, the benchmark from the held-out splits."""
PAPER_TRAIN_CLIPS = 1800
PAPER_RFB_CLIPS = 450
_POOL_CODE = {"train": 1, "rfb": 2}
RUN_KEYS: tuple[str, ...] = ("new_clips", "seconds", "clips_per_second", "step_seconds", "step_share")
"""Summary keys that describe one run rather than the pool: returned by :func:`synthesize`, not stored."""
PathLike = str | os.PathLike[str]


def log_of(entry: dict[str, Any]) -> str:
    """The source log of a manifest entry (its ``log`` key, else its own id)."""
    return str(entry.get("log", entry["id"]))


def source_groups(store: DatasetStore, splits: dict[str, tuple[str, ...]] = DEFAULT_SPLITS) -> dict[str, list[dict[str, Any]]]:
    """The safe source entries of each pool, checked to come from disjoint logs."""
    for pool, names in splits.items():
        unknown = [s for s in names if s not in SPLITS]
        if unknown:
            raise ValueError(f"pool {pool}: unknown source splits {unknown}; choose from {SPLITS}")
    if set(splits["train"]) & set(splits["rfb"]):
        raise ValueError(
            f"the training pool and the RFB draw on the same source splits {sorted(set(splits['train']) & set(splits['rfb']))}"
        )
    groups = {pool: [e for e in store.entries(failure="none") if e["split"] in splits[pool]] for pool in POOLS}
    shared = {log_of(e) for e in groups["train"]} & {log_of(e) for e in groups["rfb"]}
    if shared:
        raise StoreError(
            f"source store {store.root}: logs {sorted(shared)[:5]} appear in both the training splits "
            f"{splits['train']} and the held-out splits {splits['rfb']}; the pools would not be disjoint"
        )
    return groups


def _settings(
    pool: str,
    store: DatasetStore,
    seed: int,
    mix: tuple[float, float, float],
    config: SynthesisConfig,
    splits: tuple[str, ...],
    spec: EgoSpec,
) -> dict[str, Any]:
    return {
        "synthesizer": "adr1.counterfactual",
        "pool": pool,
        "seed": seed,
        "mix": dict(zip(FAILURE_MODES, mix)),
        "config": config.to_dict(),
        "ego": spec.to_dict(),
        "source_name": store.name,
        "source_splits": list(splits),
    }


def _open_pool(root: Path, source: DatasetStore, settings: dict[str, Any]) -> DatasetStore:
    """Create the pool store, or reopen it to resume if it was made with the same settings."""
    name = f"counterfactual-{settings['pool']}"
    if (root / "dataset.json").is_file():
        store = DatasetStore.open(root, writable=True)
        try:
            store.grid.require_same(source.grid, f"pool {root} (dataset.json) against source {source.root}")
            if store.config.get("settings") != settings:
                raise StoreError(
                    f"{root}: was synthesised with different settings ({root / 'dataset.json'} key 'config.settings');"
                    " rerun with the same seed, mix and config, or choose a new --out"
                )
        except BaseException:
            store.close()
            raise
        return store
    return DatasetStore.create(root, source.grid, name, {"settings": settings, "source_path": str(Path(source.root).resolve())})


def _by_deficit(quota: dict[str, int], counts: Counter[str]) -> list[str]:
    """Modes still below quota, furthest below first (ties in mix order)."""
    open_modes = [m for m in FAILURE_MODES if counts[m] < quota[m]]
    return sorted(open_modes, key=lambda m: (-(quota[m] - counts[m]) / quota[m], FAILURE_MODES.index(m)))


class _PoolFiller:
    """Fills one pool store; holds its running counts (see the module docstring for the policy)."""

    def __init__(
        self,
        pool: str,
        store: DatasetStore,
        source: DatasetStore,
        entries: list[dict[str, Any]],
        total: int,
        mix: tuple[float, float, float],
        seed: int,
        config: SynthesisConfig,
        spec: EgoSpec,
        progress: bool,
    ) -> None:
        self.pool, self.store, self.source, self.total = pool, store, source, total
        self.seed, self.config, self.spec = seed, config, spec
        self.quota = quotas(total, mix)
        order = sorted(entries, key=lambda e: e["id"])
        perm = np.random.default_rng([seed, _POOL_CODE[pool]]).permutation(len(order))
        self.order = [order[int(i)] for i in perm]
        self.counts: Counter[str] = Counter()
        self.rejected: Counter[str] = Counter()
        self.limits: Counter[str] = Counter()
        self.tried: dict[str, set[str]] = defaultdict(set)
        self.used: set[str] = set()
        self.unsafe: set[str] = set()
        self.lead_in = 0
        self.candidates = 0
        self.new = 0
        self.stored = {e["id"]: e for e in store.entries()}
        self.timer = StepTimer()
        self.bar = tqdm(total=total, desc=f"synthesize {pool}", unit="clip", disable=not progress)

    def done(self) -> bool:
        return all(self.counts[m] >= self.quota[m] for m in FAILURE_MODES)

    def run(self) -> dict[str, Any]:
        start = time.perf_counter()
        for _ in FAILURE_MODES:
            for entry in self.order:
                if self.done():
                    break
                self._visit(entry)
        self.bar.close()
        return self._summary(time.perf_counter() - start)

    def _accept(self, entry: dict[str, Any], mode: str, stored: dict[str, Any]) -> None:
        self.counts[mode] += 1
        self.used.add(entry["id"])
        self.rejected.update(stored.get("rejected", {}))
        self.limits.update(stored.get("limit_violations", {}))
        self.candidates += int(stored.get("candidates_tried", 0))
        self.lead_in += int("offroad-lead-in" in stored.get("tags", ()))
        self.bar.update(1)
        self.bar.set_postfix({m[:3]: self.counts[m] for m in FAILURE_MODES}, refresh=False)

    def _visit(self, entry: dict[str, Any]) -> None:
        """One visit of a source clip: at most one new clip, of the most-needed mode that succeeds."""
        sid = entry["id"]
        if sid in self.unsafe:
            return
        source: Clip | None = None
        decomposition = None
        for mode in _by_deficit(self.quota, self.counts):
            if mode in self.tried[sid]:
                continue
            self.tried[sid].add(mode)
            cid = counterfactual_id(sid, mode)
            if cid in self.stored:
                self._add_safe(entry, source)
                self._accept(entry, mode, self.stored[cid])
                return
            if source is None:
                with self.timer("load"):
                    source = self.source.load_clip(sid)
                if not failure_frames(source, self.config.offroad_threshold, self.spec).safe:
                    self.unsafe.add(sid)
                    return
                with self.timer("decompose"):
                    decomposition = decompose(source)
            attempt = synthesize_clip(source, mode, self.seed, self.config, self.spec, self.timer, decomposition)
            if attempt.clip is None:
                self.rejected.update(attempt.rejections)
                self.limits.update(attempt.limit_violations)
                self.candidates += attempt.candidates_tried
                continue
            with self.timer("write"):
                stored = self.store.add(attempt.clip, self._split(entry), self._extra(entry, attempt))
                self._add_safe(entry, source)
            self.new += 1
            self._accept(entry, mode, stored)
            return

    def _split(self, entry: dict[str, Any]) -> str:
        return "train" if self.pool == "train" else entry["split"]

    def _add_safe(self, entry: dict[str, Any], source: Clip | None) -> None:
        """RFB only: store the safe source clip beside its failure clips (once)."""
        if self.pool != "rfb" or self.store.has(entry["id"]):
            return
        clip = source if source is not None else self.source.load_clip(entry["id"])
        self.store.add(clip, entry["split"], {"log": log_of(entry), "role": "safe", "source_id": entry["id"]})

    def _extra(self, entry: dict[str, Any], attempt: Attempt) -> dict[str, Any]:
        assert attempt.target is not None and attempt.frames is not None and attempt.clip is not None
        h = attempt.clip.history
        return {
            "log": log_of(entry),
            "role": "failure",
            "source_id": entry["id"],
            "planned_frame": h - 1 + attempt.target.impact_frame,
            "target_label": attempt.target.label,
            "agent_id": attempt.target.agent_id,
            "offroad_frame": -1 if attempt.frames.offroad is None else attempt.frames.offroad,
            "rejected": dict(sorted(attempt.rejections.items())),
            "limit_violations": dict(sorted(attempt.limit_violations.items())),
            "candidates_tried": attempt.candidates_tried,
        }

    def _summary(self, seconds: float) -> dict[str, Any]:
        accepted = sum(self.counts.values())
        steps = {s: round(self.timer.seconds.get(s, 0.0), 3) for s in STEPS}
        timed = sum(steps.values())
        logs = {log_of(e) for e in self.order if e["id"] in self.used}
        summary = {
            "pool": self.pool,
            "requested": self.total,
            "quota": dict(self.quota),
            "accepted": {m: self.counts[m] for m in FAILURE_MODES},
            "accepted_total": accepted,
            "mix": {m: round(self.counts[m] / accepted, 4) if accepted else 0.0 for m in FAILURE_MODES},
            "shortfall": {m: self.quota[m] - self.counts[m] for m in FAILURE_MODES if self.counts[m] < self.quota[m]},
            "rejected": {r: int(self.rejected.get(r, 0)) for r in REJECTION_REASONS},
            "limit_violations": dict(sorted(self.limits.items())),
            "candidates_tried": self.candidates,
            "collisions_with_offroad_lead_in": self.lead_in,
            "sources": {"available": len(self.order), "used": len(self.used), "skipped_unsafe": len(self.unsafe), "logs_used": len(logs)},
            "new_clips": self.new,
            "seconds": round(seconds, 2),
            "clips_per_second": round(self.new / seconds, 3) if seconds > 0 and self.new else None,
            "step_seconds": steps,
            "step_share": {s: round(v / timed, 4) if timed else 0.0 for s, v in steps.items()},
        }
        if self.pool == "rfb":
            summary["safe_clips"] = len(self.store.entries(failure="none"))
        return summary


def synthesize(
    data: PathLike,
    out: PathLike,
    train_clips: int = PAPER_TRAIN_CLIPS,
    rfb_clips: int = PAPER_RFB_CLIPS,
    seed: int = 0,
    mix: tuple[float, float, float] = PAPER_MIX,
    config: SynthesisConfig = SynthesisConfig(),
    preset: str | None = None,
    splits: dict[str, tuple[str, ...]] = DEFAULT_SPLITS,
    progress: bool = True,
    spec: EgoSpec = NAVSIM_EGO,
) -> dict[str, dict[str, Any]]:
    """Write (or resume) ``out/train`` and ``out/rfb`` from the source store ``data``; returns each pool's summary.

    ``preset`` (optional) is the grid preset the source must be on. A pool of size 0 is not written.
    """
    mix = check_mix(mix)
    if seed < 0:
        raise ValueError(f"--seed must be >= 0, got {seed}")
    if train_clips == 0 and rfb_clips == 0:
        raise ValueError("--train-clips and --rfb-clips are both 0: nothing to synthesise")
    source = DatasetStore.open(data)
    if preset is not None:
        grid_preset(preset).require_same(source.grid, f"source store {data} (dataset.json)")
    if not source.entries():
        raise StoreError(f"source store {data}: holds no clips ({source.root / 'manifest.jsonl'} is empty)")
    groups = source_groups(source, splits)
    sizes = {"train": train_clips, "rfb": rfb_clips}
    for pool in POOLS:
        if sizes[pool] < 0:
            raise ValueError(f"--{pool}-clips must be >= 0, got {sizes[pool]}")
        if sizes[pool] > 0 and not groups[pool]:
            raise StoreError(
                f"source store {data}: no safe clips in splits {splits[pool]} for the {pool} pool (splits present: {source.splits()})"
            )
    summaries: dict[str, dict[str, Any]] = {}
    for pool in POOLS:
        if sizes[pool] == 0:
            continue
        settings = _settings(pool, source, seed, mix, config, splits[pool], spec)
        with _open_pool(Path(out) / pool, source, settings) as store:
            summary = _PoolFiller(pool, store, source, groups[pool], sizes[pool], mix, seed, config, spec, progress).run()
            store.update_summary({k: v for k, v in summary.items() if k not in RUN_KEYS})
        summaries[pool] = summary
    return summaries


def format_summary(summary: dict[str, Any], root: PathLike) -> str:
    """A human-readable summary of one pool."""
    acc, quota = summary["accepted"], summary["quota"]
    lines = [
        f"pool {summary['pool']} ({root}): {summary['accepted_total']} of {summary['requested']} counterfactual clips"
        f" ({summary['new_clips']} new in {summary['seconds']} s"
        + (f", {summary['clips_per_second']} clips/s)" if summary["clips_per_second"] else ")"),
        "  accepted: "
        + ", ".join(f"{m} {acc[m]}/{quota[m]}" for m in FAILURE_MODES)
        + "   mix: "
        + ", ".join(f"{m} {100 * summary['mix'][m]:.1f} %" for m in FAILURE_MODES),
        "  rejected candidates: "
        + ", ".join(f"{r} {n}" for r, n in summary["rejected"].items())
        + f" (of {summary['candidates_tried']} candidates tried; no_target counts searches without any candidate)",
        "  limit violations: " + (", ".join(f"{k} {v}" for k, v in summary["limit_violations"].items()) or "none"),
        f"  collisions with an off-road lead-in: {summary['collisions_with_offroad_lead_in']}",
        "  sources: " + ", ".join(f"{k} {v}" for k, v in summary["sources"].items()),
    ]
    if "safe_clips" in summary:
        lines.append(f"  safe source clips stored beside the failures: {summary['safe_clips']}")
    timed = summary["step_share"]
    lines.append("  time share: " + ", ".join(f"{s} {100 * v:.1f} %" for s, v in timed.items()))
    if summary["shortfall"]:
        lines.append(
            "  WARNING: sources ran out before the quota of "
            + ", ".join(f"{m} (short by {n})" for m, n in summary["shortfall"].items())
            + "; use a larger source store"
        )
    return "\n".join(lines)
