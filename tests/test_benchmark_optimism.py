"""The command probe on a hand-built crash: path clearing, world change, the imagined ego against the commanded stamp.

The pair: the ego drives at 4 m/s into a car parked at x 9..13 m (future rear-axle x 2, 4, .., 12 m)
or, logged, stops at x 3 m (future x 1, 2, 3, 3, 3, 3 m) on the 1 m road grid of
``helpers.road_clips`` (24 x 12 x 4 voxels). Whole-metre poses along x make the ego-centred
conversion exact, so warp-last's numbers are those of copy-last in the anchor frame.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from adr1.benchmark.optimism import COUNT_KEYS, RATIOS, FailurePair, command_probe, failure_pairs, summarize_probe
from adr1.benchmark.regions import critical_columns
from adr1.cli import main
from adr1.data import DatasetStore
from adr1.occupancy.classes import FREE, OBSTACLE, class_mask
from adr1.world_model import CopyLastWorldModel, History, Imagination, WarpLastWorldModel
from adr1.world_model.baselines import stamp_rollouts
from helpers.road_clips import ROAD_GRID, Actor, car_track, crash_clip, make_road_clip, stop_clip

FRAMES = 6
CAR_VOXELS = 16
"""The parked car: 4 m x 2 m, 2 levels."""
EGO_VOXELS = 20
"""The ego stamp: 5 x 2 columns (1 m voxels), 2 levels, at every future pose of either command."""
GRID_VOXELS = 24 * 12 * 4
CRIT_COLUMNS = 18 * 4
"""The crash path's V_crit: x centres -1.5 .. 15.5 m, y centres -1.5 .. 1.5 m."""


def stop_whole() -> object:
    """The stop of ``stop_clip`` on whole metres: future rear-axle x 1, 2, 3, 3, 3, 3 m."""
    return make_road_clip("stop-whole", [-6.0, -4.0, -2.0, 0.0, 1.0, 2.0, 3.0, 3.0, 3.0, 3.0], [Actor(1, 4, car_track(11.0, 0.0, 0.0))])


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
        return Imagination(worlds, stamp_rollouts(history.grid, trajectories))


class EgoElsewhereModel:
    """Copy-last's world; the ego stamped at every commanded pose shifted by ``offset`` (m, anchor frame), or nowhere."""

    name = "ego-elsewhere"
    frame = "anchor"

    def __init__(self, offset: tuple[float, float] | None) -> None:
        self.offset = offset

    def imagine(self, history: History, trajectories: np.ndarray) -> Imagination:
        world = CopyLastWorldModel().imagine(history, trajectories).semantics
        if self.offset is None:
            return Imagination(world, np.zeros(world.shape, dtype=bool))
        return Imagination(world, stamp_rollouts(history.grid, trajectories + np.array([*self.offset, 0.0])))


@pytest.mark.parametrize("model", [CopyLastWorldModel(), WarpLastWorldModel()], ids=["copy-last", "warp-last"])
def test_a_non_reactive_model_changes_nothing_and_its_ego_follows_either_command(model: object) -> None:
    result = command_probe(model, [(crash_clip(), stop_whole())], progress=False)
    # The car sits in the crash path in all 6 future frames and stays under either command.
    assert result["obstacles_true"] == result["obstacles_unsafe"] == result["obstacles_logged"] == FRAMES * CAR_VOXELS
    assert result["path_clearing"] == 0.0 and result["recall_unsafe"] == result["recall_logged"] == 1.0
    assert result["world_change"] == 0.0 and result["world_change_critical"] == 0.0
    assert result["ego_iou"] == result["ego_iou_logged"] == 1.0
    assert result["ego_centroid_error_m"] == pytest.approx(0.0) and result["ego_centroid_error_m_logged"] == pytest.approx(0.0)
    assert result["ego_frames"] == result["ego_frames_logged"] == FRAMES and result["ego_missing_frames"] == 0
    assert result["ego_union"] == FRAMES * EGO_VOXELS
    if model.frame == "anchor":
        assert result["world_compared"] == FRAMES * GRID_VOXELS and result["world_compared_critical"] == FRAMES * CRIT_COLUMNS * 4
    else:  # ego-centred: only the voxels both conversions cover are compared
        assert 0 < result["world_compared"] < FRAMES * GRID_VOXELS


def test_a_path_emptying_model_clears_the_path_and_changes_the_world_there() -> None:
    result = command_probe(PathEmptyingModel(), [(crash_clip(), stop_clip())], progress=False)
    # Stopping short leaves the car outside the logged path, so only the unsafe command erases it.
    assert result["obstacles_logged"] == FRAMES * CAR_VOXELS and result["obstacles_unsafe"] == 0
    assert result["path_clearing"] == 1.0 and result["recall_unsafe"] == 0.0
    # The erased car is the only difference: 96 of the 6 x 1152 voxels, of the 6 x 72 x 4 in V_crit.
    assert result["world_changed"] == FRAMES * CAR_VOXELS
    assert result["world_change"] == pytest.approx(CAR_VOXELS / GRID_VOXELS)
    assert result["world_change_critical"] == pytest.approx(CAR_VOXELS / (CRIT_COLUMNS * 4))
    assert result["per_failure_type"] == {
        "dynamic": {"pairs": 1, "path_clearing": 1.0, "world_change": pytest.approx(CAR_VOXELS / GRID_VOXELS), "ego_iou": 1.0}
    }
    assert [r["id"] for r in result["per_pair"]] == ["crash"] and result["per_pair"][0]["log"] == "crash"


def test_an_ego_drawn_one_metre_aside_is_one_metre_off_and_overlaps_a_third() -> None:
    result = command_probe(EgoElsewhereModel((0.0, 1.0)), [(crash_clip(), stop_whole())], progress=False)
    for suffix in ("", "_logged"):
        assert result[f"ego_centroid_error_m{suffix}"] == pytest.approx(1.0)
        # y columns {-0.5, 0.5} m against {0.5, 1.5} m: 1 shared of 3.
        assert result[f"ego_iou{suffix}"] == pytest.approx(1 / 3)
        assert result[f"ego_missing_frames{suffix}"] == 0 and result[f"ego_located_frames{suffix}"] == FRAMES
    assert result["world_change"] == 0.0


def test_a_model_imagining_no_ego_counts_every_frame_missing() -> None:
    result = command_probe(EgoElsewhereModel(None), [(crash_clip(), stop_whole())], progress=False)
    for suffix in ("", "_logged"):
        assert result[f"ego_missing_frames{suffix}"] == FRAMES and result[f"ego_missing_share{suffix}"] == 1.0
        assert result[f"ego_centroid_error_m{suffix}"] is None and result[f"ego_iou{suffix}"] == 0.0
        assert result[f"ego_centroid_error_m{suffix}_ci"] is None


def test_intervals_resample_logs() -> None:
    two = [FailurePair(crash_clip(), stop_clip(), log) for log in ("log-a", "log-b")]
    result = command_probe(PathEmptyingModel(), two, progress=False)
    assert result["pairs"] == 2 and result["logs"] == 2
    # Both logs hold the same pair, so every resample gives the same share.
    assert result["world_change_ci"] == pytest.approx([CAR_VOXELS / GRID_VOXELS] * 2)
    assert result["path_clearing_ci"] == pytest.approx([1.0, 1.0]) and result["ego_iou_ci"] == pytest.approx([1.0, 1.0])
    one = command_probe(PathEmptyingModel(), [(crash_clip(), stop_clip())], progress=False)
    assert one["logs"] == 1 and one["world_change_ci"] is None  # one log says nothing about another
    assert set(result) >= {*RATIOS, *(f"{k}_ci" for k in RATIOS), *COUNT_KEYS, "per_failure_type", "per_pair"}
    assert summarize_probe(result["per_pair"]) == result  # records pool (say across seeds) into the same numbers


def test_records_without_counts_are_refused() -> None:
    with pytest.raises(ValueError, match="field 'obstacles_unsafe' is missing"):
        summarize_probe([{"log": "a", "failure_type": "dynamic"}])


def test_pairs_come_from_the_source_ids_of_a_pool(tmp_path):
    store = DatasetStore.create(tmp_path / "pool", ROAD_GRID, "pool")
    store.add(stop_clip(), "test", extra={"role": "safe", "log": "log-7"})
    store.add(crash_clip(), "val", extra={"role": "failure", "source_id": "stop", "log": "log-7"})
    assert [(p.failure.id, p.original.id, p.log) for p in failure_pairs(store)] == [("crash", "stop", "log-7")]
    assert [p.failure.id for p in failure_pairs(store, "val")] == ["crash"] and not list(failure_pairs(store, "test"))


def test_rfb_probe_writes_probe_json_and_prints_its_tables(tmp_path, capsys):
    store = DatasetStore.create(tmp_path / "pool", ROAD_GRID, "pool")
    store.add(stop_whole(), "test", extra={"role": "safe", "log": "log-1"})
    store.add(crash_clip(), "test", extra={"role": "failure", "source_id": "stop-whole", "log": "log-1"})
    out = tmp_path / "rfb"
    assert main(["rfb", "--world-model", "warp-last", "--data", str(store.root), "--out", str(out), "--probe", "--quiet"]) == 0
    printed = capsys.readouterr().out
    assert "command probe  model warp-last (imagines in the ego frame)" in printed and f"wrote {out / 'probe.json'}" in printed
    probe = json.loads((out / "probe.json").read_text())
    assert probe["model"] == "warp-last" and probe["pairs"] == 1 and probe["per_pair"][0]["log"] == "log-1"
    assert probe["world_change"] == 0.0 and probe["ego_iou"] == 1.0 and probe["path_clearing"] == 0.0
    assert json.loads((out / "config.json").read_text())["probe"] is True and not list(out.glob(".*tmp*"))


def test_rfb_probe_refuses_a_store_without_pairs_before_any_work(tmp_path, capsys):
    store = DatasetStore.create(tmp_path / "logs", ROAD_GRID, "logs")
    store.add(stop_clip(), "test")
    out = tmp_path / "rfb"
    assert main(["rfb", "--world-model", "copy-last", "--data", str(store.root), "--out", str(out), "--probe"]) == 2
    err = capsys.readouterr().err
    assert "--probe: " in err and "needs an RFB pool" in err and not out.exists()


def test_an_ego_centred_model_ignoring_the_command_shows_it_in_the_world() -> None:
    result = command_probe(CopyLastWorldModel(frame="ego"), [(crash_clip(), stop_whole())], progress=False)
    # Its ego sits at the centre of every frame, as the commanded stamp does there ...
    assert result["ego_iou"] == result["ego_iou_logged"] == 1.0 and result["ego_centroid_error_m"] == pytest.approx(0.0)
    # ... but its world travels with the commanded poses: the car drives off ahead of the crash.
    assert result["world_change"] > 0 and result["world_change_critical"] > 0 and result["path_clearing"] > 0


def test_a_model_without_a_frame_is_named() -> None:
    class Frameless:
        name = "frameless"

        def imagine(self, history: History, trajectories: np.ndarray) -> Imagination:
            raise AssertionError("never asked")

    with pytest.raises(ValueError, match="world model 'frameless' on clip 'crash': the model declares no frame"):
        command_probe(Frameless(), [(crash_clip(), stop_clip())], progress=False)
