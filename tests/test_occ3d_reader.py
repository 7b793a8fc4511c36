"""import-occ3d (adr1.occ3d.reader) on small Occ3D roots built in tmp_path from the real frame in ../shared.

The roots (:mod:`helpers.occ3d`) hold a static world (the real Occ3D frame, in the world frame) seen
from ego poses that move in whole voxels and turn in right angles, so every imported frame must
equal the anchor frame wherever it is valid.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from adr1.data import ClipFileError, DatasetStore
from adr1.occ3d.frame import load_occ3d_labels
from adr1.occ3d.layout import Occ3DScene, read_annotations
from adr1.occ3d.reader import (
    ImportConfig,
    clip_id_for,
    ego_motion,
    import_occ3d,
    load_scene_frames,
    load_visibility,
    scene_split,
    window_anchors,
    window_clip,
)
from adr1.occupancy import FREE, OCC3D, TINY, pose_to_matrix, relative_pose
from helpers.occ3d import occ3d_root, straight_poses

HISTOGRAM = {0: 169, 1: 82, 3: 974, 4: 1749, 6: 83, 11: 8433, 13: 2610, 14: 1007, 15: 5286, 16: 18699, 17: 600908}


def test_real_frame_through_the_scene_loader(occ3d_sample: Path) -> None:
    packed = load_scene_frames([occ3d_sample])
    assert packed.shape == (1, 200, 200, 16) and packed.dtype == np.uint8
    semantics, lidar, camera = packed[0] & 31, packed[0] >> 5 & 1, packed[0] >> 6 & 1
    ids, counts = np.unique(semantics, return_counts=True)
    assert dict(zip(ids.tolist(), counts.tolist())) == HISTOGRAM
    real = load_occ3d_labels(occ3d_sample)
    assert (lidar.astype(bool) == real[1]).all() and (camera.astype(bool) == real[2]).all()


def test_window_anchors_ids_and_splits() -> None:
    assert window_anchors(10, 4, 6, 1) == [3]
    assert window_anchors(9, 4, 6, 1) == []
    assert window_anchors(8, 1, 6, 1) == [1], "never sample 0: the speed at t needs a sample before it"
    assert window_anchors(40, 4, 6, 2) == list(range(3, 34, 2))
    assert clip_id_for("scene-0061", 7) == "scene-0061-k007"
    assert clip_id_for("night drive/1", 12) == "night_drive_1-k012"
    val = [Occ3DScene(f"scene-{i:04d}", "val", ()) for i in range(400)]
    moved = sum(scene_split(s, 0.25) == "test" for s in val)
    assert 60 < moved < 140
    assert all(scene_split(s, 0.0) == "val" for s in val) and all(scene_split(s, 1.0) == "test" for s in val)
    assert scene_split(Occ3DScene("scene-0001", "train", ()), 1.0) == "train"
    assert scene_split(Occ3DScene("scene-0001", None, ()), 0.5) is None


def test_ego_motion_by_backward_differences() -> None:
    times = np.array([0.0, 0.5, 1.0, 1.5])
    x = np.array([0.0, 1.0, 3.0, 6.0])  # 2, 4, 6 m/s over the three steps
    world = pose_to_matrix(x, 0.0, np.pi / 2)  # heading +y, moving along +x: no speed along the heading
    speed, accel = ego_motion(world, times)
    np.testing.assert_allclose(speed, 0.0, atol=1e-12)
    speed, accel = ego_motion(pose_to_matrix(x, 0.0, 0.0), times)
    np.testing.assert_allclose(speed, [2.0, 2.0, 4.0, 6.0])  # sample k from k-1 -> k; sample 0 the forward step
    np.testing.assert_allclose(accel, [0.0, 0.0, 4.0, 4.0])
    later = pose_to_matrix(np.array([0.0, 1.0, 3.0, 0.0]), 0.0, 0.0)  # the last sample moved
    speed_b, accel_b = ego_motion(later, times)
    np.testing.assert_array_equal(speed_b[:3], speed[:3])
    np.testing.assert_array_equal(accel_b[:3], accel[:3])


def test_window_clip_refuses_an_anchor_without_a_window(tmp_path: Path) -> None:
    world = pose_to_matrix(np.arange(10.0), 0.0, 0.0)
    frames = np.full((10, *OCC3D.shape), FREE, np.uint8)
    with pytest.raises(ValueError, match=r"no window anchored at sample 2 .*anchors run from 3 to 3"):
        window_clip("scene-x", 2, frames, world, np.arange(10) * 500_000, OCC3D, ImportConfig())
    with pytest.raises(ValueError, match=r"no window anchored at sample 0 .*anchors run from 1 to 3"):
        window_clip("scene-x", 0, frames, world, np.arange(10) * 500_000, OCC3D, ImportConfig(history=1))


def test_import_straight_scene(tmp_path: Path, occ3d_sample: Path) -> None:
    root = occ3d_root(tmp_path / "occ3d", {"scene-0001": (straight_poses(10), "train")}, occ3d_sample)
    summary = import_occ3d(root, tmp_path / "store", workers=1, progress=False)
    assert summary["clips"] == summary["new_clips"] == 1 and summary["splits"] == {"train": 1, "val": 0, "test": 0}
    store = DatasetStore.open(tmp_path / "store")
    entry = store.entries()[0]
    assert entry["id"] == "scene-0001-k003" and entry["log"] == "scene-0001" and entry["anchor_keyframe"] == 3
    assert entry["tokens"] == [s.token for s in read_annotations(root).scenes["scene-0001"].samples]
    clip = store.load_clip(entry["id"])
    assert clip.source == "occ3d-nuscenes" and clip.grid.same_as(OCC3D) and clip.history == 4 and clip.num_frames == 10
    world = load_occ3d_labels(occ3d_sample)
    assert (clip.semantics[3] == world[0]).all() and clip.valid[3].all()
    for k in range(10):
        # A shift of 3|k - 3| voxels along x leaves that many columns of the anchor grid uncovered.
        assert clip.valid[k].mean() == pytest.approx((200 - 3 * abs(k - 3)) / 200)
        assert (clip.semantics[k][clip.valid[k]] == world[0][clip.valid[k]]).all()
        assert (clip.semantics[k][~clip.valid[k]] == FREE).all()
        assert (clip.semantics[k][clip.ego[k]] == FREE).all(), "Occ3D leaves the ego's own body free"
    np.testing.assert_allclose(clip.ego_poses, [[1.2 * (k - 3), 0.0, 0.0] for k in range(10)], atol=1e-6)
    np.testing.assert_allclose(clip.ego_speed, 2.4, atol=1e-5)
    np.testing.assert_allclose(clip.ego_accel, 0.0, atol=1e-5)
    # Ten samples: the scene ends at t + 3 s, before the command's t + 4 s.
    assert clip.command == "straight" and clip.speed_limit == pytest.approx(13.9) and clip.tags == ("command_short_horizon",)
    np.testing.assert_allclose(clip.route, [[1.2 * (k - 3), 0.0] for k in range(4)] + [[60.0, 0.0]], atol=1e-5)
    ego_x = [np.argwhere(clip.ego[k])[:, 0].mean() for k in range(10)]
    np.testing.assert_allclose(np.subtract(ego_x, ego_x[3]), [3 * (k - 3) for k in range(10)])  # 1.2 m = 3 voxels a frame
    lidar, camera = load_visibility(store, entry)
    assert (lidar[3] == world[1]).all() and (camera[3] == world[2]).all()
    assert not (lidar & ~clip.valid).any() and not (camera & ~clip.valid).any()
    assert clip.instances.max() > 0 and len(clip.agents) > 0
    ids_at_anchor = set(np.unique(clip.instances[3]).tolist()) - {0}
    assert ids_at_anchor == set(clip.agents.at_frame(3).id.tolist())
    assert set(clip.agents.cls.tolist()) <= {3, 4, 6}  # bus, car, motorcycle: the real frame's dynamic classes


def test_import_turning_scene_tiny_preset_and_resume(tmp_path: Path, occ3d_sample: Path) -> None:
    # Turning left by right angles while moving: x forward then y to the left.
    poses = [
        (-2.4, 0.0, 0.0),
        (-1.6, 0.0, 0.0),
        (-0.8, 0.0, 0.0),
        (0.0, 0.0, 0.0),
        (0.8, 0.8, np.pi / 2),
        (0.8, 1.6, np.pi / 2),
        (0.8, 2.4, np.pi / 2),
        (0.0, 3.2, np.pi),
        (-0.8, 3.2, np.pi),
        (-1.6, 3.2, np.pi),
    ]
    root = occ3d_root(
        tmp_path / "occ3d",
        {"scene-turn": (poses, "val"), "scene-short": (straight_poses(9), "train"), "scene-nosplit": (straight_poses(10), None)},
        occ3d_sample,
    )
    config = ImportConfig(preset="tiny", stride=1, test_fraction=0.0)
    summary = import_occ3d(root, tmp_path / "store", config, workers=1, progress=False)
    assert (summary["scenes_imported"], summary["scenes_too_short"], summary["scenes_in_no_split"]) == (1, 1, 1)
    assert summary["clips"] == 1 and summary["splits"] == {"train": 0, "val": 1, "test": 0}
    store = DatasetStore.open(tmp_path / "store")
    clip = store.load_clip("scene-turn-k003")
    assert clip.grid.same_as(TINY)
    expected = relative_pose(np.array(poses[3]), np.array(poses[:10]))
    np.testing.assert_allclose(clip.ego_poses, expected, atol=1e-6)
    assert clip.command == "left" and "command_short_horizon" in clip.tags  # the scene's last pose is 3.2 m to the left
    for k in range(10):
        assert (clip.semantics[k][clip.valid[k]] == clip.semantics[3][clip.valid[k]]).all()
    again = import_occ3d(root, tmp_path / "store", config, workers=1, progress=False)
    assert again["new_clips"] == 0 and again["clips"] == 1


def test_missing_labels_file_is_named_before_anything_is_written(tmp_path: Path, occ3d_sample: Path) -> None:
    root = occ3d_root(tmp_path / "occ3d", {"scene-0001": (straight_poses(10), "train")}, occ3d_sample)
    token = read_annotations(root).scenes["scene-0001"].samples[6].token
    (root / "gts" / "scene-0001" / token / "labels.npz").unlink()
    with pytest.raises(FileNotFoundError, match=rf"labels of sample '{token}' of scene 'scene-0001'.*labels\.npz"):
        import_occ3d(root, tmp_path / "store", workers=1, progress=False)
    assert not (tmp_path / "store").exists()


@pytest.mark.parametrize(
    ("semantics", "message"),
    [
        (np.full((200, 200, 8), FREE, np.uint8), r"field 'semantics' must be uint8\[200, 200, 16\].*\[200, 200, 8\]"),
        (np.full((200, 200, 16), FREE, np.int32), r"field 'semantics' must be uint8.*int32"),
        (np.full((200, 200, 16), 18, np.uint8), r"field 'semantics'.*\[18\] are out of range"),
    ],
)
def test_bad_labels_name_file_and_field(tmp_path: Path, semantics: np.ndarray, message: str, occ3d_sample: Path) -> None:
    root = occ3d_root(tmp_path / "occ3d", {"scene-0001": (straight_poses(10), "train")}, occ3d_sample)
    token = read_annotations(root).scenes["scene-0001"].samples[2].token
    path = root / "gts" / "scene-0001" / token / "labels.npz"
    mask = np.zeros(semantics.shape, np.uint8)
    np.savez_compressed(path, semantics=semantics, mask_lidar=mask, mask_camera=mask)
    with pytest.raises(ClipFileError, match=rf"{token}/labels\.npz: {message}"):
        import_occ3d(root, tmp_path / "store", workers=1, progress=False)


def test_bad_settings_and_unknown_scenes(tmp_path: Path) -> None:
    doc = {"train_split": [], "val_split": [], "scene_infos": {}}
    (tmp_path / "annotations.json").write_text(json.dumps(doc))
    with pytest.raises(ValueError, match="stride must be an integer >= 1"):
        import_occ3d(tmp_path, tmp_path / "store", ImportConfig(stride=0), progress=False)
    with pytest.raises(ValueError, match="test_fraction must lie in"):
        import_occ3d(tmp_path, tmp_path / "store", ImportConfig(test_fraction=1.5), progress=False)
    with pytest.raises(ValueError, match=r"scenes \['scene-9'\] are not in"):
        import_occ3d(tmp_path, tmp_path / "store", ImportConfig(scenes=("scene-9",)), progress=False)
