"""Path clearing: a model that ignores the command clears nothing, one that empties the commanded path clears all."""

from __future__ import annotations

import numpy as np

from adr1.benchmark.optimism import failure_pairs, path_clearing
from adr1.benchmark.regions import critical_columns
from adr1.data import DatasetStore
from adr1.occupancy.classes import FREE, OBSTACLE, class_mask
from adr1.world_model import CopyLastWorldModel, History, Imagination
from helpers.road_clips import ROAD_GRID, crash_clip, stop_clip


class PathEmptyingModel:
    """Copies the last history frame, then frees every obstacle voxel inside each commanded trajectory's V_crit."""

    name = "path-emptying"
    frame = "anchor"

    def imagine(self, history: History, trajectories: np.ndarray) -> Imagination:
        worlds = np.repeat(history.semantics[-1][None, None], trajectories.shape[0], 0).repeat(trajectories.shape[1], 1)
        obstacle = class_mask(OBSTACLE)
        for g, trajectory in enumerate(trajectories):
            columns = critical_columns(history.grid, trajectory)
            path = worlds[g][:, columns]
            path[obstacle[path]] = FREE
            worlds[g][:, columns] = path
        return Imagination(worlds, np.zeros(worlds.shape, dtype=bool))


def test_copy_last_clears_nothing_and_a_path_emptying_model_clears_everything():
    pairs = [(crash_clip(), stop_clip())]
    ignoring = path_clearing(CopyLastWorldModel(), pairs, progress=False)
    # The parked car (4 m x 2 m, 2 levels = 16 voxels) sits in the crash path in all 6 future frames,
    # and copy-last keeps it under either command.
    assert ignoring["obstacles_true"] == ignoring["obstacles_unsafe"] == ignoring["obstacles_logged"] == 6 * 16
    assert ignoring["path_clearing"] == 0.0 and ignoring["recall_unsafe"] == ignoring["recall_logged"] == 1.0
    emptying = path_clearing(PathEmptyingModel(), pairs, progress=False)
    # Stopping short leaves the car outside the logged path, so only the unsafe command erases it.
    assert emptying["obstacles_logged"] == 96 and emptying["obstacles_unsafe"] == 0
    assert emptying["path_clearing"] == 1.0 and emptying["recall_unsafe"] == 0.0
    assert emptying["per_failure_type"] == {"dynamic": {"pairs": 1, "path_clearing": 1.0}}


def test_pairs_come_from_the_source_ids_of_a_pool(tmp_path):
    store = DatasetStore.create(tmp_path / "pool", ROAD_GRID, "pool")
    store.add(stop_clip(), "test", extra={"role": "safe"})
    store.add(crash_clip(), "test", extra={"role": "failure", "source_id": "stop"})
    assert [(f.id, o.id) for f, o in failure_pairs(store)] == [("crash", "stop")]
