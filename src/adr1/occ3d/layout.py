"""The Occ3D-nuScenes folder layout: ``annotations.json`` and the per-sample ``labels.npz`` files.

An Occ3D-nuScenes root (``OCC3D_ROOT``) holds::

    annotations.json
    gts/<scene_name>/<sample_token>/labels.npz     semantics, mask_lidar, mask_camera (uint8[200, 200, 16])

``annotations.json`` is a JSON object; the fields this module relies on are

- ``scene_infos``: ``{scene_name: {sample_token: sample}}``, one entry per keyframe (2 Hz);
- per sample: ``ego_pose.translation`` (x, y, z in metres, global frame), ``ego_pose.rotation``
  (unit quaternion w, x, y, z; ego frame to global frame, as nuScenes stores it), ``timestamp``
  (microseconds, an integer or a string of digits), ``prev`` / ``next`` (the neighbouring
  sample tokens of the scene, ``""`` at its ends) and, optionally, ``gt_path`` (the labels
  file relative to the root; default ``gts/<scene>/<token>/labels.npz``);
- ``train_split`` / ``val_split``: lists of scene names. ``test_split`` is read too, though it
  is not part of the published layout; :mod:`adr1.occ3d.writer` writes it for our own
  test split.

Everything else (``camera_sensor`` with its intrinsics, extrinsics and image paths) is
ignored. Every problem raises :class:`Occ3DFormatError` naming the file and the field, for
example ``scene_infos['scene-0001']['ca9a28...']['ego_pose']['rotation']``.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import Any, cast

import numpy as np

from adr1.errors import Adr1Error
from adr1.io.atomic import atomic_write_bytes
from adr1.io.json_file import read_json_object
from adr1.io.npz import npz_bytes
from adr1.occupancy.classes import check_class_ids
from adr1.occupancy.grid import OCC3D
from adr1.occupancy.warp import matrix_from_quaternion

ANNOTATIONS_FILE = "annotations.json"
MAX_ANNOTATIONS_BYTES = 2**30
"""Largest ``annotations.json`` read (1 GiB): it lists every sample of the dataset, so it may exceed an adr1 file's 64 MiB."""
GTS_DIR = "gts"
LABELS_FILE = "labels.npz"
SPLIT_KEYS: tuple[tuple[str, str], ...] = (("train_split", "train"), ("val_split", "val"), ("test_split", "test"))
"""``annotations.json`` split lists and the dataset-store split each one feeds."""
_KEY_OF_SPLIT = {split: key for key, split in SPLIT_KEYS}

PathLike = str | os.PathLike[str]


class Occ3DFormatError(Adr1Error, ValueError):
    """An Occ3D-nuScenes folder or its ``annotations.json`` is malformed; the message names file and field."""


@dataclass(frozen=True)
class Occ3DSample:
    """One keyframe of a scene: its token, time (µs), ego pose (ego → global) and labels file."""

    token: str
    timestamp_us: int
    translation: tuple[float, float, float]
    rotation: tuple[float, float, float, float]
    prev: str
    next: str
    gt_path: str

    @property
    def world_from_ego(self) -> np.ndarray:
        """float64[4, 4] mapping points of this sample's ego frame into the global frame (metres)."""
        return matrix_from_quaternion(np.array(self.translation), np.array(self.rotation))


@dataclass(frozen=True)
class Occ3DScene:
    """A scene: its name, its split (``train`` / ``val`` / ``test``, or None when no split lists it) and its samples in time order."""

    name: str
    split: str | None
    samples: tuple[Occ3DSample, ...]


@dataclass(frozen=True)
class Occ3DIndex:
    """A parsed ``annotations.json``: every scene in file order, plus split entries naming absent scenes."""

    root: Path
    path: Path
    scenes: dict[str, Occ3DScene]
    split_scenes_missing: tuple[str, ...]

    def labels_path(self, sample: Occ3DSample) -> Path:
        """The ``labels.npz`` file of ``sample``."""
        return self.root / sample.gt_path


def default_gt_path(scene: str, token: str) -> str:
    """``gts/<scene>/<token>/labels.npz``: where Occ3D keeps a sample's labels (relative to the root)."""
    return f"{GTS_DIR}/{scene}/{token}/{LABELS_FILE}"


def synthetic_token(scene: str, index: int) -> str:
    """A deterministic 32-hex-digit sample token (like nuScenes') for keyframe ``index`` of ``scene``."""
    return hashlib.sha1(f"adr1:{scene}:{index}".encode()).hexdigest()[:32]


def yaw_quaternion(yaw: float) -> tuple[float, float, float, float]:
    """The unit quaternion (w, x, y, z) of a rotation by ``yaw`` radians about +z."""
    return (math.cos(0.5 * yaw), 0.0, 0.0, math.sin(0.5 * yaw))


# -- reading -------------------------------------------------------------------------------------


def _field(*keys: str) -> str:
    return "".join(f"[{k!r}]" for k in keys)


def _check_name(path: Path, where: str, name: Any, what: str) -> str:
    """A scene name or token usable as one folder name."""
    if not isinstance(name, str) or not name or name in (".", "..") or any(c in name for c in "/\\\0"):
        raise Occ3DFormatError(f"{path}: {where}: {what} {name!r} is not usable as a folder name")
    return name


def _numbers(path: Path, where: str, value: Any, count: int, what: str) -> tuple[float, ...]:
    if (
        not isinstance(value, list)
        or len(value) != count
        or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
    ):
        raise Occ3DFormatError(f"{path}: field {where} must be a list of {count} numbers ({what}), got {value!r}")
    if not all(math.isfinite(v) for v in value):
        raise Occ3DFormatError(f"{path}: field {where} contains NaN or infinite values: {value!r}")
    return tuple(float(v) for v in value)


def _timestamp(path: Path, where: str, value: Any) -> int:
    if isinstance(value, bool):
        raise Occ3DFormatError(f"{path}: field {where} must be a timestamp in microseconds, got {value!r}")
    if isinstance(value, int):
        return value
    if isinstance(value, float) and math.isfinite(value) and value == int(value):
        return int(value)
    if isinstance(value, str) and value.strip().isdigit():
        return int(value.strip())
    raise Occ3DFormatError(f"{path}: field {where} must be a timestamp in microseconds (an integer or a string of digits), got {value!r}")


def _parse_sample(path: Path, scene: str, token: str, raw: Any) -> Occ3DSample:
    where = _field("scene_infos", scene, token)
    if not isinstance(raw, dict):
        raise Occ3DFormatError(f"{path}: field {where} must be a JSON object, got {type(raw).__name__}")
    for key in ("timestamp", "ego_pose", "prev", "next"):
        if key not in raw:
            raise Occ3DFormatError(f"{path}: field {where} is missing {key!r}")
    pose = raw["ego_pose"]
    if not isinstance(pose, dict) or "translation" not in pose or "rotation" not in pose:
        raise Occ3DFormatError(f"{path}: field {where}['ego_pose'] must be an object with 'translation' and 'rotation', got {pose!r}")
    translation = _numbers(path, f"{where}['ego_pose']['translation']", pose["translation"], 3, "x, y, z in metres")
    rotation = _numbers(path, f"{where}['ego_pose']['rotation']", pose["rotation"], 4, "quaternion w, x, y, z")
    if math.sqrt(sum(v * v for v in rotation)) < 1e-6:
        raise Occ3DFormatError(f"{path}: field {where}['ego_pose']['rotation'] is a zero quaternion")
    links = {}
    for key in ("prev", "next"):
        if not isinstance(raw[key], str):
            raise Occ3DFormatError(f"{path}: field {where}[{key!r}] must be a sample token or '', got {raw[key]!r}")
        links[key] = raw[key]
    gt_path = raw.get("gt_path", default_gt_path(scene, token))
    rel = PurePosixPath(gt_path) if isinstance(gt_path, str) else None
    if rel is None or not gt_path or rel.is_absolute() or ".." in rel.parts:
        raise Occ3DFormatError(f"{path}: field {where}['gt_path'] must be a path relative to the Occ3D root, got {gt_path!r}")
    return Occ3DSample(
        token=token,
        timestamp_us=_timestamp(path, f"{where}['timestamp']", raw["timestamp"]),
        translation=cast(tuple[float, float, float], translation),
        rotation=cast(tuple[float, float, float, float], rotation),
        prev=links["prev"],
        next=links["next"],
        gt_path=str(rel),
    )


def _order_chain(path: Path, scene: str, samples: dict[str, Occ3DSample]) -> tuple[Occ3DSample, ...]:
    """The samples of one scene in time order, following ``prev`` / ``next`` from the one sample with ``prev == ''``."""
    where = _field("scene_infos", scene)
    heads = [t for t, s in samples.items() if s.prev == ""]
    if not heads:
        raise Occ3DFormatError(f"{path}: field {where}: no sample has prev '' (the prev/next chain has no start; is it a cycle?)")
    if len(heads) > 1:
        raise Occ3DFormatError(f"{path}: field {where}: {len(heads)} samples have prev '' ({heads[:3]}); a scene is one chain")
    order = [samples[heads[0]]]
    seen = {heads[0]}
    while order[-1].next:
        current, nxt = order[-1], order[-1].next
        if nxt not in samples:
            raise Occ3DFormatError(f"{path}: field {where}[{current.token!r}]['next'] names {nxt!r}, which is not a sample of this scene")
        if nxt in seen:
            raise Occ3DFormatError(f"{path}: field {where}[{current.token!r}]['next'] names {nxt!r} again: the prev/next chain is a cycle")
        if samples[nxt].prev != current.token:
            raise Occ3DFormatError(
                f"{path}: field {where}[{nxt!r}]['prev'] is {samples[nxt].prev!r}, but {current.token!r} names it as next;"
                " the chain does not point back"
            )
        if samples[nxt].timestamp_us <= current.timestamp_us:
            raise Occ3DFormatError(
                f"{path}: field {where}[{nxt!r}]['timestamp'] ({samples[nxt].timestamp_us}) is not after that of the"
                f" previous sample {current.token!r} ({current.timestamp_us})"
            )
        order.append(samples[nxt])
        seen.add(nxt)
    if len(order) != len(samples):
        stray = [t for t in samples if t not in seen]
        raise Occ3DFormatError(
            f"{path}: field {where}: samples {stray[:3]} ({len(stray)} in all) are not on the prev/next chain that starts at {heads[0]!r}"
        )
    return tuple(order)


def read_annotations(root: PathLike) -> Occ3DIndex:
    """Parse and check ``OCC3D_ROOT/annotations.json``; scenes come back with their samples in time order.

    Raises ``FileNotFoundError`` when the file is absent and :class:`Occ3DFormatError` (naming
    the file and the field) for anything malformed: not JSON, no ``scene_infos``, a sample
    without ``ego_pose`` / ``timestamp`` / ``prev`` / ``next``, a translation that is not
    3 finite numbers or a rotation that is not 4, a timestamp that is not an integer, a
    ``prev`` / ``next`` chain that is broken (no start, two starts, a cycle, a ``next`` that
    does not point back, a token that is not in the scene, samples off the chain, time not
    increasing), a split list that is not a list of names, or a scene in two splits. Labels
    files are not opened here.
    """
    root = Path(root)
    path = root / ANNOTATIONS_FILE
    doc = read_json_object(
        path,
        Occ3DFormatError,
        f"no {ANNOTATIONS_FILE} (an Occ3D-nuScenes root holds {ANNOTATIONS_FILE} beside {GTS_DIR}/)",
        max_bytes=MAX_ANNOTATIONS_BYTES,
    )
    if "scene_infos" not in doc:
        raise Occ3DFormatError(f"{path}: missing field 'scene_infos'")
    infos = doc["scene_infos"]
    if not isinstance(infos, dict):
        raise Occ3DFormatError(
            f"{path}: field 'scene_infos' must be an object {{scene_name: {{sample_token: ...}}}}, got {type(infos).__name__}"
        )
    split_of: dict[str, str] = {}
    missing: list[str] = []
    for key, split in SPLIT_KEYS:
        names = doc.get(key, [])
        if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
            raise Occ3DFormatError(f"{path}: field {key!r} must be a list of scene names, got {names!r}")
        for name in names:
            if name in split_of and split_of[name] != split:
                raise Occ3DFormatError(f"{path}: scene {name!r} is listed in both {split_of[name]}_split and {key}")
            split_of[name] = split
            if name not in infos:
                missing.append(name)
    scenes: dict[str, Occ3DScene] = {}
    for scene, raw_samples in infos.items():
        _check_name(path, _field("scene_infos"), scene, "scene name")
        if not isinstance(raw_samples, dict) or not raw_samples:
            raise Occ3DFormatError(f"{path}: field {_field('scene_infos', scene)} must be a non-empty object {{sample_token: sample}}")
        samples = {}
        for token, raw in raw_samples.items():
            _check_name(path, _field("scene_infos", scene), token, "sample token")
            samples[token] = _parse_sample(path, scene, token, raw)
        scenes[scene] = Occ3DScene(name=scene, split=split_of.get(scene), samples=_order_chain(path, scene, samples))
    return Occ3DIndex(root=root, path=path, scenes=scenes, split_scenes_missing=tuple(missing))


# -- writing -------------------------------------------------------------------------------------


def write_labels(path: PathLike, semantics: np.ndarray, mask_lidar: np.ndarray, mask_camera: np.ndarray) -> None:
    """Write one Occ3D ``labels.npz`` atomically: uint8[200, 200, 16] ``semantics`` (0..17) and 0/1 masks.

    The masks may be bool or 0/1 uint8; they are stored as uint8 like Occ3D's own files. The
    archive is deterministic (:func:`adr1.io.npz.npz_bytes`) and readable by ``np.load``.
    """
    arrays = {"semantics": semantics, "mask_lidar": mask_lidar, "mask_camera": mask_camera}
    for key, array in arrays.items():
        if not isinstance(array, np.ndarray) or array.shape != OCC3D.shape:
            raise ValueError(
                f"write_labels {path}: {key} must be an array of shape {OCC3D.shape}, got {getattr(array, 'shape', type(array).__name__)}"
            )
    if semantics.dtype != np.uint8:
        raise ValueError(f"write_labels {path}: semantics must be uint8, got {semantics.dtype}")
    check_class_ids(semantics, f"write_labels {path}: semantics")
    masks = {}
    for key in ("mask_lidar", "mask_camera"):
        mask = arrays[key]
        if mask.dtype != np.bool_ and not (mask.dtype == np.uint8 and int(mask.max(initial=0)) <= 1):
            raise ValueError(f"write_labels {path}: {key} must be bool or 0/1 uint8, got {mask.dtype}")
        masks[key] = mask.astype(np.uint8)
    atomic_write_bytes(path, npz_bytes({"semantics": semantics, **masks}))


def annotations_document(scenes: Iterable[Occ3DScene]) -> dict[str, Any]:
    """The ``annotations.json`` object for ``scenes`` (Occ3D's layout; ``test_split`` only when non-empty).

    Samples are written in time order with ``timestamp`` as a string of microseconds (as in
    the published files), ``ego_pose`` (translation, rotation w, x, y, z), ``gt_path``,
    ``prev`` / ``next`` and an empty ``camera_sensor`` (we have no cameras).
    """
    doc: dict[str, Any] = {key: [] for key, _ in SPLIT_KEYS}
    infos: dict[str, Any] = {}
    for scene in scenes:
        if scene.name in infos:
            raise ValueError(f"annotations_document: scene {scene.name!r} appears twice")
        if scene.split is not None:
            doc[_KEY_OF_SPLIT[scene.split]].append(scene.name)
        infos[scene.name] = {
            s.token: {
                "timestamp": str(s.timestamp_us),
                "camera_sensor": {},
                "ego_pose": {"translation": list(s.translation), "rotation": list(s.rotation)},
                "gt_path": s.gt_path,
                "prev": s.prev,
                "next": s.next,
            }
            for s in scene.samples
        }
    if not doc["test_split"]:
        del doc["test_split"]
    doc["scene_infos"] = infos
    return doc


def write_annotations(root: PathLike, scenes: Iterable[Occ3DScene]) -> Path:
    """Write ``root/annotations.json`` for ``scenes`` atomically; returns its path."""
    path = Path(root) / ANNOTATIONS_FILE
    data = json.dumps(annotations_document(scenes), allow_nan=False) + "\n"
    atomic_write_bytes(path, data.encode("utf-8"))
    return path


def chain_samples(
    scene: str,
    tokens: list[str],
    timestamps_us: list[int],
    poses: list[tuple[tuple[float, float, float], tuple[float, float, float, float]]],
    gt_paths: list[str] | None = None,
) -> tuple[Occ3DSample, ...]:
    """Samples of one scene linked by ``prev`` / ``next`` in the given order.

    ``poses`` holds each sample's ``(translation xyz, rotation wxyz)``, ego to global;
    ``gt_paths`` defaults to :func:`default_gt_path`.
    """
    n = len(tokens)
    if not (len(timestamps_us) == len(poses) == n) or (gt_paths is not None and len(gt_paths) != n):
        raise ValueError(f"chain_samples {scene!r}: tokens, timestamps, poses and gt_paths must have one entry per sample")
    return tuple(
        Occ3DSample(
            token=tokens[i],
            timestamp_us=int(timestamps_us[i]),
            translation=cast(tuple[float, float, float], tuple(float(v) for v in poses[i][0])),
            rotation=cast(tuple[float, float, float, float], tuple(float(v) for v in poses[i][1])),
            prev=tokens[i - 1] if i else "",
            next=tokens[i + 1] if i + 1 < n else "",
            gt_path=gt_paths[i] if gt_paths else default_gt_path(scene, tokens[i]),
        )
        for i in range(n)
    )
