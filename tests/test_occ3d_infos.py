"""OccWorld / I²-World info files written by export-occ3d (adr1.occ3d.infos), read the way those peers read them.

The readers below follow the peers' loaders (facts read from their code, not their code):
OccWorld indexes ``infos[scene_name][i]`` and opens ``<data_path>/gts/<scene>/<token>/labels.npz``;
I²-World sorts one flat list by ``timestamp``, starts a sequence where ``prev`` is ``''``, finds a
sample's future as the following entries whose ``prev`` names the one before, and opens
``<occ_path>/labels.npz`` relative to its checkout.
"""

from __future__ import annotations

import dataclasses
import io
import math
import os
import pickle
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import pytest

from adr1.data import Clip, DatasetStore, Failure
from adr1.data.clip import driving_command
from adr1.occ3d.infos import I2WORLD_FILE, OCCWORLD_FILE, write_infos
from adr1.occ3d.layout import Occ3DScene, chain_samples, read_annotations, yaw_quaternion
from adr1.occ3d.writer import export_occ3d
from adr1.occupancy import TINY
from helpers.occ3d import static_world_clip

LIDAR_AHEAD_M = 0.943713  # nuScenes' LIDAR_TOP ahead of the rear axle: the calibration the files declare


class _PeerUnpickler(pickle.Unpickler):
    """Unpickles only what a plain info file needs: builtins' containers and ``numpy.array`` / ``numpy.zeros``."""

    allowed: ClassVar = {("numpy", "array"), ("numpy", "zeros")}

    def find_class(self, module: str, name: str) -> Any:
        assert (module, name) in self.allowed, f"the info file names {module}.{name}"
        return super().find_class(module, name)


def _load(path: Path) -> dict[str, Any]:
    return _PeerUnpickler(io.BytesIO(path.read_bytes())).load()


def _i2world_sequences(infos: list[dict[str, Any]], future: int = 6) -> list[list[tuple[int, list[int]]]]:
    """I²-World's view: the time-sorted list cut where ``prev`` is '', each index with the indices of its valid future frames."""
    ordered = sorted(infos, key=lambda e: e["timestamp"])
    assert ordered == infos, "written in the order I²-World sorts them"
    sequences: list[list[tuple[int, list[int]]]] = []
    for index, info in enumerate(ordered):
        if index == 0 or not info["prev"]:
            sequences.append([])
        found, last = [], info
        for i in range(future):
            candidate = ordered[min(index + i + 1, len(ordered) - 1)]
            if candidate["prev"] != last["token"]:
                break
            found.append(min(index + i + 1, len(ordered) - 1))
            last = candidate
        sequences[-1].append((index, found))
    return sequences


def _turning_clip(world: np.ndarray) -> tuple[Clip, np.ndarray]:
    """A fully valid TINY clip: 2 m per 0.5 s straight for 4 frames, then turning left by 0.25 rad per frame."""
    yaws = np.array([0.0, 0.0, 0.0, 0.0, 0.25, 0.5, 0.75, 1.0, 1.25, 1.5])
    xy = np.zeros((10, 2))
    for k in range(1, 10):
        xy[k] = xy[k - 1] + 2.0 * np.array([math.cos(yaws[k - 1]), math.sin(yaws[k - 1])])
    poses = np.column_stack([xy - xy[3], yaws]).astype(np.float32)
    clip = static_world_clip("turn-log-k003", world, poses, 4.0, "left")
    return clip, poses.astype(np.float64)


def _lidar_point(poses: np.ndarray, i: int, k: int) -> np.ndarray:
    """The lidar origin at pose k in the lidar frame of pose i (x to the right, y forward), by planar geometry."""
    origin = poses[:, :2] + LIDAR_AHEAD_M * np.column_stack([np.cos(poses[:, 2]), np.sin(poses[:, 2])])
    d = origin[k] - origin[i]
    c, s = math.cos(poses[i, 2]), math.sin(poses[i, 2])
    forward, left = c * d[0] + s * d[1], -s * d[0] + c * d[1]
    return np.array([-left, forward])


def test_turning_window_trajectories_and_commands(tmp_path: Path) -> None:
    world = np.full(TINY.shape, 17, np.uint8)
    world[..., 0] = 11
    clip, poses = _turning_clip(world)
    store = DatasetStore.create(tmp_path / "store", TINY, "hand")
    store.add(clip, "train", {"log": "turn-log", "anchor_keyframe": 3})
    summary = export_occ3d(store, tmp_path / "occ3d", progress=False)
    assert summary["infos"]["i2world_samples"] == {"train": 10, "val": 0}
    assert summary["infos"]["occworld_scenes"] == {"train": 0, "val": 0} and summary["infos"]["occworld_short_scenes"] == 1
    infos = _load(tmp_path / "occ3d" / I2WORLD_FILE.format(split="train"))["infos"]
    assert _load(tmp_path / "occ3d" / OCCWORLD_FILE.format(split="train"))["infos"] == {}, "10 samples < OccWorld's 16"
    [sequence] = _i2world_sequences(infos)
    assert [len(found) for _, found in sequence] == [6, 6, 6, 6, 5, 4, 3, 2, 1, 0]
    commands = set()
    for i, info in enumerate(infos):
        assert info["scene_name"] == "turn-log" and info["occ_path"].split("/")[-2] == "turn-log"
        np.testing.assert_allclose(info["ego2global_translation"][:2], poses[i, :2], atol=1e-5)
        ahead = [min(i + j, 9) for j in range(7)]
        steps = np.diff([_lidar_point(poses, i, k) for k in ahead], axis=0)
        trajs = info["gt_ego_fut_trajs"]
        assert trajs.dtype == np.float32 and trajs.shape == (6, 2)
        np.testing.assert_allclose(trajs, steps, atol=1e-4)
        np.testing.assert_array_equal(info["gt_ego_fut_masks"], [1.0 if i + j <= 9 else 0.0 for j in range(1, 7)])
        if i == 3:  # the anchor: straight ahead (lidar +y) by 2 m, then the turn bends the steps to the left (-x)
            np.testing.assert_allclose(trajs[0], [-LIDAR_AHEAD_M * math.sin(0.25), 2.0 + LIDAR_AHEAD_M * (math.cos(0.25) - 1)], atol=1e-4)
        command = driving_command(-float(np.sum(steps[:, 0])))  # ours: lateral offset to the left, strict 2 m
        expected = {"right": [1, 0, 0], "left": [0, 1, 0], "straight": [0, 0, 1]}[command]
        np.testing.assert_array_equal(info["gt_ego_fut_cmd"], expected)
        np.testing.assert_array_equal(info["pose_mode"], expected)
        commands.add(command)
        past = [max(i + j, 0) for j in (-2, -1, 0)]
        if i >= 2:
            np.testing.assert_allclose(info["gt_ego_his_trajs"], np.diff([_lidar_point(poses, i, k) for k in past], axis=0), atol=1e-4)
        speed = float(np.hypot(*(poses[max(i, 1), :2] - poses[max(i, 1) - 1, :2]))) / 0.5
        assert info["gt_ego_lcf_feat"][[0, 1, 7]] == pytest.approx([0.0, speed, speed], abs=1e-4)
        yaw_rate = (poses[max(i, 1), 2] - poses[max(i, 1) - 1, 2]) / 0.5
        assert info["gt_ego_lcf_feat"][4] == pytest.approx(yaw_rate, abs=1e-4)
    assert commands == {"left", "straight"}, "the window turns left within 3 s of its first samples, not of its last"
    np.testing.assert_allclose(infos[0]["gt_ego_his_trajs"], [[0.0, 2.0], [0.0, 2.0]], atol=1e-4)  # extrapolated backwards


def test_export_scenes_load_like_the_peers(tmp_path: Path, tiny_dataset: DatasetStore) -> None:
    entries = [e for e in tiny_dataset.entries() if e["split"] != "test"]
    log = entries[0]["log"]
    windows = [e for e in entries if e["log"] == log][:3]
    store = DatasetStore.create(tmp_path / "store", TINY, "mix")
    for e in windows:
        store.add(tiny_dataset.load_clip(e["id"]), e["split"], {"log": e["log"]})
    source = tiny_dataset.load_clip(windows[1]["id"])
    counterfactual = dataclasses.replace(source, id=source.id + "-cf", failure=Failure("offroad", 6, (5.0, 3.0)))
    store.add(counterfactual, "test", {"log": log})
    out = tmp_path / "project" / "data" / "nuscenes"
    summary = export_occ3d(store, out, progress=False)
    index = read_annotations(out)
    split = windows[0]["split"]
    log_samples = index.scenes[log].samples
    assert len(log_samples) >= 16 and summary["infos"]["occworld_scenes"][split] == 1

    occworld = _load(out / OCCWORLD_FILE.format(split=split))["infos"]
    assert list(occworld) == [log] and [i["token"] for i in occworld[log]] == [s.token for s in log_samples]
    for info, sample in zip(occworld[log], log_samples):
        label = os.path.join(out, f"gts/{log}/{info['token']}/labels.npz")  # OccWorld: data_path + gts/<scene>/<token>
        assert Path(label) == index.labels_path(sample) and Path(label).is_file()
        assert info["pose_mode"].shape == (3,) and info["cams"] == {} and len(info["lidar2ego_rotation"]) == 4

    test_infos = _load(out / I2WORLD_FILE.format(split="test"))["infos"]
    assert [i["token"] for i in test_infos] == [s.token for s in index.scenes[counterfactual.id].samples]
    assert _load(out / OCCWORLD_FILE.format(split="test"))["infos"] == {}, "a 10-frame counterfactual scene is too short for OccWorld"
    flat = _load(out / I2WORLD_FILE.format(split=split))["infos"]
    sequences = _i2world_sequences(flat)
    assert len(sequences) == 1 and len(flat) == len(log_samples)
    tokens = [s.token for s in log_samples]
    for index_, found in sequences[0]:
        assert [flat[j]["token"] for j in found] == tokens[index_ + 1 : index_ + 7]
    for info in flat + test_infos:
        labels = tmp_path / "project" / info["occ_path"] / "labels.npz"  # I²-World: relative to its checkout
        assert labels.is_file()
        assert info["gt_boxes"].shape == (0, 7) and info["gt_agent_fut_trajs"].shape == (0, 12) and info["valid_flag"].dtype == bool

    store_without_test = DatasetStore.create(tmp_path / "store2", TINY, "again")
    store_without_test.add(source, windows[1]["split"], {"log": log})
    export_occ3d(store_without_test, out, progress=False)  # an earlier export with its info files is overwritten
    assert not (out / I2WORLD_FILE.format(split="test")).exists() and not (out / OCCWORLD_FILE.format(split="test")).exists()


def _scene(name: str, start_us: int, n: int = 3, gt_path: str | None = None) -> Occ3DScene:
    tokens = [f"{name}-{k}" for k in range(n)]
    poses = [((2.0 * k, 0.0, 0.0), yaw_quaternion(0.0)) for k in range(n)]
    paths = [gt_path] * n if gt_path else None
    return Occ3DScene(name, "train", chain_samples(name, tokens, [start_us + 500_000 * k for k in range(n)], poses, paths))


def test_infos_refuse_what_the_peers_would_misread(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="scenes 'a' and 'b' overlap in time"):
        write_infos(tmp_path, [_scene("a", 0), _scene("b", 600_000)])
    with pytest.raises(ValueError, match=r"has gt_path 'elsewhere/labels\.npz'; OccWorld and I²-World read 'gts/c/c-0/labels\.npz'"):
        write_infos(tmp_path, [_scene("c", 0, gt_path="elsewhere/labels.npz")])
    summary = write_infos(tmp_path, [_scene("a", 0), _scene("b", 10_000_000)], occworld_min_samples=3)
    assert summary["occworld_scenes"]["train"] == 2 and summary["i2world_samples"]["train"] == 6
    sequences = _i2world_sequences(_load(tmp_path / I2WORLD_FILE.format(split="train"))["infos"])
    assert [[len(found) for _, found in sequence] for sequence in sequences] == [[2, 1, 0], [2, 1, 0]]
