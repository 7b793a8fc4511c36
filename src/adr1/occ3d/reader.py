"""``adr1 import-occ3d``: Occ3D-nuScenes scenes cut into Scenarios and Clips in their anchor frames, stored as a DatasetStore.

Each scene's samples, in ``prev`` / ``next`` order, are cut into sliding windows of
``history + future`` keyframes (4 + 6 at 2 Hz by default), anchored at the last history frame
and ``stride`` keyframes apart; a scene with fewer samples than one window yields nothing.
Every frame of a window, stored by Occ3D in its own ego frame, is brought into the anchor
frame by the rigid warp ``O'(v') = O(T v')`` with ``T = inv(world_from_ego[k]) @
world_from_ego[anchor]`` from the full 3D ego poses, nearest label; anchor voxels that fall
outside frame ``k``'s grid are free and ``valid`` = False there. ``valid`` is geometric
coverage only: Occ3D's ``mask_lidar`` / ``mask_camera`` are warped the same way and stored
beside the clip (see :func:`load_visibility`), never folded into ``valid``.

Per window, in the anchor frame: ``ego_poses`` are the 3D ego poses projected to
``(x, y, yaw)``; ``ego_speed`` is the velocity along the heading and ``ego_accel`` its time
derivative, both by backward differences over the scene's timestamps, so no value at a frame
depends on a later one (:func:`ego_motion`); ``command`` follows NAVSIM's rule on the scene's
pose :data:`COMMAND_KEYFRAMES` keyframes after the anchor (t + 4 s, the procedural expert's
rule), or on its last pose, tagged ``command_short_horizon``, when the scene ends sooner;
``route`` is the ego's past path up to the anchor extended straight ahead to the grid's edge
(:func:`past_route`), never the future path, since nuScenes has no map route without its map
expansion; ``speed_limit`` is a fixed default (Occ3D carries none); the ``ego`` channel is
stamped at the poses, standing on the flat-ground top raised by the frame's height relative
to the anchor. Agents and instances come from nuScenes annotations when a nuScenes root is
given, else from :func:`adr1.occupancy.instances.decompose_instances`; their velocities
are backward differences too. The command is the one field of the history's view that is
taken from the future, on purpose: it is the intention signal a planner is given.

Scenarios: a window whose scene goes on 8 keyframes (4 s) past its anchor is stored as a
:class:`~adr1.data.clip.Scenario` — the same clip plus the drivable area, the agents' true
futures at 10 Hz, static objects and the expert trajectory (:mod:`adr1.occ3d.scenarios` says
how each is derived) — so that ``adr1 evaluate``, ``curate``, ``pretrain-policy`` and ``refine``
run on the import; the other windows (up to 2 keyframes, the last 1 s, before a scene's end
with the default F = 6) stay Clips. A scenario file is a clip file with more fields, so
everything that reads clips reads both.

Splits: scenes in ``train_split`` go to train, ``val_split`` to val (a ``test_fraction`` of
them, chosen by a hash of the scene name, to test), ``test_split`` to test; scenes in no
split list are skipped and counted. Reruns resume: windows already stored are skipped.
"""

from __future__ import annotations

import errno
import hashlib
import math
import os
import re
import time
from collections import Counter
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import shapely
from tqdm import tqdm

from adr1.config import Config, ConfigError, choices, to_dict
from adr1.data.clip import FRAME_DT, FUTURE, HISTORY, PLAN_POSES, AgentTable, Clip, Scenario, driving_command
from adr1.data.parallel import ordered_map
from adr1.data.store import DatasetStore, confined_path, write_item
from adr1.data.store_summary import CLASS_COUNTS_KEY, class_fractions, current_frame_counts, stored_class_counts
from adr1.io.atomic import atomic_write_bytes
from adr1.io.npz import ClipFileError, NpzReader, npz_bytes
from adr1.occ3d.frame import load_occ3d_labels
from adr1.occ3d.layout import Occ3DScene, read_annotations
from adr1.occ3d.nuscenes_instances import SampleBoxes, annotation_instances, open_nuscenes, sample_boxes
from adr1.occ3d.scenarios import (
    SCENARIO_KEYFRAMES,
    expert_trajectory,
    frame_drivable,
    keyframe_futures,
    static_objects,
    window_drivable,
)
from adr1.occupancy.classes import FREE
from adr1.occupancy.convert import convert_mask, convert_semantics
from adr1.occupancy.ego import FLAT_GROUND_TOP_Z, stamp_ego
from adr1.occupancy.grid import GRID_PRESETS, OCC3D, GridSpec, grid_preset
from adr1.occupancy.instances import decompose_instances
from adr1.occupancy.warp import anchor_transforms, invert_transform, matrix_to_pose, warp_sequence

SOURCE = "occ3d-nuscenes"
"""``Clip.source`` of imported clips."""
DEFAULT_SPEED_LIMIT = 13.9
"""m/s (50 km/h, the urban limit in Boston and Singapore) given to every clip: Occ3D carries no speed limit."""
ROUTE_MARGIN_M = 20.0
"""Metres beyond the grid's x/y range: how far back the past path is kept and how far ahead the route runs."""
ROUTE_SPACING_M = 0.25
"""Smallest distance (m) between consecutive route points; closer samples (a waiting ego) are dropped."""
COMMAND_KEYFRAMES = PLAN_POSES
"""Keyframes after the anchor of the pose the command is read from: 8 at 2 Hz, t + 4 s (NAVSIM's final plan pose)."""
SHORT_COMMAND_TAG = "command_short_horizon"
"""Tag of a clip whose scene ends before t + 4 s, so that its command was read from the scene's last pose."""
DT_TOLERANCE_S = 0.1
"""A window whose keyframes are further than this (s) from 0.5 s apart is tagged ``irregular_frame_dt``."""
VISIBILITY_DIR = "visibility"
"""Folder of the store holding each imported clip's warped Occ3D masks (``<id>.npz``)."""
_LIDAR_BIT, _CAMERA_BIT = 5, 6
"""Semantics (0..17) use bits 0-4 of a packed voxel; the two masks ride along in bits 5 and 6 through one warp."""
_CLASS_BITS = np.uint8((1 << _LIDAR_BIT) - 1)


@dataclass(frozen=True)
class ImportConfig(Config):
    """How scenes become clips: grid preset, window shape and stride, defaults, instance settings."""

    preset: str = field(default="occ3d", metadata=choices(sorted(GRID_PRESETS)))
    """Grid preset of the stored clips."""
    stride: int = 1
    """Keyframes between window anchors."""
    history: int = HISTORY
    """History keyframes per window, the anchor included."""
    future: int = FUTURE
    """Future keyframes per window."""
    speed_limit: float = DEFAULT_SPEED_LIMIT
    """m/s: the speed limit given to every clip (Occ3D carries none)."""
    test_fraction: float = 0.0
    """Share of val scenes moved to test (by scene-name hash)."""
    scenes: tuple[str, ...] = ()
    """Import only these scene names (none: every scene)."""
    eps_m: float | None = None
    """m: DBSCAN's neighbourhood radius of the instance decomposition without nuScenes (none: two voxel edges)."""
    min_samples: int = 2
    """DBSCAN's core-point count of the instance decomposition without nuScenes."""
    gate_m: float = 6.0
    """m: the largest xy distance between a track's predicted position and a cluster it may take (decomposition without nuScenes)."""

    def __post_init__(self) -> None:
        grid_preset(self.preset)
        for name in ("stride", "history", "future", "min_samples"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ConfigError(f"import-occ3d: {name} must be an integer >= 1, got {value!r}")
        if not (math.isfinite(self.speed_limit) and self.speed_limit >= 0):
            raise ConfigError(f"import-occ3d: speed_limit must be a finite number >= 0 (m/s), got {self.speed_limit!r}")
        if not 0.0 <= self.test_fraction <= 1.0:
            raise ConfigError(f"import-occ3d: test_fraction must lie in [0, 1], got {self.test_fraction!r}")
        for name in ("eps_m", "gate_m"):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value > 0):
                raise ConfigError(f"import-occ3d: {name} must be a finite distance > 0 (m), got {value!r}")


def window_anchors(n_samples: int, history: int, future: int, stride: int) -> list[int]:
    """Anchor sample indices of the windows of a scene with ``n_samples`` keyframes.

    The first anchor is sample ``history - 1``, but never sample 0: the ego speed at t is a
    backward difference and needs a sample before the anchor (this matters for
    ``history = 1`` only).
    """
    return list(range(max(history - 1, 1), n_samples - future, stride))


def has_scenario(n_samples: int, anchor: int) -> bool:
    """Whether the window anchored at ``anchor`` of a scene of ``n_samples`` keyframes is a Scenario (4 s of future), not only a Clip."""
    return anchor + SCENARIO_KEYFRAMES < n_samples


_UNSAFE = re.compile(r"[^A-Za-z0-9._-]")


def clip_id_for(scene: str, anchor: int) -> str:
    """The stored id of the window of ``scene`` anchored at sample ``anchor``: ``<scene>-k<anchor:03d>``.

    Characters a file name cannot hold become ``_``.
    """
    safe = _UNSAFE.sub("_", scene)
    if not safe[:1].isalnum():
        safe = "s" + safe
    return f"{safe}-k{anchor:03d}"


def scene_split(scene: Occ3DScene, test_fraction: float) -> str | None:
    """The store split of ``scene``: its Occ3D split, with a ``test_fraction`` of val scenes moved to test by name hash."""
    if scene.split == "val" and test_fraction > 0.0:
        u = int(hashlib.sha1(scene.name.encode("utf-8")).hexdigest()[:8], 16) / 2**32
        return "test" if u < test_fraction else "val"
    return scene.split


def _pack(semantics: np.ndarray, mask_lidar: np.ndarray, mask_camera: np.ndarray) -> np.ndarray:
    return semantics | (mask_lidar.astype(np.uint8) << _LIDAR_BIT) | (mask_camera.astype(np.uint8) << _CAMERA_BIT)


def load_scene_frames(paths: Sequence[str | os.PathLike[str]]) -> np.ndarray:
    """The labels files of a scene as packed uint8[N, 200, 200, 16] (semantics | lidar << 5 | camera << 6)."""
    return np.stack([_pack(*load_occ3d_labels(p)) for p in paths])


def ego_motion(world_from_ego: np.ndarray, times_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(speed, accel)`` float64[N] of a pose sequence: velocity along the heading (m/s) and its derivative (m/s^2).

    Backward differences over the timestamps ``times_s`` float[N] (s), so that sample ``k``
    reads samples ``k - 1`` and ``k`` only: ``speed[k]`` is the displacement from ``k - 1`` to
    ``k`` over their time gap, projected on the heading at ``k``; ``accel[k] = (speed[k] -
    speed[k - 1]) / (t[k] - t[k - 1])``. The first sample has no predecessor: its speed is the
    forward difference to sample 1 (projected on its own heading) and its acceleration 0,
    which makes ``accel[1]`` about 0 too. The poses are ``world_from_ego`` float[N, 4, 4]
    with N >= 2.
    """
    pose = matrix_to_pose(world_from_ego)
    dt = np.diff(times_s)
    velocity = np.diff(pose[:, :2], axis=0) / dt[:, None]
    velocity = np.concatenate([velocity[:1], velocity])
    speed = velocity[:, 0] * np.cos(pose[:, 2]) + velocity[:, 1] * np.sin(pose[:, 2])
    accel = np.concatenate([[0.0], np.diff(speed) / dt])
    return speed, accel


def past_route(anchor_from_scene: np.ndarray, anchor: int, grid: GridSpec) -> np.ndarray:
    """The route of the window anchored at ``anchor``: float32[N, 2] (m, anchor frame), from the past only.

    The ego's positions ``anchor_from_scene[:anchor, :2, 3]`` (the scene's poses in the anchor
    frame) walked back from the anchor, skipping those within :data:`ROUTE_SPACING_M` of the
    last point kept (a waiting ego) and stopping at the first that is not behind the anchor
    (x >= 0) or not inside the grid's x/y range plus :data:`ROUTE_MARGIN_M`; then the anchor
    (the origin) and the point straight ahead along the anchor heading at the grid's front
    edge plus the margin. Leaving out a stretch of the past that lies ahead of the anchor (an
    ego that reversed, or turned round) keeps the route running forward through the origin.
    No sample after the anchor is read.
    """
    lo_xy = np.array(grid.range_min[:2]) - ROUTE_MARGIN_M
    hi_xy = np.array(grid.range_max[:2]) + ROUTE_MARGIN_M
    kept = [np.zeros(2)]
    for p in anchor_from_scene[:anchor, :2, 3][::-1]:
        if np.hypot(*(p - kept[-1])) < ROUTE_SPACING_M:
            continue
        if not (p[0] < 0.0 and (p > lo_xy).all() and (p < hi_xy).all()):
            break
        kept.append(p)
    ahead = np.array([grid.range_max[0] + ROUTE_MARGIN_M, 0.0])
    return np.array([*kept[::-1], ahead], dtype=np.float32)


def command_pose(anchor_from_scene: np.ndarray, anchor: int) -> tuple[np.ndarray, bool]:
    """``((x, y, yaw), short)``: the scene pose the command of the window at ``anchor`` is read from (anchor frame).

    The pose :data:`COMMAND_KEYFRAMES` samples after the anchor (t + 4 s) when the scene has
    it, else the scene's last pose with ``short`` = True.
    """
    k = anchor + COMMAND_KEYFRAMES
    short = k >= len(anchor_from_scene)
    return matrix_to_pose(anchor_from_scene[min(k, len(anchor_from_scene) - 1)]), short


def window_clip(
    scene: str,
    anchor: int,
    frames: np.ndarray,
    world_from_ego: np.ndarray,
    timestamps_us: np.ndarray,
    grid: GridSpec,
    config: ImportConfig,
    boxes: tuple[SampleBoxes, ...] | None = None,
) -> tuple[Clip, np.ndarray, np.ndarray]:
    """The clip of ``scene``'s window anchored at sample ``anchor``, with its warped Occ3D masks.

    ``frames`` packed uint8[N, 200, 200, 16] (:func:`load_scene_frames`), ``world_from_ego``
    float[N, 4, 4] and ``timestamps_us`` int[N] cover the whole scene; ``boxes`` (one entry
    per scene sample) switches the instances from DBSCAN to nuScenes annotations. Returns
    ``(clip, mask_lidar, mask_camera)``, the masks bool[T, X, Y, Z] in the anchor frame on
    ``grid`` (False where not covered).
    """
    clip, lidar, camera, _ = _window(scene, anchor, frames, world_from_ego, timestamps_us, grid, config, boxes, config.future)
    return clip, lidar, camera


def window_scenario(
    scene: str,
    anchor: int,
    frames: np.ndarray,
    world_from_ego: np.ndarray,
    timestamps_us: np.ndarray,
    grid: GridSpec,
    config: ImportConfig,
    boxes: tuple[SampleBoxes, ...] | None = None,
    drivable_of: dict[int, shapely.Geometry] | None = None,
) -> tuple[Scenario, np.ndarray, np.ndarray]:
    """The scenario of ``scene``'s window anchored at ``anchor``: :func:`window_clip`'s clip plus the scoring truth.

    The scene must go on :data:`~adr1.occ3d.scenarios.SCENARIO_KEYFRAMES` keyframes past the
    anchor; how each field is derived is in :mod:`adr1.occ3d.scenarios`. ``drivable_of`` maps
    a sample index to its drivable area in its own ego frame
    (:func:`~adr1.occ3d.scenarios.frame_drivable`), so that a scene's windows share them;
    missing ones are computed and added to it. Returns ``(scenario, mask_lidar, mask_camera)`` as
    :func:`window_clip` does.
    """
    horizon = max(config.future, SCENARIO_KEYFRAMES)
    clip, lidar, camera, agents = _window(scene, anchor, frames, world_from_ego, timestamps_us, grid, config, boxes, horizon)
    anchor_from_scene = invert_transform(world_from_ego[anchor]) @ world_from_ego
    drivable_of = {} if drivable_of is None else drivable_of
    samples = range(anchor - config.history + 1, anchor + SCENARIO_KEYFRAMES + 1)
    for k in samples:
        if k not in drivable_of:
            drivable_of[k] = frame_drivable(frames[k] & _CLASS_BITS, OCC3D)
    scenario = Scenario(
        clip=clip,
        drivable=window_drivable([drivable_of[k] for k in samples], anchor_from_scene[list(samples)], grid),
        lanes=[],
        lane_centerlines=[],
        agent_futures=keyframe_futures(agents, config.history - 1),
        static_objects=static_objects(frames[anchor] & _CLASS_BITS, OCC3D),
        expert_trajectory=expert_trajectory(anchor_from_scene, anchor),
    )
    return scenario, lidar, camera


def _window(
    scene: str,
    anchor: int,
    frames: np.ndarray,
    world_from_ego: np.ndarray,
    timestamps_us: np.ndarray,
    grid: GridSpec,
    config: ImportConfig,
    boxes: tuple[SampleBoxes, ...] | None,
    horizon: int,
) -> tuple[Clip, np.ndarray, np.ndarray, AgentTable]:
    """The clip and masks of the window at ``anchor``, and its agents over ``horizon`` >= F future keyframes.

    Instances and agents are computed over keyframes ``anchor - H + 1 .. anchor + horizon``;
    both sources are causal (frame ``k`` reads frames up to ``k``), so the clip's first H + F
    frames are the same for every ``horizon``.
    """
    h, f = config.history, config.future
    first, last = max(h - 1, 1), len(world_from_ego) - horizon - 1
    if not first <= anchor <= last:
        raise ValueError(
            f"{'window_clip' if horizon == f else 'window_scenario'}: scene {scene!r} has no window anchored at sample {anchor}"
            f" (with history {h} and {horizon} future keyframes, anchors run from {first} to {last})"
        )
    idx = np.arange(anchor - h + 1, anchor + horizon + 1)
    warped, valid = warp_sequence(frames[idx], OCC3D, anchor_transforms(world_from_ego[idx], h - 1), fill=FREE)
    semantics = warped & _CLASS_BITS
    lidar = (warped >> _LIDAR_BIT & 1).astype(bool)
    camera = (warped >> _CAMERA_BIT & 1).astype(bool)
    if not grid.same_as(OCC3D):
        # One frame at a time: convert_semantics on [T, ...] at once is several times slower than T calls.
        semantics = np.stack([convert_semantics(v, OCC3D, grid) for v in semantics])
        valid = convert_mask(valid, OCC3D, grid, reduce="all")
        lidar = convert_mask(lidar, OCC3D, grid, reduce="any")
        camera = convert_mask(camera, OCC3D, grid, reduce="any")
    anchor_from_world = invert_transform(world_from_ego[anchor])
    anchor_from_scene = anchor_from_world @ world_from_ego
    if boxes is None:
        instances, agents = decompose_instances(
            semantics, grid, eps_m=config.eps_m, min_samples=config.min_samples, gate_m=config.gate_m, frame_dt=FRAME_DT
        )
    else:
        instances, agents = annotation_instances(semantics, grid, [boxes[i] for i in idx], anchor_from_world)
    t = h + f
    idx, semantics, valid, instances, lidar, camera = idx[:t], semantics[:t], valid[:t], instances[:t], lidar[:t], camera[:t]
    poses = matrix_to_pose(anchor_from_scene[idx])
    ego = stamp_ego(grid, poses, base_z=FLAT_GROUND_TOP_Z + anchor_from_scene[idx, 2, 3])
    times = np.asarray(timestamps_us, dtype=np.float64) * 1e-6
    speed, accel = ego_motion(world_from_ego, times)
    target, short = command_pose(anchor_from_scene, anchor)
    tags = [SHORT_COMMAND_TAG] if short else []
    if not grid.contains_xy(poses[h:, :2]).all():
        tags.append("future_leaves_grid")
    if (np.abs(np.diff(times[idx]) - FRAME_DT) > DT_TOLERANCE_S).any():
        tags.append("irregular_frame_dt")
    clip = Clip(
        id=clip_id_for(scene, anchor),
        grid=grid,
        semantics=semantics,
        ego=ego,
        valid=valid,
        instances=instances,
        ego_poses=poses.astype(np.float32),
        ego_speed=speed[idx].astype(np.float32),
        ego_accel=accel[idx].astype(np.float32),
        command=driving_command(float(target[1])),
        agents=agents.select(agents.frame < t),
        speed_limit=float(config.speed_limit),
        route=past_route(anchor_from_scene, anchor, grid),
        source=SOURCE,
        history=h,
        tags=tuple(tags),
    )
    return clip, lidar, camera, agents


# -- the import ------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _SceneJob:
    store_root: str
    grid: GridSpec
    labels: tuple[str, ...]
    scene: Occ3DScene
    split: str
    anchors: tuple[int, ...]
    config: ImportConfig
    boxes: tuple[SampleBoxes, ...] | None


def _import_scene(job: _SceneJob) -> dict[str, Any]:
    """Write every pending window of one scene (visibility file, then clip file); return their manifest entries."""
    root = Path(job.store_root)
    frames = load_scene_frames(job.labels)
    world = np.stack([s.world_from_ego for s in job.scene.samples])
    stamps = np.array([s.timestamp_us for s in job.scene.samples], dtype=np.int64)
    entries = []
    tags: Counter[str] = Counter()
    kinds: Counter[str] = Counter()
    h, f = job.config.history, job.config.future
    drivable_of: dict[int, shapely.Geometry] = {}
    for anchor in job.anchors:
        item: Clip | Scenario
        if has_scenario(len(frames), anchor):
            scenario, lidar, camera = window_scenario(
                job.scene.name, anchor, frames, world, stamps, job.grid, job.config, job.boxes, drivable_of
            )
            item, clip = scenario, scenario.clip
            expert = scenario.expert_trajectory
            kinds["scenario"] += 1
            kinds["expert_off_drivable"] += int(not shapely.contains_xy(scenario.drivable, expert[:, 0], expert[:, 1]).all())
        else:
            clip, lidar, camera = window_clip(job.scene.name, anchor, frames, world, stamps, job.grid, job.config, job.boxes)
            item = clip
        relative = f"{VISIBILITY_DIR}/{clip.id}.npz"
        data = npz_bytes({"mask_lidar": lidar, "mask_camera": camera})
        atomic_write_bytes(confined_path(root, relative, f"store {root}: visibility of clip {clip.id!r}"), data)
        samples = job.scene.samples[anchor - h + 1 : anchor + f + 1]
        extra = {
            "log": job.scene.name,
            "anchor_keyframe": anchor,
            "tokens": [s.token for s in samples],
            "timestamps_us": [s.timestamp_us for s in samples],
            "instances_from": "dbscan" if job.boxes is None else "nuscenes",
            "visibility": relative,
            "visibility_sha256": hashlib.sha256(data).hexdigest(),
            CLASS_COUNTS_KEY: current_frame_counts(clip),
        }
        entries.append(write_item(root, job.grid, item, job.split, extra))
        tags.update(clip.tags)
    return {"entries": entries, "tags": tags, "kinds": kinds}


def import_occ3d(
    root: str | os.PathLike[str],
    out: str | os.PathLike[str],
    config: ImportConfig = ImportConfig(),
    *,
    nuscenes_root: str | os.PathLike[str] | None = None,
    nuscenes_version: str | None = None,
    workers: int | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Import the Occ3D-nuScenes dataset at ``root`` into the dataset store ``out`` (created or resumed); returns the summary.

    Everything is checked before anything is written: ``annotations.json``
    (:func:`adr1.occ3d.layout.read_annotations`), the settings, the names given in
    ``config.scenes``, and that every labels file of the scenes to import exists (a missing
    one raises ``FileNotFoundError`` naming the scene, the token and the file). A labels file
    of the wrong shape, dtype or class range fails when its scene is read, naming the file
    and field. With ``nuscenes_root`` the agents come from nuScenes annotations through
    nuscenes-devkit (the optional ``nuscenes`` extra).
    """
    index = read_annotations(root)
    grid = grid_preset(config.preset)
    unknown = [s for s in config.scenes if s not in index.scenes]
    if unknown:
        raise ValueError(f"import-occ3d: scenes {unknown[:5]} are not in {index.path}")
    chosen = [index.scenes[s] for s in (config.scenes or index.scenes)]
    window = config.history + config.future
    plan: list[tuple[Occ3DScene, str, list[int]]] = []
    unsplit = too_short = 0
    for scene in chosen:
        split = scene_split(scene, config.test_fraction)
        if split is None:
            unsplit += 1
        elif len(scene.samples) < window:
            too_short += 1
        else:
            plan.append((scene, split, window_anchors(len(scene.samples), config.history, config.future, config.stride)))
    owner: dict[str, str] = {}
    for scene, _, anchors in plan:
        first = clip_id_for(scene.name, anchors[0])
        if owner.setdefault(first, scene.name) != scene.name:
            raise ValueError(f"import-occ3d: scenes {owner[first]!r} and {scene.name!r} give the same clip ids ({first}); rename one")
        for sample in scene.samples:
            if not index.labels_path(sample).is_file():
                raise FileNotFoundError(
                    errno.ENOENT,
                    f"labels of sample {sample.token!r} of scene {scene.name!r} (listed in {index.path}) not found",
                    str(index.labels_path(sample)),
                )
    run_config = {
        "importer": "adr1.occ3d.reader",
        "occ3d_root": str(Path(root).resolve()),
        "nuscenes_root": None if nuscenes_root is None else str(Path(nuscenes_root).resolve()),
        "nuscenes_version": nuscenes_version,
        **to_dict(config),
    }
    nusc = open_nuscenes(nuscenes_root, nuscenes_version) if nuscenes_root is not None else None
    store = DatasetStore.create(out, grid, "occ3d-nuscenes", run_config)
    try:
        pending = [(scene, split, [a for a in anchors if not store.has(clip_id_for(scene.name, a))]) for scene, split, anchors in plan]
        pending = [p for p in pending if p[2]]

        def jobs() -> Iterator[_SceneJob]:
            for scene, split, anchors in pending:
                boxes = None
                if nusc is not None:
                    boxes = tuple(sample_boxes(nusc, s.token, f"{index.path} scene {scene.name!r}") for s in scene.samples)
                labels = tuple(str(index.labels_path(s)) for s in scene.samples)
                yield _SceneJob(str(out), grid, labels, scene, split, tuple(anchors), config, boxes)

        workers = max(1, min(workers or os.cpu_count() or 1, len(pending) or 1))
        start = time.perf_counter()
        new = 0
        tags: Counter[str] = Counter()
        kinds: Counter[str] = Counter()
        bar = tqdm(total=sum(len(p[2]) for p in pending), desc="import-occ3d", unit="clip", disable=not progress)
        for result in ordered_map(_import_scene, jobs(), workers):
            for entry in result["entries"]:
                new += not store.has(entry["id"])
                store.commit(entry)
            tags.update(result["tags"])
            kinds.update(result["kinds"])
            bar.update(len(result["entries"]))
        bar.close()
        seconds = time.perf_counter() - start
        # stored: what the store holds, recomputed from the manifest (a resumed import writes the same dataset.json)
        stored = {
            "scenes_in_annotations": len(index.scenes),
            "scenes_selected": len(chosen),
            "scenes_imported": len(plan),
            "scenes_too_short": too_short,
            "scenes_in_no_split": unsplit,
            "split_scenes_missing": len(index.split_scenes_missing),
            "windows": sum(len(p[2]) for p in plan),
            "windows_without_scenario": sum(not has_scenario(len(p[0].samples), a) for p in plan for a in p[2]),
            "clips": len(store.entries()),
            "scenarios": sum(e["kind"] == "scenario" for e in store.entries()),
            "splits": store.splits(),
            "instances_from": "nuscenes" if nuscenes_root is not None else "dbscan",
            "tags": dict(sorted(Counter(t for e in store.entries() for t in e["tags"]).items())),
            "class_fractions_current_frame": class_fractions(stored_class_counts(store)),
        }
        store.update_summary(stored)
    finally:
        store.close()
    return {
        **stored,
        "new_clips": new,
        "new_scenarios": kinds["scenario"],
        "new_scenarios_expert_off_drivable": kinds["expert_off_drivable"],
        "tags_new_clips": dict(tags),
        "seconds": round(seconds, 2),
        "clips_per_second": round(new / seconds, 3) if new and seconds > 0 else None,
    }


def format_import_summary(summary: dict[str, Any], out: str | os.PathLike[str]) -> str:
    """A human-readable summary of an import run."""
    lines = [
        f"dataset {out}: {summary['clips']} clips ({summary['new_clips']} new in {summary['seconds']} s)",
        f"scenes: {summary['scenes_imported']} imported of {summary['scenes_selected']} selected"
        f" ({summary['scenes_in_annotations']} in annotations.json); {summary['scenes_too_short']} too short for a window,"
        f" {summary['scenes_in_no_split']} in no split list; {summary['split_scenes_missing']} split entries name absent scenes",
        f"scenarios: {summary['scenarios']} of the {summary['clips']} windows stored (map, agent futures and expert for"
        f" t + 4 s; {summary['new_scenarios_expert_off_drivable']} of the {summary['new_scenarios']} new ones have an expert"
        f" pose off the drivable area); {summary['windows_without_scenario']} windows stay clips (their scene ends before t + 4 s)",
        "splits: " + ", ".join(f"{k} {v}" for k, v in summary["splits"].items()),
        f"instances from: {summary['instances_from']}",
    ]
    if summary["tags_new_clips"]:
        lines.append("tags (new clips): " + ", ".join(f"{k} {v}" for k, v in sorted(summary["tags_new_clips"].items())))
    if summary["class_fractions_current_frame"]:
        lines.append("class histogram of current frames (all clips), % of voxels:")
        lines.extend(f"  {name:<22s}{100 * v:8.3f}" for name, v in summary["class_fractions_current_frame"].items() if v > 0)
    return "\n".join(lines)


def load_visibility(store: DatasetStore, entry: dict[str, Any]) -> tuple[np.ndarray, np.ndarray] | None:
    """``(mask_lidar, mask_camera)`` bool[T, X, Y, Z] of the clip of manifest ``entry``, or None if it has none.

    Imported clips have them: Occ3D's observation masks warped like the semantics into the
    anchor frame (False where the frame does not cover the anchor grid; on a coarser preset
    a voxel is observed when any of its Occ3D voxels is). The file's sha256 is checked
    against the manifest; ``entry`` is one of ``store.entries()``.
    """
    if "visibility" not in entry:
        return None
    path = store.file_path(entry["visibility"], f"{store.root / 'manifest.jsonl'}: item {entry['id']!r} key 'visibility'")
    if not path.is_file():
        raise FileNotFoundError(errno.ENOENT, f"visibility file of clip {entry['id']!r} is missing", str(path))
    if hashlib.sha256(path.read_bytes()).hexdigest() != entry.get("visibility_sha256"):
        raise ClipFileError(f"file {path}: does not match the sha256 in the manifest (altered or corrupt)")
    with NpzReader(path) as reader:
        masks = reader.get("mask_lidar"), reader.get("mask_camera")
    for key, mask in zip(("mask_lidar", "mask_camera"), masks):
        if mask.dtype != np.bool_ or mask.ndim != 4 or tuple(mask.shape[1:]) != store.grid.shape:
            raise ClipFileError(
                f"file {path}: field {key!r} must be bool[T, {', '.join(map(str, store.grid.shape))}], got {mask.dtype}{list(mask.shape)}"
            )
    return masks
