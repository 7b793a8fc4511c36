"""Does a world model clear the path it is told to drive? A direct measure of optimistic hallucination.

f-IoU says how well a model imagines the obstacles in an unsafe path; it does not say whether
what it misses is missed *because* of the command. This measurement asks that directly. For each
failure clip of an RFB pool whose safe original is in the pool too (the same history), the model
imagines the future twice from the failure clip's history, in one call: under the failure's
unsafe trajectory and under the original's logged one. Inside the unsafe trajectory's V_crit
(the f-IoU region: the ego footprint swept along it, dilated by 1 m, all heights; future frames
1..F, anchor frame: an ego-centred model's imagination is converted into it) it counts the obstacle voxels
(any class but free and ground) each imagination holds, and the true ones.

``path_clearing = 1 - Σ obstacles(unsafe command) / Σ obstacles(logged command)``: the share of the
obstacles the model itself puts in the unsafe path when told to keep to the logged one that
vanish once it is told to drive there. 0 for any model that ignores the command (copy-last,
constant velocity, the oracle's non-reactive world); 1 for one that empties every path it is
given; negative when the unsafe command makes it imagine more obstacles there.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator

import numpy as np
from tqdm import tqdm

from adr1.benchmark.metrics import OBSTACLE_TABLE
from adr1.benchmark.regions import CRITICAL_MARGIN_M, critical_columns
from adr1.data.clip import Clip
from adr1.data.store import DatasetStore
from adr1.occupancy.ego import NAVSIM_EGO, EgoSpec
from adr1.world_model.frames import imagine_in_frame
from adr1.world_model.protocol import History, WorldModel


def failure_pairs(store: DatasetStore) -> Iterator[tuple[Clip, Clip]]:
    """``(failure clip, its safe original)`` for every failure clip of ``store`` whose ``source_id`` the store holds."""
    for entry in store.entries():
        if entry.get("role") == "failure" and store.has(entry.get("source_id", "")):
            yield store.load_clip(entry["id"]), store.load_clip(entry["source_id"])


def _share(part: int, whole: int) -> float | None:
    return None if whole == 0 else part / whole


def path_clearing(
    model: WorldModel,
    pairs: Iterable[tuple[Clip, Clip]],
    spec: EgoSpec = NAVSIM_EGO,
    margin: float = CRITICAL_MARGIN_M,
    progress: bool = True,
) -> dict[str, object]:
    """Imagine each failure clip under its unsafe and its original's logged trajectory and count obstacles in V_crit.

    Returns ``pairs``, ``path_clearing`` (``None`` when the logged command leaves no obstacle
    in any unsafe path), the voxel counts ``obstacles_unsafe``, ``obstacles_logged`` and
    ``obstacles_true`` (the failure clip's truth), ``recall_unsafe`` / ``recall_logged`` (share of the
    true obstacle voxels imagined under each command) and ``per_failure_type``
    (``{type: {"pairs", "path_clearing"}}``).
    """
    totals = {"unsafe": 0, "logged": 0, "true": 0, "hit_unsafe": 0, "hit_logged": 0}
    per_type: dict[str, dict[str, int]] = {}
    count = 0
    for failure, original in tqdm(pairs, desc=f"path clearing {getattr(model, 'name', '')}", unit="pair", disable=not progress):
        h = failure.history
        if original.ego_poses.shape != failure.ego_poses.shape:
            raise ValueError(f"path clearing: clip {failure.id!r} and its original {original.id!r} differ in length")
        trajectories = np.stack([failure.ego_poses[h:], original.ego_poses[h:]]).astype(np.float64)
        imagined = imagine_in_frame(model, History.from_clip(failure), trajectories, "anchor").semantics
        columns = critical_columns(failure.grid, trajectories[0], None, spec, margin)
        unsafe, logged = (OBSTACLE_TABLE[imagined[g][:, columns]] for g in (0, 1))
        truth = OBSTACLE_TABLE[failure.semantics[h:][:, columns]]
        counts = {
            "unsafe": int(unsafe.sum()),
            "logged": int(logged.sum()),
            "true": int(truth.sum()),
            "hit_unsafe": int((unsafe & truth).sum()),
            "hit_logged": int((logged & truth).sum()),
        }
        for key, value in counts.items():
            totals[key] += value
        kind = per_type.setdefault(failure.failure_type, {"pairs": 0, "unsafe": 0, "logged": 0})
        kind["pairs"] += 1
        kind["unsafe"] += counts["unsafe"]
        kind["logged"] += counts["logged"]
        count += 1
    clearing = _share(totals["logged"] - totals["unsafe"], totals["logged"])
    return {
        "pairs": count,
        "path_clearing": clearing,
        "obstacles_unsafe": totals["unsafe"],
        "obstacles_logged": totals["logged"],
        "obstacles_true": totals["true"],
        "recall_unsafe": _share(totals["hit_unsafe"], totals["true"]),
        "recall_logged": _share(totals["hit_logged"], totals["true"]),
        "per_failure_type": {
            k: {"pairs": v["pairs"], "path_clearing": _share(v["logged"] - v["unsafe"], v["logged"])} for k, v in sorted(per_type.items())
        },
    }
