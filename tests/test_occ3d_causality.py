"""No future in the past: what import-occ3d hands a model or planner at t (frame H - 1) reads no later sample.

Two synthetic Occ3D scenes of 14 keyframes share samples 0..3 (poses, timestamps and labels)
and differ in every sample from 4 on: the ego turns left in one and swerves right in the
other; agents change speed, appear and vanish; the static world changes too. Imported with
the default window (H = 4, anchor sample 3), their history views — ``History.from_clip`` and
the ``PlannerInput`` at t — must be identical, with the command as the one deliberate
exception: it is the intention signal, read from the pose at t + 4 s (NAVSIM's rule). Both
agent sources are covered: DBSCAN through ``import_occ3d``, and nuScenes annotations through
``sample_boxes`` on a minimal stand-in for the devkit's ``NuScenes`` (it only needs ``get``).
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import shapely

from adr1.data import AgentTable, DatasetStore, Scenario
from adr1.occ3d.layout import Occ3DScene, chain_samples, read_annotations, synthetic_token, write_annotations, write_labels, yaw_quaternion
from adr1.occ3d.nuscenes_instances import annotation_velocity, sample_boxes
from adr1.occ3d.reader import (
    SHORT_COMMAND_TAG,
    ImportConfig,
    command_pose,
    import_occ3d,
    load_scene_frames,
    past_route,
    window_clip,
)
from adr1.occupancy import FREE, OCC3D, compose_poses, pose_to_matrix, rasterise_boxes, relative_pose
from adr1.occupancy.grid import GridSpec
from adr1.planning.interface import PlannerInput
from adr1.world_model.protocol import History

N, H = 14, 4
ANCHOR = H - 1
WORLD_FROM_ANCHOR = np.array([100.0, 50.0, 0.3])
"""The anchor ego's pose in the world frame (x, y, yaw): away from the origin so that every transform matters."""
T0_US = 1_533_151_603_547_590
CAR, PEDESTRIAN, TRUCK, MANMADE, VEGETATION, ROAD = 4, 7, 10, 15, 16, 11
CATEGORY = {CAR: "vehicle.car", PEDESTRIAN: "human.pedestrian.adult", TRUCK: "vehicle.truck"}
SIZE = {CAR: (4.4, 1.8, 1.6), PEDESTRIAN: (0.8, 0.8, 1.7), TRUCK: (7.0, 2.6, 3.2), MANMADE: (8.0, 3.0, 4.0)}


def ego_local(k: int, variant: str) -> tuple[float, float, float]:
    """Ego pose (x, y, yaw) of sample ``k``, anchor frame: a shared past (4.6 to 5 m/s), then a future per variant."""
    if k <= ANCHOR:
        return ((-7.2, 0.3, -0.04), (-4.9, 0.15, -0.02), (-2.5, 0.05, -0.01), (0.0, 0.0, 0.0))[k]
    s = k - ANCHOR
    if variant == "left":  # lateral 0.05 s^2: 1.8 m at t + 3 s (straight by the old rule), 3.2 m at t + 4 s
        return 2.5 * s, 0.05 * s * s, math.atan2(0.1 * s, 2.5)
    return 1.5 * s, -0.15 * s * s, math.atan2(-0.3 * s, 1.5)


def objects_local(k: int, variant: str) -> list[tuple[str, int, float, float, float]]:
    """Objects of sample ``k`` as (name, class, x, y, yaw) in the anchor frame; only samples > ANCHOR depend on ``variant``."""
    dt = 0.5 * (k - ANCHOR)
    objects = [("wall", MANMADE, 5.0, 14.0, 0.0)]
    future_b = variant == "right" and k > ANCHOR
    lead_x = 10.0 + 3.0 * dt if not future_b else 10.0 + 0.5 * dt
    objects.append(("lead", CAR, lead_x, 3.5 if not future_b else 3.5 - 1.0 * dt, 0.0))
    if not future_b:
        objects.append(("parked", CAR, -15.0, -6.0, 0.0))
    if k >= 1:  # walks +y from sample 1 on; in the other future it turns back
        vy = 1.2 if not future_b else -1.5
        objects.append(("walker", PEDESTRIAN, 6.0, -8.0 + 1.2 * 0.5 * (min(k, ANCHOR) - 1) + vy * max(dt, 0.0), 0.5 * math.pi))
    if k >= ANCHOR:  # first seen at t: a forward difference would read its future
        x, y = (20.0 - 4.0 * dt, -3.5) if variant == "left" else (20.0, -3.5 + 2.0 * dt)
        objects.append(("newcomer", CAR, x, y, 0.0))
    if future_b:
        objects.append(("truck", TRUCK, -20.0 + 6.0 * dt, 3.5, 0.0))
    return objects


def sample_labels(k: int, variant: str) -> tuple[np.ndarray, np.ndarray]:
    """Semantics and observation mask of sample ``k`` in its own ego frame (road at z index 0, boxes standing on it)."""
    semantics = np.full(OCC3D.shape, FREE, np.uint8)
    semantics[:, :, 0] = ROAD
    ego_world = compose_poses(WORLD_FROM_ANCHOR, np.array(ego_local(k, variant)))
    for _, cls, x, y, yaw in objects_local(k, variant):
        ox, oy, oyaw = relative_pose(ego_world, compose_poses(WORLD_FROM_ANCHOR, np.array([x, y, yaw])))
        length, width, height = SIZE[cls]
        rasterise_boxes(semantics, OCC3D, [(ox, oy, -0.6 + 0.5 * height)], [(length, width, height)], [oyaw], cls)
    if variant == "right" and k > ANCHOR:
        rng = np.random.default_rng(k)
        ix, iy = rng.integers(0, 200, 300), rng.integers(0, 200, 300)
        semantics[ix, iy, 1] = VEGETATION
    return semantics, semantics != FREE


def write_scene(root: Path, name: str, variant: str) -> Occ3DScene:
    """Write the labels of scene ``name`` (``variant`` "left" or "right") and return it."""
    tokens = [synthetic_token(name, k) for k in range(N)]
    poses = []
    for k, token in enumerate(tokens):
        semantics, observed = sample_labels(k, variant)
        write_labels(root / "gts" / name / token / "labels.npz", semantics, observed, observed)
        x, y, yaw = compose_poses(WORLD_FROM_ANCHOR, np.array(ego_local(k, variant)))
        poses.append(((float(x), float(y), 0.0), yaw_quaternion(float(yaw))))
    stamps = [T0_US + 500_000 * k for k in range(N)]
    return Occ3DScene(name, "train", chain_samples(name, tokens, stamps, poses))


class FakeNuScenes:
    """The part of ``nuscenes.nuscenes.NuScenes`` that :func:`sample_boxes` uses: ``get``, ``version``, ``dataroot``.

    ``tables`` maps ``"sample"`` and ``"sample_annotation"`` to ``{token: record}``, records as
    the devkit returns them (annotations carry ``category_name``, which the devkit adds on load).
    """

    version, dataroot = "v1.0-fake", "(in memory)"

    def __init__(self, tables: dict[str, dict[str, dict[str, Any]]]) -> None:
        self.tables = tables

    def get(self, table: str, token: str) -> dict[str, Any]:
        return self.tables[table][token]


def scene_nuscenes(scene: Occ3DScene, variant: str) -> FakeNuScenes:
    """Annotations of the agents of :func:`objects_local` in every sample of ``scene``, chained per agent (global frame)."""
    samples: dict[str, dict[str, Any]] = {}
    anns: dict[str, dict[str, Any]] = {}
    last: dict[str, str] = {}
    for k, sample in enumerate(scene.samples):
        tokens = []
        for name, cls, x, y, yaw in objects_local(k, variant):
            if cls not in CATEGORY:
                continue
            token = f"{scene.name}-{name}-{k}"
            gx, gy, gyaw = compose_poses(WORLD_FROM_ANCHOR, np.array([x, y, yaw]))
            length, width, height = SIZE[cls]
            anns[token] = {
                "token": token,
                "sample_token": sample.token,
                "instance_token": name,
                "category_name": CATEGORY[cls],
                "translation": [float(gx), float(gy), -0.6 + 0.5 * height],
                "size": [width, length, height],
                "rotation": list(yaw_quaternion(float(gyaw))),
                "prev": last.get(name, ""),
                "next": "",
            }
            if name in last:
                anns[last[name]]["next"] = token
            last[name] = token
            tokens.append(token)
        samples[sample.token] = {"token": sample.token, "timestamp": sample.timestamp_us, "anns": tokens}
    return FakeNuScenes({"sample": samples, "sample_annotation": anns})


def empty_map_scenario(clip: Any) -> Scenario:
    """``clip`` with an empty map: :meth:`PlannerInput.from_scenario` reads the clip's history and the map only."""
    return Scenario(
        clip=clip,
        drivable=shapely.Polygon(),
        lanes=[],
        lane_centerlines=[],
        agent_futures=AgentTable.empty(),
        static_objects=AgentTable.empty(),
        expert_trajectory=np.zeros((8, 3)),
    )


def assert_same_fields(a: Any, b: Any, skip: tuple[str, ...]) -> None:
    """Every dataclass field of ``a`` and ``b`` but ``skip`` is exactly equal (arrays and agent tables element by element)."""
    for f in dataclasses.fields(a):
        if f.name in skip:
            continue
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, AgentTable):
            for column in AgentTable.FIELDS:
                np.testing.assert_array_equal(getattr(x, column), getattr(y, column), err_msg=f"{f.name}.{column}")
        elif isinstance(x, np.ndarray):
            np.testing.assert_array_equal(x, y, err_msg=f.name)
        elif isinstance(x, GridSpec):
            assert x.same_as(y), f.name
        else:
            assert x == y, f.name


def assert_futures_differ(left: Any, right: Any) -> None:
    """The clips' frames from H on differ (so that equal histories say something): poses, voxels and agents."""
    assert np.abs(left.ego_poses[H:] - right.ego_poses[H:]).max() > 1.0 and (left.semantics[H:] != right.semantics[H:]).any()
    future_cls = [set(c.agents.cls[c.agents.frame >= H].tolist()) for c in (left, right)]
    assert future_cls == [{CAR, PEDESTRIAN}, {CAR, PEDESTRIAN, TRUCK}]


@pytest.fixture(scope="module")
def scenes(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Occ3DScene]]:
    """An Occ3D root with scene-left and scene-right, which share samples 0..3 and nothing after."""
    root = tmp_path_factory.mktemp("occ3d")
    written = {variant: write_scene(root, f"scene-{variant}", variant) for variant in ("left", "right")}
    write_annotations(root, written.values())
    return root, written


def test_the_scenes_share_the_past_and_differ_after_it(scenes: tuple[Path, dict[str, Occ3DScene]]) -> None:
    for k in range(N):
        same = all((u == v).all() for u, v in zip(sample_labels(k, "left"), sample_labels(k, "right")))
        assert same == (k <= ANCHOR) and (ego_local(k, "left") == ego_local(k, "right")) == (k <= ANCHOR)


def test_dbscan_import_reads_no_later_sample(scenes: tuple[Path, dict[str, Occ3DScene]], tmp_path: Path) -> None:
    root, _ = scenes
    summary = import_occ3d(root, tmp_path / "store", ImportConfig(stride=8), workers=1, progress=False)
    assert summary["clips"] == 2
    store = DatasetStore.open(tmp_path / "store")
    left, right = store.load_clip("scene-left-k003"), store.load_clip("scene-right-k003")
    assert_futures_differ(left, right)

    assert_same_fields(History.from_clip(left), History.from_clip(right), skip=("clip_id", "command"))
    assert_same_fields(
        PlannerInput.from_scenario(empty_map_scenario(left)), PlannerInput.from_scenario(empty_map_scenario(right)), skip=("id", "command")
    )
    np.testing.assert_array_equal(left.ego_speed[:H], right.ego_speed[:H])
    np.testing.assert_array_equal(left.ego_accel[:H], right.ego_accel[:H])

    # What the equal views hold: the ego speeding up from 4.8 to 5.0 m/s over its last step ...
    assert left.ego_speed[ANCHOR] == pytest.approx(math.hypot(2.5, 0.05) / 0.5, abs=0.02)
    assert left.ego_accel[ANCHOR] == pytest.approx((left.ego_speed[ANCHOR] - left.ego_speed[ANCHOR - 1]) / 0.5, abs=1e-4)
    # ... moving agents with their last step's velocity, and the newcomer, first seen at t, at rest.
    now = left.agents.at_frame(ANCHOR)
    lead = now.select((now.cls == CAR) & (np.abs(now.center[:, 1] - 3.5) < 1.0))
    np.testing.assert_allclose(lead.velocity, [[3.0, 0.0]], atol=0.81)  # up to one 0.4 m voxel in 0.5 s
    newcomer = now.select((now.cls == CAR) & (now.center[:, 0] > 15.0))
    np.testing.assert_array_equal(newcomer.velocity, [[0.0, 0.0]])
    # The route: the past path, the origin, then straight ahead to the grid's edge + 20 m; nothing of the future.
    route = left.route
    assert (route[:-2, 0] < 0).all() and route[-2].tolist() == [0.0, 0.0] and route[-1].tolist() == [60.0, 0.0]
    np.testing.assert_allclose(route[:-1], left.ego_poses[:H, :2], atol=1e-4)

    # The command is the intention: from the pose at t + 4 s, not the window's last pose (t + 3 s).
    assert 0.0 < left.ego_poses[-1, 1] < 2.0 and left.command == "left" and right.command == "right"
    assert SHORT_COMMAND_TAG not in left.tags


def test_nuscenes_agents_read_no_later_sample(scenes: tuple[Path, dict[str, Occ3DScene]]) -> None:
    root, _ = scenes
    index = read_annotations(root)
    clips = {}
    for variant in ("left", "right"):
        scene = index.scenes[f"scene-{variant}"]
        nusc = scene_nuscenes(scene, variant)
        boxes = tuple(sample_boxes(nusc, s.token, f"scene {scene.name}") for s in scene.samples)
        frames = load_scene_frames([index.labels_path(s) for s in scene.samples])
        world = np.stack([s.world_from_ego for s in scene.samples])
        stamps = np.array([s.timestamp_us for s in scene.samples])
        clips[variant] = window_clip(scene.name, ANCHOR, frames, world, stamps, OCC3D, ImportConfig(), boxes)[0]
    left, right = clips["left"], clips["right"]
    assert_same_fields(History.from_clip(left), History.from_clip(right), skip=("clip_id", "command"))
    now = left.agents.at_frame(ANCHOR)
    by_y = {round(float(c[1])): v for c, v in zip(now.center, now.velocity)}
    np.testing.assert_allclose(by_y[4], [3.0, 0.0], atol=1e-4)  # the lead car: 1.5 m in 0.5 s, exactly
    np.testing.assert_allclose(by_y[-4], [0.0, 0.0], atol=1e-6)  # the newcomer's first annotation
    np.testing.assert_allclose(by_y[-7], [0.0, 1.2], atol=1e-4)  # the walker
    assert_futures_differ(left, right)


def test_annotation_velocity_uses_the_previous_annotation_only() -> None:
    samples = {t: {"token": t, "timestamp": us, "anns": []} for t, us in (("s0", 0), ("s1", 500_000), ("s2", 2_500_000))}
    anns = {
        f"a{k}": {
            "token": f"a{k}",
            "sample_token": f"s{k}",
            "translation": [2.0 * k, 1.0, 0.0],
            "prev": f"a{k - 1}" if k else "",
            "next": f"a{k + 1}" if k < 2 else "",
        }
        for k in range(3)
    }
    nusc = FakeNuScenes({"sample": samples, "sample_annotation": anns})
    assert annotation_velocity(nusc, anns["a0"]).tolist() == [0.0, 0.0, 0.0]  # the first annotation: no previous one
    np.testing.assert_allclose(annotation_velocity(nusc, anns["a1"]), [4.0, 0.0, 0.0])  # 2 m in 0.5 s; a2 is not read
    assert annotation_velocity(nusc, anns["a2"]).tolist() == [0.0, 0.0, 0.0]  # 2 s after the previous one: beyond 1.5 s


def _along_x(xs: list[float]) -> np.ndarray:
    """Scene poses float[N, 4, 4] in the anchor frame at x = ``xs`` on the x axis, heading +x."""
    return pose_to_matrix(np.array(xs), 0.0, 0.0)


def test_past_route_keeps_the_past_behind_the_anchor_and_looks_straight_ahead() -> None:
    assert past_route(_along_x([-70.0, -30.0, -10.0, 0.0]), 3, OCC3D).tolist() == [[-30, 0], [-10, 0], [0, 0], [60, 0]]
    assert past_route(_along_x([3.0, 2.0, 1.0, 0.0]), 3, OCC3D).tolist() == [[0, 0], [60, 0]], "a reversing ego's past is ahead"
    assert past_route(_along_x([-5.0, 0.1, -0.1, 0.0]), 3, OCC3D).tolist() == [[-5, 0], [0, 0], [60, 0]], "a waiting ego"
    assert past_route(_along_x([-2.0, 0.0, 30.0, 90.0]), 1, OCC3D).tolist() == [[-2, 0], [0, 0], [60, 0]], "never the future"


def test_command_pose_is_t_plus_4_s_or_the_scenes_last() -> None:
    scene = _along_x([float(k - 3) for k in range(12)])  # sample k at x = k - 3; anchor 3
    pose, short = command_pose(scene, 3)
    assert pose.tolist() == [8.0, 0.0, 0.0] and not short  # sample 11 = anchor + 8 keyframes
    pose, short = command_pose(scene[:10], 3)
    assert pose.tolist() == [6.0, 0.0, 0.0] and short  # the scene ends at sample 9 (t + 3 s)
