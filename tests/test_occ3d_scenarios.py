"""Occ3D imports hold Scenarios: map, agent futures, static objects and expert, scored and refined by the usual code.

The scene is built here in the Occ3D layout: a straight road (driveable_surface for |y| < 6 m,
sidewalk one voxel up to 9 m, terrain beyond) along a world heading of 0.3 rad, seen from an
ego on its centreline that brakes at 1 m/s² from 6.5 m/s (towards a stop at t = 6.5 s, 4 m
behind a car standing in its lane; the scene ends at 5.5 s). A parked car on the right and the stopped car stand in the road's z = 0 layer
(as real Occ3D cars do, so their columns hold no road); a car passes on the left at 6 m/s; a
traffic cone stands on the road. Constant velocity runs into the stopped car; the expert
does not, so NAVSIM's curation rule keeps every scenario.
"""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import shapely

from adr1.cli import main
from adr1.data import AgentTable, DatasetStore
from adr1.occ3d.layout import (
    Occ3DScene,
    chain_samples,
    read_annotations,
    synthetic_token,
    write_annotations,
    write_labels,
    yaw_quaternion,
)
from adr1.occ3d.nuscenes_instances import SampleBoxes
from adr1.occ3d.reader import ImportConfig, import_occ3d, load_scene_frames, window_clip, window_scenario
from adr1.occ3d.scenarios import columns_geometry, drivable_columns, keyframe_futures
from adr1.occupancy import FREE, OCC3D, compose_poses, rasterise_boxes
from adr1.occupancy.grid import GridSpec
from adr1.occupancy.warp import wrap_angle
from adr1.planning.diffusion.diffusion_drive import DiffusionDriveConfig
from adr1.planning.diffusion.train import train_diffusion_drive
from adr1.planning.evaluate import evaluate
from adr1.planning.registry import pretraining

N = 12
"""Keyframes per scene (5.5 s): with stride 2 the windows are anchored at 3 (a scenario: 8 keyframes follow) and 5 (a clip)."""
ROAD = np.array([100.0, 50.0, 0.3])
"""World pose (x, y, yaw) of the road's start: the ego's poses are on its centreline, so every transform matters."""
CAR, CONE, ROAD_ID, SIDEWALK, TERRAIN = 4, 8, 11, 13, 14
STOPPED_S, PARKED_S, CONE_S = 31.5, 5.0, 15.0
"""Distances (m) along the road of the stopped car (lane of the ego), the parked car (y = -4.5) and the cone (y = -4.5)."""
CAR_SIZE = (4.4, 1.8, 1.6)


def ego_s(k: int) -> float:
    """The ego's distance (m) along the road at keyframe ``k``: 6.5 m/s braking at 1 m/s² (to rest at t = 6.5 s)."""
    t = 0.5 * k
    return 6.5 * t - 0.5 * t * t


def passing_s(k: int) -> float:
    """The passing car's distance (m) along the road (y = +4 m) at keyframe ``k``: 6 m/s from s = -10 m."""
    return -10.0 + 3.0 * k


def sample_labels(k: int) -> np.ndarray:
    """Semantics uint8[200, 200, 16] of keyframe ``k`` in its own ego frame (the road frame shifted by the ego's s)."""
    sem = np.full(OCC3D.shape, FREE, np.uint8)
    y = np.abs(OCC3D.centers(1))
    sem[:, y < 6.0, 0] = ROAD_ID
    sem[:, (y >= 6.0) & (y < 9.0), 1] = SIDEWALK
    sem[:, y >= 9.0, 0] = TERRAIN
    s0 = ego_s(k)
    cars = [(STOPPED_S - s0, 0.0), (PARKED_S - s0, -4.5), (passing_s(k) - s0, 4.0)]
    rasterise_boxes(sem, OCC3D, [(x, y, -1.0 + 0.5 * CAR_SIZE[2]) for x, y in cars], [CAR_SIZE] * 3, [0.0] * 3, CAR)
    rasterise_boxes(sem, OCC3D, [(CONE_S - s0, -4.5, -0.2)], [(0.4, 0.4, 0.8)], [0.0], CONE)
    return sem


def write_scene(root: Path, name: str, split: str) -> Occ3DScene:
    tokens = [synthetic_token(name, k) for k in range(N)]
    poses = []
    for k, token in enumerate(tokens):
        sem = sample_labels(k)
        write_labels(root / "gts" / name / token / "labels.npz", sem, sem != FREE, sem != FREE)
        x, y, yaw = compose_poses(ROAD, np.array([ego_s(k), 0.0, 0.0]))
        poses.append(((float(x), float(y), 0.0), yaw_quaternion(float(yaw))))
    return Occ3DScene(name, split, chain_samples(name, tokens, [1_533_151_603_547_590 + 500_000 * k for k in range(N)], poses))


@pytest.fixture(scope="module")
def occ3d_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An Occ3D root with two such scenes: scene-a (train) and scene-b (val)."""
    root = tmp_path_factory.mktemp("occ3d")
    write_annotations(root, [write_scene(root, "scene-a", "train"), write_scene(root, "scene-b", "val")])
    return root


@pytest.fixture(scope="module")
def imported(occ3d_root: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[DatasetStore, dict]:
    """Both scenes (val moved to test) imported on the tiny grid with stride 2 and a 5 m/s speed limit."""
    root = occ3d_root
    out = tmp_path_factory.mktemp("import") / "store"
    config = ImportConfig(preset="tiny", stride=2, test_fraction=1.0, speed_limit=5.0)
    summary = import_occ3d(root, out, config, workers=1, progress=False)
    return DatasetStore.open(out), summary


def test_windows_with_4_s_of_future_are_scenarios(imported: tuple[DatasetStore, dict]) -> None:
    store, summary = imported
    assert summary["windows"] == 4 and summary["scenarios"] == 2 and summary["windows_without_scenario"] == 2
    assert summary["new_scenarios_expert_off_drivable"] == 0
    kinds = {e["id"]: e["kind"] for e in store.entries()}
    assert kinds == {f"scene-{s}-k{a:03d}": "scenario" if a == 3 else "clip" for s in "ab" for a in (3, 5)}
    # The scenario's clip is the window's clip: ten frames, the same as a clip window holds.
    scenario = store.load_scenario("scene-a-k003")
    assert scenario.clip.num_frames == 10 and store.load_clip("scene-a-k003").ego_poses.tolist() == scenario.clip.ego_poses.tolist()


def test_the_expert_is_the_scenes_next_8_poses_in_the_anchor_frame(imported: tuple[DatasetStore, dict]) -> None:
    store, _ = imported
    expert = store.load_scenario("scene-a-k003").expert_trajectory
    np.testing.assert_allclose(expert, [[ego_s(3 + j) - ego_s(3), 0.0, 0.0] for j in range(1, 9)], atol=1e-4)


def test_the_drivable_area_is_the_road_band_seen_by_every_frame(imported: tuple[DatasetStore, dict]) -> None:
    store, _ = imported
    scenario = store.load_scenario("scene-a-k003")
    drivable, s_a = scenario.drivable, ego_s(3)
    # Frames 0 .. 11 each see x in [-40, 40] m around their ego: 12 m wide, from s = -40 to s(11) + 40, in the anchor frame.
    assert drivable.area == pytest.approx(12.0 * (80.0 + ego_s(11) - ego_s(0)), abs=0.5)
    assert drivable.bounds == pytest.approx((ego_s(0) - s_a - 40.0, -6.0, ego_s(11) - s_a + 40.0, 6.0), abs=1e-6)
    # The road under both cars (no road voxel in their columns) is filled; the sidewalk is not drivable.
    inside = [(STOPPED_S - s_a, 0.0), (PARKED_S - s_a, -4.5), (CONE_S - s_a, -4.5), (0.0, 0.0)]
    assert shapely.contains_xy(drivable, *np.array(inside).T).all()
    assert not shapely.contains_xy(drivable, *np.array([(0.0, 7.0), (0.0, -7.0), (10.0, 10.0)]).T).any()
    assert shapely.contains_xy(drivable, *scenario.expert_trajectory[:, :2].T).all()
    assert scenario.lanes == [] and scenario.lane_centerlines == []


def test_agents_and_static_objects(imported: tuple[DatasetStore, dict]) -> None:
    store, _ = imported
    scenario = store.load_scenario("scene-a-k003")
    s_a = ego_s(3)
    futures = scenario.agent_futures
    assert set(futures.frame.tolist()) == set(range(41))
    # The passing car (y = +4): 24 m in 4 s, seen at every 10 Hz step, interpolated between the keyframes.
    passing = futures.select(futures.center[:, 1] > 2.0)
    assert len(np.unique(passing.id)) == 1 and passing.frame.tolist() == list(range(41))
    np.testing.assert_allclose(passing.center[[0, -1], 0], [passing_s(3) - s_a, passing_s(11) - s_a], atol=0.8)
    np.testing.assert_allclose(np.diff(passing.center[:, 0]), 0.6, atol=0.2)
    # The stopped car in the ego's lane stays put, within a voxel of the tiny grid (0.8 m; each frame is resampled).
    stopped = futures.select(np.abs(futures.center[:, 1]) < 1.0)
    assert len(np.unique(stopped.id)) == 1 and np.ptp(stopped.center[:, 0]) <= 0.81
    assert stopped.center[0, 0] == pytest.approx(STOPPED_S - s_a, abs=0.8)
    statics = scenario.static_objects
    assert statics.cls.tolist() == [CONE] and statics.id.tolist() == [-1] and statics.frame.tolist() == [0]
    np.testing.assert_allclose(statics.center[0, :2], [CONE_S - s_a, -4.5], atol=0.4)


def road_boxes(k: int) -> SampleBoxes:
    """nuScenes-style boxes (global frame) of keyframe ``k``'s three cars, with the velocities of their motion."""
    cars = [("stopped", STOPPED_S, 0.0, 0.0), ("parked", PARKED_S, -4.5, 0.0), ("passing", passing_s(k), 4.0, 6.0)]
    poses = [compose_poses(ROAD, np.array([s, y, 0.0])) for _, s, y, _ in cars]
    heading = np.array([math.cos(ROAD[2]), math.sin(ROAD[2]), 0.0])
    return SampleBoxes(
        tuple(name for name, *_ in cars),
        np.full(3, CAR, np.uint8),
        np.array([[x, y, -1.0 + 0.5 * CAR_SIZE[2]] for x, y, _ in poses]),
        np.array([CAR_SIZE] * 3),
        np.array([yaw_quaternion(float(yaw)) for *_, yaw in poses]),
        np.array([speed * heading if k else 0.0 * heading for *_, speed in cars]),
    )


def test_annotated_agents_give_exact_futures_and_the_same_clip(occ3d_root: Path) -> None:
    scene = read_annotations(occ3d_root).scenes["scene-a"]
    frames = load_scene_frames([read_annotations(occ3d_root).labels_path(s) for s in scene.samples])
    world = np.stack([s.world_from_ego for s in scene.samples])
    stamps = np.array([s.timestamp_us for s in scene.samples])
    boxes = tuple(road_boxes(k) for k in range(N))
    args = ("scene-a", 3, frames, world, stamps, OCC3D, ImportConfig())
    scenario = window_scenario(*args, boxes)[0]
    clip = window_clip(*args, boxes)[0]
    for name in ("semantics", "instances", "ego_poses", "ego_speed", "route"):
        np.testing.assert_array_equal(getattr(scenario.clip, name), getattr(clip, name), err_msg=name)
    for column in AgentTable.FIELDS:
        np.testing.assert_array_equal(getattr(scenario.clip.agents, column), getattr(clip.agents, column), err_msg=column)
    # Annotations are exact: the passing car moves 0.6 m per 10 Hz step at 6 m/s, from the anchor frame's x at t.
    futures = scenario.agent_futures
    passing = futures.select(futures.center[:, 1] > 2.0)
    assert passing.frame.tolist() == list(range(41))
    np.testing.assert_allclose(passing.center[:, 0], passing_s(3) - ego_s(3) + 0.6 * np.arange(41), atol=1e-4)
    np.testing.assert_allclose(passing.velocity, np.tile([6.0, 0.0], (41, 1)), atol=1e-4)
    parked = futures.select(futures.center[:, 1] < -2.0)
    np.testing.assert_allclose(parked.center[:, :2], np.tile([PARKED_S - ego_s(3), -4.5], (41, 1)), atol=1e-4)


def test_evaluate_curate_and_one_grpo_step_run_on_the_import(
    imported: tuple[DatasetStore, dict], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    store, _ = imported
    data = str(store.root)
    assert main(["curate", "--data", data, "--splits", "train", "test", "--quiet"]) == 0
    assert "test: kept 1 of 1 windows" in capsys.readouterr().out
    for planner in ("constant-velocity", "expert"):
        assert main(["evaluate", "--planner", planner, "--data", data, "--out", str(tmp_path / planner), "--quiet"]) == 0
    printed = capsys.readouterr().out
    assert "1 scenarios of the curated split test" in printed
    cv, expert = (json.loads((tmp_path / p / "pdm.json").read_text())["per_scenario"] for p in ("constant-velocity", "expert"))
    assert [(row["nc"], row["pdms"]) for row in cv.values()] == [(0.0, 0.0)]  # into the stopped car
    for row in expert.values():
        assert row["nc"] == 1.0 and row["dac"] == 1.0 and row["ttc"] == 1.0 and row["pdms"] >= 0.9, row

    policy = tmp_path / "policy"
    small = {"d_model": 32, "heads": 2, "layers": 1, "num_anchors": 2}
    config = replace(DiffusionDriveConfig.preset("tiny", grid=store.grid), **small)
    train_diffusion_drive(store, policy, config, replace(pretraining("diffusion-drive"), steps=1, batch_size=2), progress=False)
    refine = ["refine", "--policy", str(policy), "--world-model", "oracle", "--data", data, "--out", str(tmp_path / "refined")]
    assert main([*refine, "--steps", "1", "--group", "2", "--batch-size", "1", "--train-scenarios", "curated", "--quiet"]) == 0
    assert "wrote refined planner checkpoint" in capsys.readouterr().out
    assert main(["evaluate", "--planner", str(tmp_path / "refined"), "--data", data, "--out", str(tmp_path / "ev"), "--quiet"]) == 0


def test_a_split_of_clips_says_so_and_how_to_get_scenarios(imported: tuple[DatasetStore, dict], tmp_path: Path) -> None:
    store, _ = imported
    clips = DatasetStore.create(tmp_path / "clips", store.grid, "clips-only")
    for entry in store.entries("test"):
        clips.add(store.load_clip(entry["id"]), "test")
    with pytest.raises(
        ValueError, match=r"split 'test' holds 2 clips but no scenarios \(scenarios per split: train 0, val 0, test 0;"
    ) as err:
        evaluate("constant-velocity", clips, tmp_path / "out", "test", progress=False, announce=lambda _: None)
    assert "adr1 import-occ3d writes one for every window whose scene goes on 4 s past its anchor" in str(err.value)


def _grid(n: int) -> GridSpec:
    return GridSpec(shape=(n, n, 2), voxel=(1.0, 1.0, 1.0), range_min=(0.0, 0.0, 0.0))


def test_holes_are_filled_only_when_enclosed_by_road_and_made_of_what_stands_on_roads() -> None:
    sem = np.full((7, 7, 2), FREE, np.uint8)
    sem[:, :, 0] = ROAD_ID
    sem[1, 1, 0] = CAR  # a car in the road: filled
    sem[3, 3, :] = FREE  # an unlabelled column (under the ego): filled
    sem[5, 1, 0], sem[5, 1, 1] = 15, FREE  # a pole (manmade): stays a hole
    sem[0, 5, 0] = CAR  # a car at the grid's edge: not enclosed, not filled
    sem[3, 5, 0], sem[3, 5, 1] = FREE, CONE  # a cone on an unlabelled column: filled
    mask = drivable_columns(sem)
    assert np.argwhere(~mask).tolist() == [[0, 5], [5, 1]]
    geometry = columns_geometry(mask, _grid(7))
    assert geometry.area == 47.0 and not shapely.contains_xy(geometry, 5.5, 1.5) and shapely.contains_xy(geometry, 1.5, 1.5)
    assert columns_geometry(np.zeros((3, 3), bool), _grid(3)).is_empty


def test_keyframe_futures_interpolate_between_seen_keyframes_and_extrapolate_near_lone_ones() -> None:
    # Track 1 seen at keyframes 0 and 1 (clip frames 3, 4) moving +1 m per keyframe; track 2 seen at keyframe 8 only.
    agents = AgentTable(
        frame=np.array([2, 3, 4, 11], np.int32),
        id=np.array([1, 1, 1, 2], np.int32),
        cls=np.array([CAR, CAR, CAR, CAR], np.uint8),
        center=np.array([[-1, 0, 0], [0, 0, 0], [1, 0, 0], [9, 9, 0]], np.float32),
        size=np.ones((4, 3), np.float32),
        yaw=np.array([0.0, 3.0, -3.0, 0.0], np.float32),
        velocity=np.array([[2, 0], [2, 0], [2, 0], [0, 1]], np.float32),
    )
    out = keyframe_futures(agents, now=3)
    one, two = out.select(out.id == 1), out.select(out.id == 2)
    assert one.frame.tolist() == [0, 1, 2, 3, 4, 5, 6, 7]  # 0..5 between the keyframes, 6 and 7 nearer keyframe 1
    np.testing.assert_allclose(one.center[:, 0], [0, 0.2, 0.4, 0.6, 0.8, 1.0, 1.2, 1.4], atol=1e-6)
    np.testing.assert_allclose(one.yaw[:6], wrap_angle(3.0 + np.arange(6) / 5 * (2 * math.pi - 6.0)), atol=1e-5)  # the short way
    assert two.frame.tolist() == [38, 39, 40]
    np.testing.assert_allclose(two.center[:, 1], [8.8, 8.9, 9.0], atol=1e-6)
