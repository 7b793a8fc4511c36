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

import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from adr1.data.kinds import no_scenarios_message
from adr1.data.store import DatasetStore
from adr1.planning.curation import parse_split, split_entries
from adr1.planning.evaluation_result import PDM_COLUMNS, PDMEvaluation, PDMSummary
from adr1.planning.interface import Planner, PlannerInput, check_trajectories
from adr1.planning.pdm import score_trajectories
from adr1.planning.pdm_summary import summarise
from adr1.planning.reference import ProgressReferences
from adr1.planning.registry import planner_by_name
from adr1.planning.scene import PDMScene
from adr1.planning.submission import TrajectoryFile
from adr1.planning.tracking import TRACKER
from adr1.table import Table
from adr1.train.device import DEFAULT_DEVICE, to_device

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
    raise ValueError(no_scenarios_message(store, [split]))


def evaluate(
    planner: str | Planner,
    store: DatasetStore,
    out_dir: str | os.PathLike[str],
    split: str = "test",
    batch_size: int = 16,
    progress: bool = True,
    announce: Callable[[str], None] = print,
    references: ProgressReferences | None = None,
    device: str = DEFAULT_DEVICE,
) -> dict[str, Any]:
    """Score ``planner`` and write ``out_dir/pdm.json``; returns what it wrote.

    ``planner`` is a planner name, a checkpoint folder, ``expert`` (the logged expert
    trajectories) or a :class:`Planner` object — a :class:`~adr1.planning.submission.TrajectoryFile`
    for trajectories from a file, which must cover every scenario of the split; ``split`` one of
    :data:`~adr1.planning.curation.EVALUATION_SPLITS` (``test``: the curated test split).
    ``pdm.json`` holds only what the inputs determine (no timing), so the same evaluation gives
    the same bytes; the wall-clock time is passed to ``announce``. ``references`` holds EP's
    reference of each scenario of ``store`` and takes those it computes: pass one object to
    every evaluation of the same scenarios so that each reference is planned once (default:
    a new :class:`~adr1.planning.reference.ProgressReferences` with the default settings). A learned planner
    named by its checkpoint plans on ``device`` (:func:`~adr1.train.device.to_device`).
    """
    if batch_size < 1:
        raise ValueError(f"--batch-size must be at least 1, got {batch_size}")
    store_split, curated = parse_split(split)
    used = scenario_split(store, store_split, announce)
    if isinstance(planner, str):
        planner_name = planner
        model = None if planner == EXPERT else to_device(planner_by_name(planner), device)
    else:
        planner_name, model = planner.name, planner
    references = ProgressReferences() if references is None else references
    config, scoring = references.config, references.scoring
    same_as_reference = references.plans_like(model)
    entries, curation = split_entries(store, used, curated, scoring, announce)
    if isinstance(model, TrajectoryFile):
        model.check_ids([e["id"] for e in entries], [e["id"] for e in store.entries() if e["kind"] == "scenario"])
    log_of = {e["id"]: str(e.get("log", e["id"])) for e in entries}
    per_scenario: dict[str, dict[str, Any]] = {}
    start = time.perf_counter()
    bar = tqdm(total=len(entries), desc=f"evaluate {planner_name}", unit="scenario", disable=not progress)
    for lo in range(0, len(entries), batch_size):
        scenarios = [store.load_scenario(e["id"]) for e in entries[lo : lo + batch_size]]
        inputs = [PlannerInput.from_scenario(s) for s in scenarios]
        if model is None:
            plans = np.stack([s.expert_trajectory for s in scenarios]).astype(np.float64)
        else:
            plans = check_trajectories(model.plan_batch(inputs), f"planner {planner_name}: plan_batch output")
            if plans.shape[0] != len(inputs):
                raise ValueError(f"planner {planner_name}: plan_batch returned {plans.shape[0]} trajectories for {len(inputs)} inputs")
        for scenario, plan in zip(scenarios, plans):
            scene = PDMScene.from_scenario(scenario)
            ref = references.of(scenario, scene, plan if same_as_reference else None)
            row = score_trajectories(scenario, plan, ref, config, scene).row(0)
            row["reference_progress_m"] = ref
            row["log"] = log_of[scenario.clip.id]
            per_scenario[scenario.clip.id] = row
            bar.update(1)
    bar.close()
    seconds = time.perf_counter() - start
    announce(f"evaluated {len(entries)} scenarios in {seconds:.1f} s ({len(entries) / max(seconds, 1e-9):.1f} scenarios/s)")
    summary = summarise(list(per_scenario.values()), f"evaluation of {planner_name} on {store.root}")
    result = PDMEvaluation(
        planner=planner_name,
        planner_class="expert trajectory" if model is None else f"{type(model).__module__}.{type(model).__name__}",
        dataset=str(Path(store.root).resolve()),
        split=used,
        requested_split=split,
        curated=curation["curated"],
        curation=curation,
        scenarios=len(per_scenario),
        summary=PDMSummary.from_dict(summary, f"evaluation of {planner_name}"),
        config={
            "scores": "sub-scores and pdms are means over scenarios in [0, 1]; collision_rate is a percentage; "
            "intervals are 95 % bootstrap intervals resampled by log (collision as a share in [0, 1])",
            **scoring,
            "tracking": TRACKER,
            "batch_size": batch_size,
        },
        per_scenario=per_scenario,
    )
    result.to_json(Path(out_dir) / RESULT_FILE)
    return result.to_dict()


def format_table(results: list[dict[str, Any]]) -> str:
    """A NAVSIM-style text table (×100) of one or more ``evaluate`` results, PDMS with its 95 % log-bootstrap interval."""
    return Table.of({str(r["planner"]): r for r in results}, PDM_COLUMNS, "planner").to_text()
