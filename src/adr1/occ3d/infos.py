"""The info files OccWorld and I²-World train from, written beside an Occ3D export (never read back by adr1).

Both peers read the labels of ``gts/<scene>/<token>/labels.npz`` but take scenes, sample order,
ego poses and ego trajectories from pickled info files that they build from nuScenes' devkit
tables. This module writes those files from the scenes of an export
(:class:`~adr1.occ3d.layout.Occ3DScene`: tokens, timestamps, ego → global poses, labels paths),
so nothing else is needed to train them on our data:

- OccWorld (``dataset/dataset.py``, ``nuScenesSceneDatasetLidar``) reads
  ``nuscenes_infos_{train,val}_temporal_v3_scene.pkl``: ``{'infos': {scene_name: [info, ...]}}``,
  the samples of a scene in time order. A training item is ``return_len + offset`` consecutive
  samples of one scene (16 in its world-model config, 10 in its VQ-VAE config); labels come from
  ``<data_path>/gts/<scene_name>/<info['token']>/labels.npz``; per frame it takes
  ``info['gt_ego_fut_trajs'][0]`` (the displacement to the next sample) and ``info['pose_mode']``,
  and for the frame 6 before the last ``token``, ``ego2global_*``, ``lidar2ego_*`` and ``cams``.
  Shorter scenes would crash its sampler (and its item metadata reads the 5th sample), so only
  scenes of at least ``occworld_min_samples`` samples are written to its files.
- I²-World (``mmdet3d/datasets/nuscenes_world_dataset.py``, ``NuScenesWorldDataset``) reads
  ``world-nuscenes_infos_{train,val}.pkl``: ``{'infos': [info, ...], 'metadata': {'version': ...}}``,
  one flat list that it sorts by ``timestamp``; a sequence starts where ``prev`` is ``''`` and the
  future frames of a sample are the following list entries whose ``prev`` names the one before.
  It opens ``<occ_path>/labels.npz`` and takes the scene name from ``occ_path``'s second-last part;
  it reads ``ego2global_*``, ``lidar2ego_*``, ``pose_mat``, ``ego_from_sensor``, ``gt_ego_fut_trajs``,
  ``gt_ego_fut_cmd``, ``gt_ego_lcf_feat`` (items 0, 1, 4), ``can_bus``, ``sweeps``, ``lidar_path`` and
  the box fields. Every scene is written there (short ones too: it masks missing futures).

Both files hold the same per-sample dicts, with the fields and conventions of I²-World's
converter (``tools/data_converter/nuscenes_converter.py``, the VAD-style trajectory fields):

- frames: ``ego2global_translation`` (m) / ``ego2global_rotation`` (w, x, y, z) are the export's
  ego poses (rear axle, x forward, y left). The lidar frame of nuScenes' ``LIDAR_TOP`` has x to
  the right and y forward; trajectories are positions of the lidar origin in the current sample's
  lidar frame, metres, as float32.
- ``gt_ego_fut_trajs`` float32[6, 2]: per-step displacements of the next 6 samples (3 s); past a
  scene's end the last pose repeats (displacement 0) and ``gt_ego_fut_masks`` float32[6] is 0.
- ``gt_ego_his_trajs`` float32[2, 2]: per-step displacements over the 2 samples before the current
  one, ending at it; missing samples are extrapolated backwards at the first step's displacement.
- ``gt_ego_fut_cmd`` float32[3], one-hot (turn right, turn left, straight) by the lidar x of the
  last future position (beyond +2 m right, -2 m left); ``pose_mode`` is the same vector (OccWorld's
  pkl builder is not published; its pose encoder takes a 3-mode one-hot, taken to be this).
- ``gt_ego_lcf_feat`` float32[9]: ``vx, vy, ax, ay, w, length, width, v0, kappa``.

Approximated: ``lidar2ego`` is one fixed calibration for every sample, nuScenes' nominal
``LIDAR_TOP`` mounting (0.943713 m ahead of the rear axle, 1.84023 m up, yawed -90°; its small roll
and pitch dropped); no cameras (``cams = {}``), sweeps, lidar file or CAN bus (``can_bus`` is 18
zeros, the converter's own value for scenes without CAN data); no boxes (every box field empty,
``N = 0``); in ``gt_ego_lcf_feat`` the velocity is the speed along the lidar's forward axis
(``vx = 0``, ``vy = v0 =`` the backward difference of the ego positions over the timestamps), ``w``
the yaw rate (backward difference), ``ax`` the change of that speed, ``ay = v0 * w``,
``kappa = w / v0`` (0 below 0.1 m/s), and ``length``/``width`` our ego's (NAVSIM's vehicle).

Pickles: the peers load these files with ``pickle`` / ``mmcv.load`` (no other format). Arrays are
pickled as ``numpy.array(list, dtype)`` (``numpy.zeros`` when empty), so the files name no private
NumPy module and load under NumPy 1.x (the peers' environments) as well as 2.x.
"""

from __future__ import annotations

import copyreg
import hashlib
import io
import itertools
import math
import os
import pickle
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from adr1.io.atomic import atomic_write_bytes
from adr1.occ3d.layout import GTS_DIR, Occ3DScene, default_gt_path, yaw_quaternion
from adr1.occupancy.ego import EgoSpec
from adr1.occupancy.warp import invert_transform, matrix_from_quaternion, matrix_to_pose, wrap_angle

SPLITS = ("train", "val", "test")
OCCWORLD_FILE = "nuscenes_infos_{split}_temporal_v3_scene.pkl"
"""OccWorld's info file of one split (its configs read train and val from ``data/``)."""
I2WORLD_FILE = "world-nuscenes_infos_{split}.pkl"
"""I²-World's info file of one split (its configs read train and val from ``data/nuscenes/``)."""
INFO_FILES = tuple(name.format(split=split) for name in (OCCWORLD_FILE, I2WORLD_FILE) for split in SPLITS)
"""Every file this module may write into an export's root."""
DATA_ROOT = "./data/nuscenes"
"""Prefix of ``occ_path``: where I²-World's README places the Occ3D root (``gts/``), relative to its checkout."""
OCCWORLD_MIN_SAMPLES = 16
"""Samples per scene OccWorld's longest config draws at once (world model: ``return_len_train + 1``)."""
FUTURE_STEPS = 6
HISTORY_STEPS = 2
LIDAR2EGO_TRANSLATION = (0.943713, 0.0, 1.84023)
"""nuScenes' ``LIDAR_TOP`` position on the ego (m, rear-axle frame): the fixed calibration written for every sample."""
LIDAR2EGO_ROTATION = yaw_quaternion(-0.5 * math.pi)
"""Lidar → ego rotation (w, x, y, z): lidar x points to the ego's right, lidar y forward (nuScenes' mounting, level)."""
COMMANDS = {"right": (1.0, 0.0, 0.0), "left": (0.0, 1.0, 0.0), "straight": (0.0, 0.0, 1.0)}
"""The peers' one-hot driving command: right if the last future lidar x is >= 2 m, left if <= -2 m."""
COMMAND_THRESHOLD_M = 2.0
MIN_CURVATURE_SPEED = 0.1
"""m/s below which ``kappa`` is written 0."""
CAN_BUS_SIZE = 18
METADATA = {"version": "adr1-occ3d-export"}


def ego_from_lidar() -> np.ndarray:
    """float64[4, 4]: points of the lidar frame into the ego frame (the fixed calibration)."""
    return matrix_from_quaternion(np.array(LIDAR2EGO_TRANSLATION), np.array(LIDAR2EGO_ROTATION))


def scene_token(name: str) -> str:
    """A deterministic 32-hex-digit scene token (like nuScenes') for scene ``name``."""
    return hashlib.sha1(f"adr1-scene:{name}".encode()).hexdigest()[:32]


def _command(lateral_right_m: float) -> str:
    if lateral_right_m >= COMMAND_THRESHOLD_M:
        return "right"
    return "left" if lateral_right_m <= -COMMAND_THRESHOLD_M else "straight"


def _ego_motion(world_from_ego: np.ndarray, times_s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Speed (m/s), yaw rate (rad/s) and longitudinal acceleration (m/s²) per sample by backward differences.

    A scene's first sample takes the forward step to the second; a one-sample scene is at rest.
    """
    n = len(times_s)
    if n < 2:
        return np.zeros(n), np.zeros(n), np.zeros(n)
    poses = matrix_to_pose(world_from_ego)
    dt = np.diff(times_s)
    step_speed = np.hypot(*np.diff(poses[:, :2], axis=0).T) / dt
    step_rate = wrap_angle(np.diff(poses[:, 2])) / dt
    speed = np.concatenate([step_speed[:1], step_speed])
    rate = np.concatenate([step_rate[:1], step_rate])
    accel = np.concatenate([[0.0], np.diff(speed) / dt])
    return speed, rate, accel


def _empty_boxes() -> dict[str, Any]:
    """The box and agent fields with no boxes (the shapes of the peers' converter for N = 0)."""
    return {
        "gt_boxes": np.zeros((0, 7)),
        "gt_names": np.zeros(0, dtype="<U32"),
        "gt_velocity": np.zeros((0, 2)),
        "num_lidar_pts": np.zeros(0, dtype=np.int64),
        "num_radar_pts": np.zeros(0, dtype=np.int64),
        "valid_flag": np.zeros(0, dtype=bool),
        "gt_agent_fut_trajs": np.zeros((0, 2 * FUTURE_STEPS), np.float32),
        "gt_agent_fut_masks": np.zeros((0, FUTURE_STEPS), np.float32),
        "gt_agent_lcf_feat": np.zeros((0, 9), np.float32),
        "gt_agent_fut_yaw": np.zeros((0, FUTURE_STEPS), np.float32),
        "gt_agent_fut_goal": np.zeros(0, np.float32),
        "ann_infos": ([], []),
    }


def sample_infos(scene: Occ3DScene, data_root: str = DATA_ROOT, ego: EgoSpec | None = None) -> list[dict[str, Any]]:
    """The info dict of every sample of ``scene``, in time order (see the module docstring for the fields).

    Raises ``ValueError`` when a sample's labels are not at ``gts/<scene>/<token>/labels.npz``
    (OccWorld builds that path itself from the scene name and the token).
    """
    ego = ego or EgoSpec()
    samples = scene.samples
    for s in samples:
        if s.gt_path != default_gt_path(scene.name, s.token):
            raise ValueError(
                f"peer info files: sample {s.token!r} of scene {scene.name!r} has gt_path {s.gt_path!r}; OccWorld and"
                f" I²-World read {default_gt_path(scene.name, s.token)!r}"
            )
    n = len(samples)
    world_from_ego = np.stack([s.world_from_ego for s in samples])
    lidar = ego_from_lidar()
    world_from_lidar = world_from_ego @ lidar
    lidar_from_world = invert_transform(world_from_lidar)
    origins = world_from_lidar[:, :3, 3]
    times = np.array([s.timestamp_us for s in samples], dtype=np.float64) * 1e-6
    speed, rate, accel = _ego_motion(world_from_ego, times)
    infos = []
    for i, s in enumerate(samples):
        rotation, translation = lidar_from_world[i, :3, :3], lidar_from_world[i, :3, 3]
        future = (origins[[min(i + j, n - 1) for j in range(FUTURE_STEPS + 1)]] @ rotation.T + translation)[:, :2]
        history = np.zeros((HISTORY_STEPS + 1, 3))
        step = np.zeros(3)
        for m in range(HISTORY_STEPS, -1, -1):
            k = i - HISTORY_STEPS + m
            if k >= 0:
                history[m] = origins[k]
                step = origins[k + 1] - origins[k] if k + 1 < n else np.zeros(3)
            else:
                history[m] = history[m + 1] - step
        past = (history @ rotation.T + translation)[:, :2]
        command = np.array(COMMANDS[_command(float(future[-1, 0]))], np.float32)
        v, w = float(speed[i]), float(rate[i])
        lcf = [0.0, v, float(accel[i]), v * w, w, ego.length, ego.width, v, w / v if v >= MIN_CURVATURE_SPEED else 0.0]
        infos.append(
            {
                "token": s.token,
                "prev": s.prev,
                "next": s.next,
                "timestamp": s.timestamp_us,
                "scene_name": scene.name,
                "scene_token": scene_token(scene.name),
                "occ_path": f"{data_root}/{GTS_DIR}/{scene.name}/{s.token}",
                "lidar_path": "",
                "sweeps": [],
                "cams": {},
                "can_bus": np.zeros(CAN_BUS_SIZE),
                "map_location": "adr1",
                "lidar2ego_translation": list(LIDAR2EGO_TRANSLATION),
                "lidar2ego_rotation": list(LIDAR2EGO_ROTATION),
                "ego2global_translation": list(s.translation),
                "ego2global_rotation": list(s.rotation),
                "pose_mat": world_from_lidar[i],
                "ego_from_sensor": lidar,
                "global_from_ego": world_from_ego[i],
                "fut_valid_flag": i + FUTURE_STEPS <= n - 1,
                "gt_ego_fut_trajs": np.diff(future, axis=0).astype(np.float32),
                "gt_ego_fut_masks": np.array([1.0 if i + j <= n - 1 else 0.0 for j in range(1, FUTURE_STEPS + 1)], np.float32),
                "gt_ego_fut_cmd": command,
                "pose_mode": command.copy(),
                "gt_ego_his_trajs": np.diff(past, axis=0).astype(np.float32),
                "gt_ego_lcf_feat": np.array(lcf, np.float32),
                **_empty_boxes(),
            }
        )
    return infos


def _reduce_array(array: np.ndarray) -> tuple[Any, tuple[Any, ...]]:
    """Pickle an array as a call of public NumPy (``numpy.array`` / ``numpy.zeros``), readable by NumPy 1.x and 2.x."""
    if array.size == 0:
        return np.zeros, (array.shape, array.dtype.str)
    return np.array, (array.tolist(), array.dtype.str)


def pickle_bytes(obj: Any) -> bytes:
    """``obj`` (dicts, lists, tuples, strings, numbers, arrays) as a protocol-4 pickle with arrays reduced by :func:`_reduce_array`."""
    buffer = io.BytesIO()
    pickler = pickle.Pickler(buffer, protocol=4)
    pickler.dispatch_table = {**copyreg.dispatch_table, np.ndarray: _reduce_array}
    pickler.dump(obj)
    return buffer.getvalue()


def _time_ordered(infos: list[dict[str, Any]], file: str) -> list[dict[str, Any]]:
    """The infos sorted by timestamp as I²-World sorts them, checked to keep every scene's samples contiguous."""
    ordered = sorted(infos, key=lambda info: info["timestamp"])
    for before, info in itertools.pairwise(ordered):
        if info["prev"] and info["prev"] != before["token"]:
            first, second = sorted((before["scene_name"], info["scene_name"]))
            raise ValueError(
                f"{file}: I²-World sorts all samples by timestamp and takes a sample's future from the entries after it,"
                f" but scenes {first!r} and {second!r} overlap in time"
            )
    return ordered


def write_infos(
    root: str | os.PathLike[str],
    scenes: Iterable[Occ3DScene],
    *,
    data_root: str = DATA_ROOT,
    occworld_min_samples: int = OCCWORLD_MIN_SAMPLES,
) -> dict[str, Any]:
    """Write OccWorld's and I²-World's info files of ``scenes`` into ``root``, atomically; returns a summary.

    Train and val files are always written, test files only when a scene is in the test split
    (a stale one from an earlier export is removed); scenes in no split are in no file. The
    summary gives the files written, the scenes per split in OccWorld's files, the scenes too
    short for them, and the samples per split in I²-World's files.
    """
    root = Path(root)
    by_split: dict[str, list[tuple[Occ3DScene, list[dict[str, Any]]]]] = {split: [] for split in SPLITS}
    for scene in scenes:
        if scene.split in by_split:
            by_split[scene.split].append((scene, sample_infos(scene, data_root)))
    files: list[str] = []
    occworld_scenes: dict[str, int] = {}
    i2world_samples: dict[str, int] = {}
    short = 0
    for split, members in by_split.items():
        names = (OCCWORLD_FILE.format(split=split), I2WORLD_FILE.format(split=split))
        if split == "test" and not members:
            for name in names:
                (root / name).unlink(missing_ok=True)
            continue
        occworld = {scene.name: infos for scene, infos in members if len(scene.samples) >= occworld_min_samples}
        flat = _time_ordered([info for _, infos in members for info in infos], names[1])
        short += len(members) - len(occworld)
        atomic_write_bytes(root / names[0], pickle_bytes({"infos": occworld, "metadata": dict(METADATA)}))
        atomic_write_bytes(root / names[1], pickle_bytes({"infos": flat, "metadata": dict(METADATA)}))
        files.extend(names)
        occworld_scenes[split], i2world_samples[split] = len(occworld), len(flat)
    return {
        "files": files,
        "occworld_scenes": occworld_scenes,
        "occworld_short_scenes": short,
        "occworld_min_samples": occworld_min_samples,
        "i2world_samples": i2world_samples,
    }
