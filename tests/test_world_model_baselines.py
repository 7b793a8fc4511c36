"""The world-model protocol (History, Imagination, validation, registry, frames) and the reference models."""

from __future__ import annotations

from dataclasses import fields, replace
from pathlib import Path

import numpy as np
import pytest

from adr1.benchmark import DynamicAgentFidelity, FailureIoU, SemanticIoU, critical_columns
from adr1.data import AgentTable, Clip, DatasetStore
from adr1.occupancy import FREE, OBSTACLE, GridMismatchError, GridSpec, class_mask, stamp_ego
from adr1.world_model import (
    ConstantVelocityWorldModel,
    CopyLastWorldModel,
    History,
    Imagination,
    OracleWorldModel,
    WarpLastWorldModel,
    WorldModel,
    check_imagination,
    check_trajectories,
    imagination_in_frame,
    imagine_in_frame,
    load_world_model,
    occupancy_velocities,
    world_model_by_name,
    world_model_names,
)
from helpers.road_clips import HISTORY, ROAD_GRID, Actor, T, car_track, crash_clip, make_road_clip, passing_clip, stop_clip


def _future(clip: Clip, g: int = 1) -> np.ndarray:
    return np.repeat(clip.ego_poses[clip.history :].astype(np.float64)[None], g, axis=0)


def _scores(clip: Clip, model: WorldModel) -> tuple[float | None, float | None, float | None]:
    """G-IoU, f-IoU and DAF of one clip under its own future trajectory."""
    h = clip.history
    traj = _future(clip)
    imagined = model.imagine(History.from_clip(clip), traj).semantics[0]
    g, f, d = SemanticIoU(), FailureIoU(), DynamicAgentFidelity()
    g.update(imagined, clip.semantics[h:])
    f.update(imagined, clip.semantics[h:], clip.grid, traj[0], clip.ego_poses[h - 1])
    d.update(imagined, clip.instances[h:], clip.agents, range(h, clip.num_frames), clip.grid)
    return g.result(), f.result(), d.result()


# -- History ---------------------------------------------------------------------------------


def test_history_holds_only_the_past_as_read_only_copies() -> None:
    clip = passing_clip()
    history = History.from_clip(clip)
    assert history.num_frames == HISTORY
    for f in fields(History):
        value = getattr(history, f.name)
        if isinstance(value, np.ndarray):
            assert not value.flags.writeable, f.name
            assert not np.shares_memory(value, getattr(clip, f.name)), f.name
            if value.ndim and f.name != "route":
                assert value.shape[0] == HISTORY, f.name
    for name in AgentTable.FIELDS:
        assert not getattr(history.agents, name).flags.writeable
    assert history.agents.frame.max() == HISTORY - 1 and len(history.agents) == HISTORY
    np.testing.assert_array_equal(history.semantics, clip.semantics[:HISTORY])
    assert not any(hasattr(history, name) for name in ("failure", "tags", "future"))
    with pytest.raises(ValueError, match="read-only"):
        history.semantics[0, 0, 0, 0] = 4
    with pytest.raises(AttributeError):
        history.semantics = clip.semantics  # type: ignore[misc]


# -- validation ------------------------------------------------------------------------------


def test_check_trajectories_names_what_is_wrong() -> None:
    good = np.zeros((2, 6, 3))
    assert check_trajectories(good, horizon=6).dtype == np.float64
    bad = good.copy()
    bad[1, 4, 2] = np.nan
    with pytest.raises(ValueError, match="NaN or infinite value at trajectory 1, pose 4, component yaw"):
        check_trajectories(bad)
    bad[1, 4, 2] = np.inf
    with pytest.raises(ValueError, match="NaN or infinite"):
        check_trajectories(bad)
    with pytest.raises(ValueError, match=r"shape \[G, F, 3\].*\[6, 3\]"):
        check_trajectories(np.zeros((6, 3)))
    with pytest.raises(ValueError, match=r"\[2, 6, 2\]"):
        check_trajectories(np.zeros((2, 6, 2)))
    with pytest.raises(ValueError, match="F = 5 poses per trajectory, expected 6"):
        check_trajectories(np.zeros((1, 5, 3)), horizon=6)
    with pytest.raises(ValueError, match="float array"):
        check_trajectories(np.array([[["a", "b", "c"]]]))


def test_models_refuse_nan_trajectories() -> None:
    clip = passing_clip()
    history = History.from_clip(clip)
    traj = _future(clip)
    traj[0, 2, 0] = np.nan
    for model in (CopyLastWorldModel(), WarpLastWorldModel(), ConstantVelocityWorldModel(), OracleWorldModel({clip.id: clip})):
        with pytest.raises(ValueError, match="NaN"):
            model.imagine(history.in_frame(model.frame), traj)


def test_models_refuse_a_history_in_the_other_frame() -> None:
    clip = passing_clip()
    with pytest.raises(ValueError, match="history is in the anchor frame but this model imagines in the ego frame"):
        WarpLastWorldModel().imagine(History.from_clip(clip), _future(clip))
    with pytest.raises(ValueError, match="history is in the ego frame"):
        CopyLastWorldModel().imagine(History.from_clip(clip, frame="ego"), _future(clip))


def test_imagination_and_its_check_refuse_mismatches() -> None:
    sem = np.full((2, 6, *ROAD_GRID.shape), FREE, np.uint8)
    ego = np.zeros(sem.shape, bool)
    with pytest.raises(ValueError, match=r"Imagination\.ego"):
        Imagination(sem, ego[:1])
    with pytest.raises(ValueError, match="uint8"):
        Imagination(sem.astype(np.int64), ego)
    with pytest.raises(ValueError, match="out of range"):
        Imagination(np.full_like(sem, 18), ego)
    with pytest.raises(ValueError, match="probabilities"):
        Imagination(sem, ego, probabilities=np.zeros((2, 6, 17, *ROAD_GRID.shape), np.float32))
    imagination = Imagination(sem, ego, probabilities=np.zeros((2, 6, 18, *ROAD_GRID.shape), np.float32))
    assert imagination.num_rollouts == 2 and imagination.horizon == 6
    check_imagination(imagination, ROAD_GRID, np.zeros((2, 6, 3)), "test")
    with pytest.raises(ValueError, match="imagined 2 futures for G = 3"):
        check_imagination(imagination, ROAD_GRID, np.zeros((3, 6, 3)), "test")
    with pytest.raises(ValueError, match="imagined 6 frames for trajectories of F = 5"):
        check_imagination(imagination, ROAD_GRID, np.zeros((2, 5, 3)), "test")
    other = GridSpec(shape=(24, 12, 8), voxel=(1.0, 1.0, 0.5), range_min=(-8.0, -6.0, -1.6))
    with pytest.raises(GridMismatchError, match="does not match grid"):
        check_imagination(imagination, other, np.zeros((2, 6, 3)), "test")
    with pytest.raises(TypeError, match="must return an Imagination"):
        check_imagination(sem, ROAD_GRID, np.zeros((2, 6, 3)), "test")  # type: ignore[arg-type]


# -- baselines -------------------------------------------------------------------------------


def test_copy_last_repeats_t_and_stamps_each_trajectory() -> None:
    clip = passing_clip()
    traj = np.stack([_future(clip)[0], _future(clip)[0] + np.array([1.0, 0.0, 0.0])])
    out = CopyLastWorldModel().imagine(History.from_clip(clip), traj)
    assert out.semantics.shape == (2, 6, *ROAD_GRID.shape) and out.probabilities is None
    for g in range(2):
        for k in range(6):
            np.testing.assert_array_equal(out.semantics[g, k], clip.semantics[HISTORY - 1])
        np.testing.assert_array_equal(out.ego[g], stamp_ego(ROAD_GRID, traj[g]))
    assert not np.array_equal(out.ego[0], out.ego[1])


def test_constant_velocity_moves_agents_rigidly_and_keeps_the_scene() -> None:
    clip = passing_clip()  # car id 7 at 2 m/s along +x: 1 voxel per 0.5 s frame
    out = ConstantVelocityWorldModel().imagine(History.from_clip(clip), _future(clip))
    last = clip.semantics[HISTORY - 1]
    car_now = np.argwhere(clip.instances[HISTORY - 1] == 7)
    for k in range(6):
        moved = np.argwhere(out.semantics[0, k] == 4)
        np.testing.assert_array_equal(moved, car_now + np.array([k + 1, 0, 0]))
        # here the future truth is exactly constant velocity
        np.testing.assert_array_equal(out.semantics[0, k], clip.semantics[HISTORY + k])
        rest = (last != 4) & (out.semantics[0, k] != 4)
        np.testing.assert_array_equal(out.semantics[0, k][rest], last[rest])
    np.testing.assert_array_equal(out.ego[0], stamp_ego(ROAD_GRID, _future(clip)[0]))


def test_constant_velocity_estimates_velocities_on_the_occupancy_not_the_table() -> None:
    clip = passing_clip()
    stripped = replace(clip, agents=AgentTable.empty())
    history = History.from_clip(stripped)
    # centroids -6, -5, -4, -3 m at 0.5 s steps: 2 m/s
    np.testing.assert_allclose(occupancy_velocities(history, np.array([7])), [[2.0, 0.0]])
    wrong = replace(clip, agents=replace(clip.agents, velocity=np.zeros_like(clip.agents.velocity)))
    with_table = ConstantVelocityWorldModel().imagine(History.from_clip(wrong), _future(clip))
    without = ConstantVelocityWorldModel().imagine(history, _future(clip))
    np.testing.assert_array_equal(with_table.semantics, without.semantics)
    np.testing.assert_array_equal(without.semantics[0], clip.semantics[HISTORY:])
    parked = History.from_clip(crash_clip())
    np.testing.assert_allclose(occupancy_velocities(parked, np.array([1, 99])), np.zeros((2, 2)))


def test_copy_last_ego_centred_does_not_compensate_the_ego_motion() -> None:
    clip = crash_clip()  # the ego drives 2 m per frame towards a parked car
    out = CopyLastWorldModel(frame="ego").imagine(History.from_clip(clip, frame="ego"), _future(clip))
    at_origin = stamp_ego(ROAD_GRID, np.zeros((1, 3)))[0]
    for k in range(6):
        np.testing.assert_array_equal(out.semantics[0, k], clip.semantics[HISTORY - 1])
        np.testing.assert_array_equal(out.ego[0, k], at_origin)


def test_warp_last_moves_the_static_world_by_the_commanded_motion() -> None:
    clip = crash_clip()
    traj = _future(clip)
    out = WarpLastWorldModel().imagine(History.from_clip(clip, frame="ego"), traj)
    last = clip.semantics[HISTORY - 1]
    for k, x in enumerate(traj[0, :, 0]):
        shift = int(x)  # 2, 4, .. 12 m = voxels
        np.testing.assert_array_equal(out.semantics[0, k, : 24 - shift], last[shift:])
        assert (out.semantics[0, k, 24 - shift :] == FREE).all()  # beyond the grid at t: not imagined
    # for a parked car and a static road, warp-last seen ego-centred is the truth seen ego-centred
    truth = imagination_in_frame(OracleWorldModel({clip.id: clip}).imagine(History.from_clip(clip), traj), ROAD_GRID, traj, "anchor", "ego")
    np.testing.assert_array_equal(out.semantics, truth.semantics)
    # read in the anchor frame it is the last frame again, but for the strip behind the commanded pose
    anchor = imagine_in_frame(WarpLastWorldModel(), History.from_clip(clip), traj, "anchor")
    for k in range(6):
        shift = int(traj[0, k, 0])
        np.testing.assert_array_equal(anchor.semantics[0, k, shift:], last[shift:])
        assert (anchor.semantics[0, k, :shift] == FREE).all()


def test_constant_velocity_drops_voxels_leaving_the_grid() -> None:
    fast = make_road_clip("fast", [0.0] * T, [Actor(3, 4, car_track(-6.0, -3.5, 8.0))])  # 4 m per frame
    out = ConstantVelocityWorldModel().imagine(History.from_clip(fast), _future(fast))
    counts = [int(np.count_nonzero(out.semantics[0, k] == 4)) for k in range(6)]
    assert counts == [16, 16, 0, 0, 0, 0]  # the box spans x 4..8 at t: 8..12, 12..16, then off the grid


def test_constant_velocity_beats_copy_last_on_daf_for_a_moving_agent() -> None:
    clip = passing_clip()
    _, _, daf_copy = _scores(clip, CopyLastWorldModel())
    _, _, daf_cv = _scores(clip, ConstantVelocityWorldModel())
    assert daf_cv == pytest.approx(100.0)
    # copy-last leaves the car where it is at t while its true box moves on by 1 m per frame
    assert daf_copy is not None and daf_copy < daf_cv


def _clip_with_obstacles_ahead(store: DatasetStore) -> Clip:
    """The first clip with obstacle voxels in V_crit and agents in its future."""
    for entry in store.entries():
        clip = store.load_clip(entry["id"])
        h = clip.history
        columns = critical_columns(clip.grid, clip.ego_poses[h:], clip.ego_poses[h - 1])
        if class_mask(OBSTACLE)[clip.semantics[h:, columns]].any() and (clip.instances[h:] > 0).any():
            return clip
    pytest.fail("no clip of the tiny dataset has obstacles near its path")


def test_oracle_scores_100_on_a_procedural_clip(tiny_dataset: DatasetStore) -> None:
    clip = _clip_with_obstacles_ahead(tiny_dataset)
    oracle = OracleWorldModel(tiny_dataset)
    assert _scores(clip, oracle) == (pytest.approx(100.0), pytest.approx(100.0), pytest.approx(100.0))
    out = oracle.imagine(History.from_clip(clip), _future(clip, g=2))
    np.testing.assert_array_equal(out.semantics[1], clip.semantics[clip.history :])
    np.testing.assert_array_equal(out.ego[0], stamp_ego(clip.grid, clip.ego_poses[clip.history :]))


def test_copy_last_scores_below_the_oracle_where_agents_move(tiny_dataset: DatasetStore) -> None:
    for entry in tiny_dataset.entries():
        clip = tiny_dataset.load_clip(entry["id"])
        future = clip.agents.select(clip.agents.frame >= clip.history)
        if (np.hypot(*future.velocity.T) > 2.0).any() and (clip.instances[clip.history :] > 0).any():
            break
    else:
        pytest.fail("the tiny dataset has no clip with a moving agent")
    g_copy, _, daf_copy = _scores(clip, CopyLastWorldModel())
    g_oracle, _, daf_oracle = _scores(clip, OracleWorldModel({clip.id: clip}))
    assert g_copy < g_oracle == pytest.approx(100.0)
    assert daf_copy < daf_oracle == pytest.approx(100.0)


def test_oracle_refuses_what_it_cannot_answer() -> None:
    clip, other = passing_clip(), stop_clip()
    oracle = OracleWorldModel({clip.id: clip})
    with pytest.raises(ValueError, match="no true future for clip 'stop'"):
        oracle.imagine(History.from_clip(other), _future(other))
    impostor = replace(other, id=clip.id)
    with pytest.raises(ValueError, match="not the history of the stored clip"):
        oracle.imagine(History.from_clip(impostor), _future(clip))
    with pytest.raises(ValueError, match="F = 7 frames but the clip holds only 6"):
        oracle.imagine(History.from_clip(clip), np.zeros((1, 7, 3)))
    coarse = GridSpec(shape=(12, 6, 4), voxel=(2.0, 2.0, 1.0), range_min=(-8.0, -6.0, -1.6))
    moved = make_road_clip("passing", [0.0] * T, [], grid=coarse)
    with pytest.raises(GridMismatchError, match="history grid"):
        oracle.imagine(History.from_clip(moved), _future(moved))


# -- registry --------------------------------------------------------------------------------


def test_registry_names_and_errors(tmp_path: Path, tiny_dataset: DatasetStore) -> None:
    assert {"copy-last", "warp-last", "constant-velocity", "oracle"} <= set(world_model_names())
    for name in ("copy-last", "warp-last", "constant-velocity"):
        model = world_model_by_name(name)
        assert isinstance(model, WorldModel) and model.name == name
    assert world_model_by_name("copy-last").frame == "anchor" and world_model_by_name("copy-last", frame="ego").frame == "ego"
    assert world_model_by_name("warp-last", frame="anchor").frame == "ego"
    assert load_world_model("constant-velocity", frame="ego").frame == "anchor"
    with pytest.raises(ValueError, match="unknown frame 'world'"):
        world_model_by_name("copy-last", frame="world")
    oracle = load_world_model("oracle", data=tiny_dataset)
    assert isinstance(oracle, OracleWorldModel) and oracle.source is tiny_dataset
    with pytest.raises(ValueError, match="give it the dataset"):
        world_model_by_name("oracle")
    with pytest.raises(ValueError, match="unknown world model 'dreamer'"):
        world_model_by_name("dreamer")
    with pytest.raises(FileNotFoundError, match="no checkpoint at that path"):
        load_world_model(tmp_path / "missing.safetensors")
    (tmp_path / "ckpt").mkdir()
    with pytest.raises(ValueError, match="no registered checkpoint loader recognises"):
        load_world_model(tmp_path / "ckpt")
