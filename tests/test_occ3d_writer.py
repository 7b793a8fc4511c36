"""export-occ3d (adr1.occ3d.writer) and the reader ∘ writer round trip."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from adr1.data import Clip, DatasetStore, Failure
from adr1.data.clip import driving_command
from adr1.occ3d.frame import load_occ3d_labels
from adr1.occ3d.layout import read_annotations, synthetic_token
from adr1.occ3d.reader import SHORT_COMMAND_TAG, ImportConfig, import_occ3d
from adr1.occ3d.writer import EPOCH_US, export_occ3d
from adr1.occupancy import FREE, OCC3D, TINY, GridMismatchError, GridSpec, convert_semantics
from helpers.occ3d import occ3d_root, static_world_clip, straight_poses


def _translating_clip(world: np.ndarray, step: float = 1.6) -> Clip:
    """A fully valid TINY clip of a static anchor-frame world, the ego moving ``step`` m along x per frame."""
    poses = np.array([[step * (k - 3), 0.0, 0.0] for k in range(10)], np.float32)
    return static_world_clip("hand-log-k003", world, poses, step / 0.5, "straight")


def test_translation_round_trip_is_exact(tmp_path: Path, tiny_dataset: DatasetStore) -> None:
    world = tiny_dataset.load_clip(tiny_dataset.entries()[0]["id"]).semantics[3]
    store = DatasetStore.create(tmp_path / "store", TINY, "hand")
    store.add(_translating_clip(world), "train", {"log": "hand-log", "anchor_keyframe": 3})
    summary = export_occ3d(store, tmp_path / "occ3d", progress=False)
    assert (summary["scenes"], summary["frames"], summary["scenes_per_split"]["train"]) == (1, 10, 1)
    index = read_annotations(tmp_path / "occ3d")
    samples = index.scenes["hand-log"].samples
    assert [s.token for s in samples] == [synthetic_token("hand-log", k) for k in range(10)]
    assert [s.timestamp_us for s in samples] == [EPOCH_US + 500_000 * k for k in range(10)]
    np.testing.assert_allclose([s.translation for s in samples], [[1.6 * (k - 3), 0.0, 0.0] for k in range(10)], atol=1e-5)
    up = convert_semantics(world, TINY, OCC3D)
    for k, sample in enumerate(samples):
        semantics, lidar, camera = load_occ3d_labels(index.labels_path(sample))
        shift = 4 * (k - 3)  # 1.6 m = 4 Occ3D voxels: ego-frame voxel i shows anchor voxel i + shift
        expected = np.full(OCC3D.shape, FREE, np.uint8)
        src = slice(max(shift, 0), 200 + min(shift, 0))
        dst = slice(max(-shift, 0), 200 - max(shift, 0))
        expected[dst] = up[src]
        assert (semantics == expected).all()
        covered = np.zeros(OCC3D.shape, bool)
        covered[dst] = True
        # the sensor model's masks (tests/test_world_sensor.py), inside the voxels the warp covers
        assert lidar.any() and not (lidar & ~covered).any() and not (camera & ~lidar).any()
    import_occ3d(tmp_path / "occ3d", tmp_path / "back", ImportConfig(preset="tiny"), workers=1, progress=False)
    back = DatasetStore.open(tmp_path / "back").load_clip("hand-log-k003")
    for k in range(10):
        assert back.valid[k].mean() == pytest.approx((100 - 2 * abs(k - 3)) / 100)
        assert (back.semantics[k][back.valid[k]] == world[back.valid[k]]).all()
    np.testing.assert_allclose(back.ego_poses, _translating_clip(world).ego_poses, atol=1e-5)
    np.testing.assert_allclose(back.ego_speed, 3.2, atol=1e-4)


def test_rotating_window_round_trip(tmp_path: Path, tiny_dataset: DatasetStore) -> None:
    entries = tiny_dataset.entries()
    turning = max(entries, key=lambda e: float(np.ptp(tiny_dataset.load_clip(e["id"]).ego_poses[:, 2])))
    clip = tiny_dataset.load_clip(turning["id"])
    assert np.ptp(clip.ego_poses[:, 2]) > 0.05, "the fixture should hold a turning window"
    store = DatasetStore.create(tmp_path / "store", TINY, "one")
    store.add(clip, turning["split"], {"log": "turn", "anchor_keyframe": clip.history - 1})
    export_occ3d(store, tmp_path / "occ3d", progress=False)
    import_occ3d(tmp_path / "occ3d", tmp_path / "back", ImportConfig(preset="tiny"), workers=1, progress=False)
    back = DatasetStore.open(tmp_path / "back").load_clip(f"turn-k{clip.history - 1:03d}")
    assert (back.semantics[clip.history - 1] == clip.semantics[clip.history - 1]).all(), "the anchor frame is copied exactly"
    for k in range(clip.num_frames):
        both = back.valid[k] & clip.valid[k]
        assert both.mean() > 0.75  # an 80 m grid 15 m and 0.27 rad from the anchor frame (this fixture's turn) overlaps it by 78 %
        assert (back.semantics[k][both] == clip.semantics[k][both]).mean() >= 0.99, f"frame {k}: two nearest-label warps"
    np.testing.assert_allclose(back.ego_poses, clip.ego_poses, atol=1e-4)
    # a lone window's scene ends at t + 3 s, so the command is read from its last pose, not from t + 4 s
    assert SHORT_COMMAND_TAG in back.tags and back.command == driving_command(float(clip.ego_poses[-1, 1]))


def test_windows_of_one_log_become_one_scene(tmp_path: Path, tiny_dataset: DatasetStore) -> None:
    entries = tiny_dataset.entries()
    log = entries[0]["log"]
    windows = [e for e in entries if e["log"] == log][:3]
    other = next(e for e in entries if e["log"] != log)
    store = DatasetStore.create(tmp_path / "store", TINY, "mix")
    for e in [*windows, other]:
        store.add(tiny_dataset.load_clip(e["id"]), e["split"], {"log": e["log"]})
    source = tiny_dataset.load_clip(windows[1]["id"])
    counterfactual = dataclasses.replace(source, id=source.id + "-cf", failure=Failure("offroad", 6, (5.0, 3.0)))
    store.add(counterfactual, "test", {"log": log})
    summary = export_occ3d(store, tmp_path / "occ3d", progress=False)
    index = read_annotations(tmp_path / "occ3d")
    anchors = [int(e["id"][-3:]) for e in windows]
    assert len(index.scenes[log].samples) == anchors[-1] + 6 - (anchors[0] - 3) + 1
    assert len(index.scenes[other["log"]].samples) == 10 and len(index.scenes[counterfactual.id].samples) == 10
    assert index.scenes[counterfactual.id].split == "test" and summary["scenes"] == 3
    import_occ3d(
        tmp_path / "occ3d",
        tmp_path / "back",
        ImportConfig(preset="tiny", stride=anchors[1] - anchors[0], scenes=(log,)),
        workers=1,
        progress=False,
    )
    back = DatasetStore.open(tmp_path / "back")
    assert [e["id"] for e in back.entries()] == [e["id"] for e in windows]
    for e in windows:
        original, again = tiny_dataset.load_clip(e["id"]), back.load_clip(e["id"])
        assert (again.semantics[3] == original.semantics[3]).all(), "each anchor frame comes from its own window"
        np.testing.assert_allclose(again.ego_poses, original.ego_poses, atol=1e-3)
    cf_first = index.scenes[counterfactual.id].samples[0]
    np.testing.assert_allclose(cf_first.translation[:2], counterfactual.ego_poses[0, :2], atol=1e-5)


def test_imported_occ3d_keeps_scene_tokens_timestamps_and_masks(tmp_path: Path, occ3d_sample: Path) -> None:
    root = occ3d_root(tmp_path / "occ3d", {"scene-0042": (straight_poses(11), "val")}, occ3d_sample)
    import_occ3d(root, tmp_path / "store", workers=1, progress=False)
    export_occ3d(DatasetStore.open(tmp_path / "store"), tmp_path / "again", progress=False)
    original, again = read_annotations(root).scenes["scene-0042"], read_annotations(tmp_path / "again").scenes["scene-0042"]
    assert again.split == "val"
    assert [s.token for s in again.samples] == [s.token for s in original.samples]
    assert [s.timestamp_us for s in again.samples] == [s.timestamp_us for s in original.samples]
    for k, (a, b) in enumerate(zip(original.samples, again.samples)):
        sem_a, lidar_a, camera_a = load_occ3d_labels(root / a.gt_path)
        sem_b, lidar_b, camera_b = load_occ3d_labels(tmp_path / "again" / b.gt_path)
        assert (sem_a[lidar_b] == sem_b[lidar_b]).all() and not (lidar_b & ~lidar_a).any() and not (camera_b & ~camera_a).any()
        if k in (3, 4):  # the two anchor frames come back exactly
            assert (sem_a == sem_b).all() and (lidar_a == lidar_b).all() and (camera_a == camera_b).all()


def test_export_refusals(tmp_path: Path, tiny_dataset: DatasetStore) -> None:
    (tmp_path / "busy").mkdir()
    (tmp_path / "busy" / "notes.txt").write_text("mine")
    with pytest.raises(ValueError, match=r"holds \['notes.txt'\]; refusing"):
        export_occ3d(tiny_dataset, tmp_path / "busy", progress=False)
    with pytest.raises(ValueError, match="is the --data input"):
        export_occ3d(tiny_dataset, tiny_dataset.root, progress=False)
    with pytest.raises(ValueError, match="lies inside the --data input"):
        export_occ3d(tiny_dataset, tiny_dataset.root / "occ3d", progress=False)
    odd = DatasetStore.create(tmp_path / "odd", GridSpec((100, 100, 8), (0.8, 0.8, 0.8), (-40.0, -40.0, -2.0)), "odd")
    with pytest.raises(GridMismatchError, match="cannot be written on the Occ3D grid"):
        export_occ3d(odd, tmp_path / "out", progress=False)
    assert not (tmp_path / "out").exists()
