"""``adr1 export-occ3d``: any dataset store of ours written in the Occ3D-nuScenes layout.

Trainers built for Occ3D-nuScenes (OccWorld, I²-World, ...) read
``gts/<scene>/<token>/labels.npz``; this module writes those files and an
``annotations.json`` (:mod:`adr1.occ3d.layout`) for the clips of a
:class:`~adr1.data.store.DatasetStore`, and beside them the info files those trainers read their
scenes, poses and ego trajectories from (:mod:`adr1.occ3d.infos`), so our procedural and
counterfactual data can be trained on there.

Scenes. Safe windows (failure ``none``) of one log and split become one scene, one sample
per keyframe: the log is the manifest's ``log`` key, a window's place in it the manifest's
``anchor_keyframe`` or the ``-k<NNN>`` suffix of its id (as ``adr1 generate`` names them).
Keyframe ``j`` is taken from the window whose anchor is nearest to ``j`` (an anchor frame
is copied exactly), and the windows' anchor-frame poses are chained through the keyframes
they share into one log frame. Windows that do not overlap, or whose shared poses disagree
(more than 5 cm or 0.01 rad), start a new scene ``<log>-part<n>``. Every other clip
(counterfactual clips, clips without a log) is a scene of its own named by its id.

Frames. Each frame is warped from the clip's anchor frame into its own ego frame (the
inverse of the import's warp, nearest label) on the Occ3D grid; a coarser grid such as
``tiny`` is first resampled up with :func:`~adr1.occupancy.convert.convert_semantics`
(grids that do not divide the Occ3D grid are refused). Voxels the warp does not cover, or
that were invalid in the clip, are written free with both masks 0. ``mask_lidar`` and
``mask_camera`` are the stored Occ3D masks where the clip was imported with them
(:func:`adr1.occ3d.reader.load_visibility`), else what the nuScenes sensor rig on the ego
sees of the frame through the clip's valid voxels (:mod:`adr1.occupancy.visibility`, on the
clip's grid, resampled up with the semantics), ANDed with the clip's ``valid`` mask. The ego
channel, instances and agents are not written: Occ3D has no field for them.

Samples. Tokens are the manifest's ``tokens`` for imported Occ3D windows, else
deterministic (:func:`adr1.occ3d.layout.synthetic_token`); timestamps likewise
``timestamps_us`` or 0.5 s steps from a fixed epoch, scenes 10^4 s apart. Ego poses are the
chained planar poses ``(x, y, 0)`` with a yaw-only quaternion: roll, pitch and height of an
imported scene are not carried through. Splits: train → ``train_split``, val →
``val_split``, test → ``test_split`` (not part of Occ3D's layout; other readers ignore it).
"""

from __future__ import annotations

import os
import re
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from adr1.data.clip import FRAME_DT, Clip
from adr1.data.store import DatasetStore
from adr1.io.paths import check_out_outside
from adr1.occ3d.infos import INFO_FILES, write_infos
from adr1.occ3d.layout import (
    ANNOTATIONS_FILE,
    GTS_DIR,
    Occ3DSample,
    Occ3DScene,
    default_gt_path,
    synthetic_token,
    write_annotations,
    write_labels,
    yaw_quaternion,
)
from adr1.occ3d.reader import load_visibility
from adr1.occupancy.classes import FREE
from adr1.occupancy.convert import conversion_factors, convert_mask, convert_semantics
from adr1.occupancy.grid import OCC3D, GridMismatchError
from adr1.occupancy.visibility import clip_visibility
from adr1.occupancy.warp import compose_poses, pose_to_matrix, relative_pose, warp_volume, wrap_angle

EPOCH_US = 1_500_000_000_000_000
"""Timestamp (µs, July 2017) of the first keyframe of the first exported scene without timestamps of its own."""
SCENE_SPACING_US = 10_000_000_000
"""Timestamp gap (µs, 10^4 s) between consecutive exported scenes."""
CHAIN_TOLERANCE = (0.05, 0.01)
"""(m, rad): windows whose shared keyframe poses disagree by more than this are not chained into one scene."""
_VALID_BIT, _LIDAR_BIT, _CAMERA_BIT = 5, 6, 7
"""Bits of a packed anchor-frame voxel above its class id (bits 0-4), carried through one warp."""
_ANCHOR_SUFFIX = re.compile(r"-k(\d+)$")


def _anchor_keyframe(entry: dict[str, Any]) -> int | None:
    """A window's anchor keyframe in its log: the manifest's ``anchor_keyframe``, else the id's ``-k<NNN>`` suffix."""
    value = entry.get("anchor_keyframe")
    if isinstance(value, int) and not isinstance(value, bool):
        return value
    match = _ANCHOR_SUFFIX.search(entry["id"])
    return int(match.group(1)) if match else None


def _packed_anchor_volumes(store: DatasetStore, entry: dict[str, Any], clip: Clip) -> np.ndarray:
    """The clip's frames on the Occ3D grid as packed uint8[T, 200, 200, 16]: class | valid << 5 | lidar << 6 | camera << 7.

    The masks are the stored Occ3D ones for an imported clip, else the sensor model's
    (:func:`adr1.occupancy.visibility.clip_visibility`, on the clip's own grid).
    """
    grid = clip.grid
    semantics, valid = clip.semantics, clip.valid
    masks = load_visibility(store, entry)
    if masks is None:
        masks = clip_visibility(np.where(valid, semantics, np.uint8(FREE)), clip.ego, clip.ego_poses, grid)
    lidar, camera = masks
    if not grid.same_as(OCC3D):
        semantics = convert_semantics(semantics, grid, OCC3D)
        valid, lidar, camera = (convert_mask(m, grid, OCC3D) for m in (valid, lidar, camera))
    return (
        semantics
        | (valid.astype(np.uint8) << _VALID_BIT)
        | ((valid & lidar).astype(np.uint8) << _LIDAR_BIT)
        | ((valid & camera).astype(np.uint8) << _CAMERA_BIT)
    )


def _write_ego_frame(path: Path, packed_anchor: np.ndarray, pose: np.ndarray) -> None:
    """Warp one packed anchor-frame volume into the ego frame at anchor pose ``pose`` and write it as ``labels.npz``."""
    warped, covered = warp_volume(packed_anchor, OCC3D, pose_to_matrix(*pose), fill=FREE)
    valid = covered & (warped >> _VALID_BIT & 1).astype(bool)
    semantics = np.where(valid, warped & np.uint8((1 << _VALID_BIT) - 1), np.uint8(FREE)).astype(np.uint8)
    write_labels(path, semantics, valid & (warped >> _LIDAR_BIT & 1).astype(bool), valid & (warped >> _CAMERA_BIT & 1).astype(bool))


@dataclass
class _Window:
    """A loaded clip placed in its scene: anchor keyframe, first keyframe, pose of its anchor frame in the scene frame."""

    entry: dict[str, Any]
    clip: Clip
    packed: np.ndarray
    anchor: int
    log_from_anchor: np.ndarray

    @property
    def start(self) -> int:
        return self.anchor - self.clip.history + 1

    @property
    def stop(self) -> int:
        """One past the last keyframe."""
        return self.start + self.clip.num_frames

    def log_pose(self, keyframe: int) -> np.ndarray:
        """The ego pose at ``keyframe`` in the scene frame."""
        return compose_poses(self.log_from_anchor, self.clip.ego_poses[keyframe - self.start].astype(np.float64))


@dataclass
class _SceneWriter:
    """Writes the frames of one scene as they are assigned and collects its samples."""

    out: Path
    name: str
    split: str
    base_us: int
    samples: list[Occ3DSample] = field(default_factory=list)
    next_keyframe: int | None = None

    def write(self, window: _Window, upto: int, own_tokens: bool) -> None:
        """Write keyframes from ``next_keyframe`` (or the window's first) up to ``upto`` (exclusive) from ``window``."""
        first = window.start if self.next_keyframe is None else self.next_keyframe
        extra_tokens, extra_times = window.entry.get("tokens", ()), window.entry.get("timestamps_us", ())
        for j in range(first, min(upto, window.stop)):
            k = j - window.start
            token = extra_tokens[k] if own_tokens else synthetic_token(self.name, j)
            stamp = int(extra_times[k]) if own_tokens else self.base_us + round(j * FRAME_DT * 1e6)
            pose = window.log_pose(j)
            gt_path = default_gt_path(self.name, token)
            _write_ego_frame(self.out / gt_path, window.packed[k], window.clip.ego_poses[k].astype(np.float64))
            self.samples.append(
                Occ3DSample(
                    token=token,
                    timestamp_us=stamp,
                    translation=(float(pose[0]), float(pose[1]), 0.0),
                    rotation=yaw_quaternion(float(pose[2])),
                    prev="",
                    next="",
                    gt_path=gt_path,
                )
            )
            self.next_keyframe = j + 1

    def scene(self) -> Occ3DScene:
        """The finished scene, its samples linked by prev / next."""
        tokens = [s.token for s in self.samples]
        if len(set(tokens)) != len(tokens):
            raise ValueError(f"scene {self.name!r} would hold a sample token twice; the windows' 'tokens' disagree")
        linked = tuple(
            Occ3DSample(
                s.token,
                s.timestamp_us,
                s.translation,
                s.rotation,
                tokens[i - 1] if i else "",
                tokens[i + 1] if i + 1 < len(tokens) else "",
                s.gt_path,
            )
            for i, s in enumerate(self.samples)
        )
        return Occ3DScene(self.name, self.split, linked)


def _own_tokens(entry: dict[str, Any], clip: Clip) -> bool:
    """Whether a window carries its own Occ3D tokens and timestamps (an imported one) for all its frames."""
    tokens, times = entry.get("tokens"), entry.get("timestamps_us")
    return (
        isinstance(tokens, list)
        and isinstance(times, list)
        and len(tokens) == len(times) == clip.num_frames
        and all(isinstance(t, str) and t for t in tokens)
        and all(isinstance(t, int) for t in times)
    )


def _chain(prev: _Window, clip: Clip, anchor: int) -> np.ndarray | None:
    """Pose of the new window's anchor frame in ``prev``'s scene frame, or None if the two cannot be chained."""
    start = anchor - clip.history + 1
    shared = range(max(prev.start, start), min(prev.stop, start + clip.num_frames))
    if (clip.history, clip.num_frames) != (prev.clip.history, prev.clip.num_frames) or not shared:
        return None
    ref = anchor if anchor in shared else shared[0]
    local = clip.ego_poses.astype(np.float64)
    log_from_anchor = compose_poses(prev.log_pose(ref), relative_pose(local[ref - start], np.zeros(3)))
    for j in shared:
        mine, theirs = compose_poses(log_from_anchor, local[j - start]), prev.log_pose(j)
        if np.hypot(*(mine[:2] - theirs[:2])) > CHAIN_TOLERANCE[0] or abs(float(wrap_angle(mine[2] - theirs[2]))) > CHAIN_TOLERANCE[1]:
            return None
    return log_from_anchor


def _check_out(out: Path, store: DatasetStore) -> None:
    check_out_outside(out, data=store.root)
    if out.exists():
        if not out.is_dir():
            raise ValueError(f"{out} exists and is not a folder")
        other = sorted(set(os.listdir(out)) - {GTS_DIR, ANNOTATIONS_FILE, *INFO_FILES})
        if other:
            raise ValueError(
                f"{out} holds {other[:3]}; refusing to write an Occ3D layout into a folder"
                f" that is neither empty nor an earlier export ({ANNOTATIONS_FILE}, {GTS_DIR}/ and the peers' info files only)"
            )


def export_occ3d(store: DatasetStore, out_root: str | os.PathLike[str], *, progress: bool = True) -> dict[str, Any]:
    """Write every clip of ``store`` to ``out_root`` in the Occ3D-nuScenes layout; returns the summary.

    See the module docstring for how clips become scenes and frames. ``out_root`` must be
    empty, absent or an earlier export (which is overwritten file by file); each
    ``labels.npz`` and finally ``annotations.json`` are written atomically, so an
    interrupted export leaves no half-written file and is redone by running it again.
    """
    out = Path(out_root)
    try:
        conversion_factors(store.grid, OCC3D)
    except GridMismatchError as err:
        raise GridMismatchError(f"dataset {store.root} cannot be written on the Occ3D grid: {err}") from None
    _check_out(out, store)
    out.mkdir(parents=True, exist_ok=True)
    groups: dict[tuple[str, str], list[tuple[int, dict[str, Any]]]] = {}
    singles: list[dict[str, Any]] = []
    for entry in store.entries():
        anchor, log = _anchor_keyframe(entry), entry.get("log")
        if entry["failure"] == "none" and isinstance(log, str) and anchor is not None:
            groups.setdefault((log, entry["split"]), []).append((anchor, entry))
        else:
            singles.append(entry)
    for key, members in groups.items():
        members.sort(key=lambda m: m[0])
        groups[key] = [m for i, m in enumerate(members) if i == 0 or m[0] != members[i - 1][0]]
        singles.extend(m[1] for i, m in enumerate(members) if i > 0 and m[0] == members[i - 1][0])
    start = time.perf_counter()
    scenes: list[Occ3DScene] = []
    bar = tqdm(total=len(store.entries()), desc="export-occ3d", unit="clip", disable=not progress)

    def new_writer(name: str, split: str) -> _SceneWriter:
        return _SceneWriter(out, name, split, EPOCH_US + len(scenes) * SCENE_SPACING_US)

    for (log, split), members in sorted(groups.items(), key=lambda g: g[0]):
        writer, prev, prev_own, part = new_writer(log, split), None, False, 1
        for anchor, entry in members:
            clip = store.load_clip(entry["id"])
            own = _own_tokens(entry, clip)
            log_from_anchor: np.ndarray | None = _chain(prev, clip, anchor) if prev is not None and own == prev_own else None
            if prev is not None and log_from_anchor is None:
                writer.write(prev, prev.stop, prev_own)
                scenes.append(writer.scene())
                part += 1
                writer = new_writer(f"{log}-part{part}", split)
            window = _Window(
                entry, clip, _packed_anchor_volumes(store, entry, clip), anchor, np.zeros(3) if log_from_anchor is None else log_from_anchor
            )
            if prev is not None and log_from_anchor is not None:
                writer.write(prev, max((prev.anchor + anchor) // 2 + 1, window.start), prev_own)
            prev, prev_own = window, own
            bar.update(1)
        assert prev is not None  # a group holds at least one member
        writer.write(prev, prev.stop, prev_own)
        scenes.append(writer.scene())
    for entry in singles:
        clip = store.load_clip(entry["id"])
        writer = new_writer(entry["id"], entry["split"])
        writer.write(
            _Window(entry, clip, _packed_anchor_volumes(store, entry, clip), clip.history - 1, np.zeros(3)), clip.num_frames, False
        )
        scenes.append(writer.scene())
        bar.update(1)
    bar.close()
    infos = write_infos(out, scenes)
    path = write_annotations(out, scenes)
    split_counts = Counter(s.split for s in scenes)
    return {
        "clips": len(store.entries()),
        "scenes": len(scenes),
        "frames": sum(len(s.samples) for s in scenes),
        "scenes_per_split": {k: split_counts.get(k, 0) for k in ("train", "val", "test")},
        "seconds": round(time.perf_counter() - start, 2),
        "annotations": str(path),
        "infos": infos,
    }


def format_export_summary(summary: dict[str, Any], out: str | os.PathLike[str]) -> str:
    """A human-readable summary of an export run."""
    return "\n".join(
        [
            f"Occ3D layout {out}: {summary['scenes']} scenes, {summary['frames']} frames from {summary['clips']} clips"
            f" in {summary['seconds']} s",
            "scenes per split: " + ", ".join(f"{k} {v}" for k, v in summary["scenes_per_split"].items()),
            f"annotations: {summary['annotations']}",
            f"OccWorld / I²-World info files: {', '.join(summary['infos']['files'])}; scenes left out of OccWorld's"
            f" (fewer than {summary['infos']['occworld_min_samples']} samples): {summary['infos']['occworld_short_scenes']}",
        ]
    )
