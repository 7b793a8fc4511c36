"""``adr1 evaluate``: a planner's PDM score over the held-out scenarios of a dataset.

Each scenario is planned from its :class:`PlannerInput` (no future) — or its trajectory is
read from a file (:mod:`adr1.planning.submission`) — then scored against its true,
non-reactive future, and EP is normalised by the rule-based planner's masked
progress on the same scenario. Averages are over scenarios, as in NAVSIM, each with a 95 %
bootstrap interval resampled by log (:mod:`adr1.planning.pdm_summary`). A split name
without suffix is the split curated by NAVSIM's rule (:mod:`adr1.planning.curation`);
``test-uncurated`` (and so on) is every window of the split.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any
from collections.abc import Callable

import numpy as np
from tqdm import tqdm

from adr1.io.atomic import atomic_write_bytes
from adr1.data.store import DatasetStore
from adr1.planning.curation import parse_split, split_entries
from adr1.planning.interface import Planner, PlannerInput, check_trajectories
from adr1.planning.pdm import SUB_SCORES, PDMConfig, scene_progress, score_trajectories
from adr1.planning.pdm_summary import summarise
from adr1.planning.registry import planner_by_name
from adr1.planning.rule_based import RuleBasedPlanner
from adr1.planning.scene import PDMScene
from adr1.planning.submission import TrajectoryFile
from adr1.planning.tracking import TRACKER

EXPERT = "expert"
"""``--planner expert`` scores the logged expert trajectory: a reference row, not a planner (it sees the future)."""
RESULT_FILE = "pdm.json"


def scenario_split(store: DatasetStore, split: str, announce: Callable[[str], None] = print) -> str:
    """``split``, or ``val`` (announced) when ``split`` is ``test`` and holds no scenarios."""
    def count(name: str) -> int:
        return sum(1 for e in store.entries(name) if e["kind"] == "scenario")

    if count(split):
        return split
    if split == "test" and count("val"):
        announce(f"note: dataset {store.root} has no test scenarios; evaluating on the val split instead")
        return "val"
    raise ValueError(f"dataset {store.root}: split {split!r} holds no scenarios (splits: {store.splits()})")


def scoring_setup() -> tuple[PDMConfig, RuleBasedPlanner, dict[str, Any]]:
    """The scorer settings, EP's reference planner, and both as JSON (what ``pdm.json`` and ``curation.json`` record)."""
    config = PDMConfig()
    reference = RuleBasedPlanner(scorer=config)
    return config, reference, {"scorer": config.to_dict(), "reference_planner": {"name": reference.name, **reference.config.to_dict()}}


def evaluate(planner: str | Planner, store: DatasetStore, out_dir: str | os.PathLike[str], split: str = "test",
             batch_size: int = 16, progress: bool = True, announce: Callable[[str], None] = print) -> dict[str, Any]:
    """Score ``planner`` and write ``out_dir/pdm.json``; returns what it wrote.

    ``planner`` is a planner name, a checkpoint folder, ``expert`` (the logged expert
    trajectories) or a :class:`Planner` object — a :class:`~adr1.planning.submission.TrajectoryFile`
    for trajectories from a file, which must cover every scenario of the split; ``split`` one of
    :data:`~adr1.planning.curation.EVALUATION_SPLITS` (``test``: the curated test split).
    ``pdm.json`` holds only what the inputs determine (no timing), so the same evaluation gives
    the same bytes; the wall-clock time is passed to ``announce``.
    """
    if batch_size < 1:
        raise ValueError(f"--batch-size must be at least 1, got {batch_size}")
    store_split, curated = parse_split(split)
    used = scenario_split(store, store_split, announce)
    if isinstance(planner, str):
        planner_name = planner
        model = None if planner == EXPERT else planner_by_name(planner)
    else:
        planner_name, model = planner.name, planner
    config, reference, scoring = scoring_setup()
    same_as_reference = (isinstance(model, RuleBasedPlanner) and model.config == reference.config
                         and model.scorer == config)
    entries, curation = split_entries(store, used, curated, scoring, announce)
    if isinstance(model, TrajectoryFile):
        model.check_ids([e["id"] for e in entries], [e["id"] for e in store.entries() if e["kind"] == "scenario"])
    log_of = {e["id"]: str(e.get("log", e["id"])) for e in entries}
    per_scenario: dict[str, dict[str, Any]] = {}
    start = time.perf_counter()
    bar = tqdm(total=len(entries), desc=f"evaluate {planner_name}", unit="scenario", disable=not progress)
    for lo in range(0, len(entries), batch_size):
        scenarios = [store.load_scenario(e["id"]) for e in entries[lo:lo + batch_size]]
        inputs = [PlannerInput.from_scenario(s) for s in scenarios]
        if model is None:
            plans = np.stack([s.expert_trajectory for s in scenarios]).astype(np.float64)
        else:
            plans = check_trajectories(model.plan_batch(inputs), f"planner {planner_name}: plan_batch output")
            if plans.shape[0] != len(inputs):
                raise ValueError(f"planner {planner_name}: plan_batch returned {plans.shape[0]} trajectories for {len(inputs)} inputs")
        for scenario, inp, plan in zip(scenarios, inputs, plans):
            scene = PDMScene.from_scenario(scenario)
            ref_plan = plan if same_as_reference else reference.plan(inp)
            ref = scene_progress(scene, ref_plan, config)
            row = score_trajectories(scenario, plan, ref, config, scene).row(0)
            row["reference_progress_m"] = ref
            row["log"] = log_of[scenario.clip.id]
            per_scenario[scenario.clip.id] = row
            bar.update(1)
    bar.close()
    seconds = time.perf_counter() - start
    announce(f"evaluated {len(entries)} scenarios in {seconds:.1f} s ({len(entries) / max(seconds, 1e-9):.1f} scenarios/s)")
    summary = summarise(list(per_scenario.values()), f"evaluation of {planner_name} on {store.root}")
    result = {
        "planner": planner_name,
        "planner_class": "expert trajectory" if model is None else f"{type(model).__module__}.{type(model).__name__}",
        "dataset": str(Path(store.root).resolve()),
        "split": used,
        "requested_split": split,
        "curated": curation["curated"],
        "curation": curation,
        "scenarios": len(per_scenario),
        **summary,
        "config": {
            "scores": "sub-scores and pdms are means over scenarios in [0, 1]; collision_rate is a percentage; "
                      "intervals are 95 % bootstrap intervals resampled by log (collision as a share in [0, 1])",
            **scoring,
            "tracking": TRACKER,
            "batch_size": batch_size,
        },
        "per_scenario": per_scenario,
    }
    atomic_write_bytes(Path(out_dir) / RESULT_FILE, (json.dumps(result, indent=2, allow_nan=False) + "\n").encode("utf-8"))
    return result


def format_table(results: list[dict[str, Any]]) -> str:
    """A NAVSIM-style table (×100) of one or more ``evaluate`` results, PDMS with its 95 % log-bootstrap interval."""
    head = (f"{'planner':<28s}{'NC':>7s}{'DAC':>7s}{'TTC':>7s}{'C':>7s}{'EP':>7s}{'PDMS':>7s}{'95% CI':>14s}"
            f"{'coll.%':>8s}{'n':>6s}{'logs':>6s}")
    lines = [head, "-" * len(head)]
    for r in results:
        name = str(r["planner"])
        name = name if len(name) <= 27 else "…" + name[-26:]
        scores = "".join(f"{100 * r[k]:7.1f}" for k in SUB_SCORES)
        iv = r["intervals"]["pdms"]
        ci = "n/a" if iv["low"] is None else f"[{100 * iv['low']:.1f}, {100 * iv['high']:.1f}]"
        lines.append(f"{name:<28s}{scores}{ci:>14s}{r['collision_rate']:8.1f}{r['scenarios']:6d}{r['logs']:6d}")
    return "\n".join(lines)
