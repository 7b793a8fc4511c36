"""The sensor model: sight lines, lidar sweeps, camera frustums, clip masks and the masks export-occ3d writes.

Most scenes are a 20 x 20 x 9 grid of 1 m voxels from the origin, the sensor at the centre of
voxel (2, 10, 4) and one wall: x index 10, y 8..12, z 2..6. Seen from the sensor, the wall's
shadow at x index 14 spans y from 6.5 to 14.5 m, so voxel (14, 10, 4) is behind it and
(14, 2, 4) is in the open.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from adr1.data import DatasetStore
from adr1.occ3d.frame import load_occ3d_labels
from adr1.occ3d.layout import read_annotations
from adr1.occ3d.writer import export_occ3d
from adr1.occupancy import FREE, TINY, GridSpec, stamp_ego
from adr1.occupancy.sightlines import sight_lines
from adr1.occupancy.visibility import (
    NUSCENES_RIG,
    Camera,
    Lidar,
    SensorRig,
    clip_visibility,
    frame_view,
    ground_heights,
    in_a_frustum,
)

GRID = GridSpec((20, 20, 9), (1.0, 1.0, 1.0), (0.0, 0.0, 0.0))
SENSOR = np.array([2.5, 10.5, 4.5])
POSE = np.array([2.5, 10.5, 0.0])  # the ego at the sensor's x, y, heading +x, on ground at z 0
BEAM = Lidar(x=0.0, y=0.0, z=4.5, min_elevation_deg=0.0, max_elevation_deg=0.0, beams=1)  # one level beam at SENSOR
FRONT = Camera("front", 0.0, 0.0, 4.5, 0.0, 60.0, 60.0)
WALL = (10, slice(8, 13), slice(2, 7))
BEFORE, FACE, BEHIND, OPEN = (6, 10, 4), (10, 10, 4), (14, 10, 4), (14, 2, 4)


def _wall() -> np.ndarray:
    occupied = np.zeros(GRID.shape, dtype=bool)
    occupied[WALL] = True
    return occupied


def test_a_wall_hides_what_is_behind_it_and_shows_its_first_face() -> None:
    lines = sight_lines(_wall(), GRID, SENSOR)
    assert lines.seen[BEFORE] and lines.seen[FACE] and lines.seen[OPEN]
    assert not lines.seen[BEHIND] and not lines.seen[11, 10, 4]  # right behind the wall too
    assert lines.seen[10, 10, 7]  # just above the wall's top
    assert lines.seen[WALL].all()  # one voxel thick: all of it is its first face
    # a ray through the voxel before the wall ends on the wall; one through the open voxel leaves the grid
    assert lines.returns[BEFORE] and lines.returns[FACE] and not lines.returns[OPEN]


def test_an_empty_grid_is_all_in_sight_and_nothing_returns() -> None:
    lines = sight_lines(np.zeros(GRID.shape, dtype=bool), GRID, SENSOR)
    assert lines.seen.all() and not lines.returns.any()


def test_a_road_is_seen_out_to_the_grid_edge_at_a_grazing_angle() -> None:
    occupied = np.zeros(GRID.shape, dtype=bool)
    occupied[:, :, 0] = True
    lines = sight_lines(occupied, GRID, SENSOR)
    assert lines.seen[:, :, 0].all()  # through the free voxel above each road voxel
    assert lines.returns[:, :, 0].all() and lines.returns[12, 10, 1]  # looking down the road ends on it (at x 14.2 m)
    assert not lines.returns[19, 10, 1]  # the line through the last voxel leaves the grid first


def test_an_origin_outside_the_grid_sees_nothing() -> None:
    lines = sight_lines(_wall(), GRID, np.array([-1.0, 10.5, 4.5]))
    assert not lines.seen.any() and not lines.returns.any()


def test_a_lidar_beam_marks_its_voxels_up_to_the_wall_and_only_with_an_echo() -> None:
    seen, _ = frame_view(_wall(), GRID, POSE, 0.0, SensorRig(lidar=BEAM, cameras=(FRONT,)))
    assert seen[BEFORE] and seen[FACE] and not seen[BEHIND]
    assert not seen[6, 10, 8]  # in sight, but 4 m above the only beam
    assert not seen[OPEN] and not seen[6, 2, 4]  # beams that leave the grid return no echo
    # exactly the voxels between sensor and wall inside the wall's angular span at the beam's level, and the sensor's
    assert seen[:, :, 4].sum() == seen.sum() and seen[10, 8:13, 4].all() and not seen[11:].any()


def test_a_camera_sees_only_inside_its_frustum() -> None:
    front = (FRONT,)
    _, view = frame_view(_wall(), GRID, POSE, 0.0, SensorRig(lidar=BEAM, cameras=front))
    assert view[BEFORE] and view[FACE] and not view[BEHIND]
    assert not view[1, 10, 4]  # behind the camera
    assert not view[3, 19, 4]  # 9 m to the left, 1 m ahead: outside the 30 deg half-angle
    assert not in_a_frustum(GRID, POSE, 0.0, front)[OPEN]  # 8 m to the right, 12 m ahead: outside (tan 30 deg * 12 = 6.9 m)
    assert view[14, 5, 4]  # 5 m to the right, 12 m ahead: inside, and clear of the wall's shadow
    _, back = frame_view(_wall(), GRID, POSE, 0.0, SensorRig(lidar=BEAM, cameras=(Camera("back", 0.0, 0.0, 4.5, 180.0, 60.0, 60.0),)))
    assert back[1, 10, 4] and not back[BEFORE]


def test_the_ground_under_the_ego_comes_from_the_ego_channel() -> None:
    poses = np.array([[0.0, 0.0, 0.0], [5.0, 0.0, 0.3]])
    ego = stamp_ego(TINY, poses)
    np.testing.assert_allclose(ground_heights(ego, TINY), -0.6)
    raised = np.roll(ego, 1, axis=3)  # the body one 0.8 m level up: on a ramp or a curb
    np.testing.assert_allclose(ground_heights(raised, TINY), 0.2)
    np.testing.assert_allclose(ground_heights(np.zeros_like(ego), TINY), -0.6)


def _road_clip(frames: int = 3) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A flat road on TINY with a 3-level wall 12 m ahead; the ego 4 m apart per frame along x."""
    semantics = np.full((frames, *TINY.shape), FREE, np.uint8)
    semantics[:, :, :, 0] = 11
    semantics[:, 65, 40:60, 1:4] = 15
    poses = np.array([[4.0 * k, 0.0, 0.0] for k in range(frames)], np.float32)
    return semantics, stamp_ego(TINY, poses), poses


def test_clip_masks_keep_camera_inside_lidar_and_share_the_sweeps() -> None:
    semantics, ego, poses = _road_clip()
    lidar, camera = clip_visibility(semantics, ego, poses, TINY)
    assert lidar.shape == camera.shape == semantics.shape and lidar.dtype == camera.dtype == np.bool_
    assert not (camera & ~lidar).any() and camera.any()
    assert (lidar == lidar[0]).all()  # "clip": each frame's mask is the union of every frame's sweep
    assert 0.0 < lidar[0].mean() < 0.5 and lidar[0][:, :, 0].mean() > 0.1
    assert not lidar[0][70:, 45:55, 1:3].any()  # behind the wall, below its top
    own, _ = clip_visibility(semantics, ego, poses, TINY, SensorRig(lidar_poses="frame"))
    assert (own <= lidar).all() and (own.sum(axis=(1, 2, 3)) < lidar.sum(axis=(1, 2, 3))).all()


def test_clip_visibility_names_the_shapes_it_needs() -> None:
    semantics, ego, poses = _road_clip()
    with pytest.raises(ValueError, match=r"clip_visibility: semantics .* must be"):
        clip_visibility(semantics, ego, poses[:2], TINY)


def test_the_rig_refuses_an_unknown_sweep_mode() -> None:
    with pytest.raises(ValueError, match=r"SensorRig\.lidar_poses must be one of"):
        SensorRig(lidar_poses="all")
    assert len(NUSCENES_RIG.cameras) == 6 and NUSCENES_RIG.lidar.beams == 32


def test_export_writes_the_sensor_masks_for_procedural_clips(tmp_path: Path, tiny_dataset: DatasetStore) -> None:
    entry = next(e for e in tiny_dataset.entries() if e["failure"] == "none")
    clip = tiny_dataset.load_clip(entry["id"])
    store = DatasetStore.create(tmp_path / "store", TINY, "procedural")
    store.add(clip, "train", {})
    export_occ3d(store, tmp_path / "occ3d", progress=False)
    index = read_annotations(tmp_path / "occ3d")
    (scene,) = index.scenes.values()
    _, lidar, camera = load_occ3d_labels(index.labels_path(scene.samples[clip.history - 1]))
    assert 0.01 < camera.mean() <= lidar.mean() < 0.5 and not (camera & ~lidar).any()
