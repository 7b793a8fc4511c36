"""Saving and loading :class:`Clip` and :class:`Scenario` as compressed, pickle-free ``.npz`` files.

File format (schema version :data:`CLIP_SCHEMA_VERSION`), one ``<key>.npy`` member per field,
all values in the clip's anchor frame (metres, radians, m/s, m/s^2):

=================================  =========================  ==========================================
key                                dtype / shape              meaning
=================================  =========================  ==========================================
``meta``                           uint8[B]                   UTF-8 JSON: schema_version, kind (clip /
                                                              scenario), id, source, command,
                                                              speed_limit, history, failure
                                                              (null or {type, frame, target}), tags,
                                                              grid_name
``grid``                           float64[9]                 ``GridSpec.to_array``: shape, voxel, range_min
``semantics``                      uint8[T, X, Y, Z]          class ids, the world without the ego
``ego`` / ``valid``                bool[T, X, Y, Z]           ego body / voxels observed
``instances``                      int32[T, X, Y, Z]          agent ids, 0 = none
``ego_poses``                      float32[T, 3]              rear-axle (x, y, yaw)
``ego_speed`` / ``ego_accel``      float32[T]                 m/s, m/s^2 along the heading
``route``                          float32[N, 2]              centreline polyline
``agents/<column>``                see ``AgentTable``         frame, id, cls, center, size, yaw, velocity
=================================  =========================  ==========================================

A scenario file holds all of the above (``kind`` = scenario) and also: ``drivable_wkb``
uint8[B] (the drivable area as little-endian WKB), ``lanes_wkb`` uint8[B] with
``lanes_wkb_offsets`` int64[L + 1] (lane polygon ``i`` is bytes ``offsets[i]:offsets[i+1]``),
``lane_centerlines`` float64[M, 2] with ``lane_centerlines_offsets`` int64[K + 1] (points of
line ``i``), ``agent_futures/<column>`` and ``static_objects/<column>`` (agent tables; frame
= 10 Hz step) and ``expert_trajectory`` float[8, 3]. Lane centrelines are loaded as float64.

Writes are atomic and deterministic (see :mod:`adr1.io.npz`); loads check that every
field is present and readable, then validate the result.
"""

from __future__ import annotations

import hashlib
import json
import os
from itertools import pairwise
from typing import Any

import numpy as np
import shapely

from adr1.data.clip import AgentTable, Clip, Failure, Scenario
from adr1.data.validation import validate_clip, validate_scenario
from adr1.io.atomic import atomic_write_bytes
from adr1.io.json_file import parse_json
from adr1.io.npz import ClipFileError, NpzReader, npz_bytes
from adr1.occupancy.grid import GridSpec, grid_from_name_and_array

CLIP_SCHEMA_VERSION = 1
"""Version of the clip / scenario file layout; bumped on any incompatible change."""

PathLike = str | os.PathLike[str]


def _table_arrays(prefix: str, table: AgentTable) -> dict[str, np.ndarray]:
    return {f"{prefix}/{column}": getattr(table, column) for column in AgentTable.FIELDS}


def _read_table(reader: NpzReader, prefix: str) -> AgentTable:
    return AgentTable(**{column: reader.get(f"{prefix}/{column}") for column in AgentTable.FIELDS})


def _meta_array(meta: dict[str, Any]) -> np.ndarray:
    return np.frombuffer(json.dumps(meta, sort_keys=True).encode("utf-8"), dtype=np.uint8)


def _clip_arrays(clip: Clip, kind: str) -> dict[str, np.ndarray]:
    failure = None
    if clip.failure is not None:
        failure = {"type": clip.failure.type, "frame": int(clip.failure.frame), "target": [float(v) for v in clip.failure.target]}
    meta = {
        "schema_version": CLIP_SCHEMA_VERSION,
        "kind": kind,
        "id": clip.id,
        "source": clip.source,
        "command": clip.command,
        "speed_limit": float(clip.speed_limit),
        "history": int(clip.history),
        "failure": failure,
        "tags": list(clip.tags),
        "grid_name": clip.grid.name,
    }
    arrays = {"meta": _meta_array(meta), "grid": clip.grid.to_array()}
    for name in ("semantics", "ego", "valid", "instances", "ego_poses", "ego_speed", "ego_accel", "route"):
        arrays[name] = getattr(clip, name)
    arrays.update(_table_arrays("agents", clip.agents))
    return arrays


def _wkb(geometry: Any) -> np.ndarray:
    return np.frombuffer(shapely.to_wkb(geometry, byte_order=1), dtype=np.uint8)


def _scenario_arrays(scenario: Scenario) -> dict[str, np.ndarray]:
    arrays = _clip_arrays(scenario.clip, "scenario")
    lanes = [shapely.to_wkb(lane, byte_order=1) for lane in scenario.lanes]
    lines = [np.asarray(line, dtype=np.float64) for line in scenario.lane_centerlines]
    arrays["drivable_wkb"] = _wkb(scenario.drivable)
    arrays["lanes_wkb"] = np.frombuffer(b"".join(lanes), dtype=np.uint8)
    arrays["lanes_wkb_offsets"] = np.cumsum([0] + [len(b) for b in lanes], dtype=np.int64)
    arrays["lane_centerlines"] = np.concatenate(lines) if lines else np.zeros((0, 2), np.float64)
    arrays["lane_centerlines_offsets"] = np.cumsum([0] + [len(line) for line in lines], dtype=np.int64)
    arrays.update(_table_arrays("agent_futures", scenario.agent_futures))
    arrays.update(_table_arrays("static_objects", scenario.static_objects))
    arrays["expert_trajectory"] = scenario.expert_trajectory
    return arrays


def _write(path: PathLike, arrays: dict[str, np.ndarray]) -> str:
    data = npz_bytes(arrays)
    atomic_write_bytes(path, data)
    return hashlib.sha256(data).hexdigest()


def save_clip(path: PathLike, clip: Clip) -> str:
    """Validate ``clip`` and write it atomically to ``path``; returns the file's sha256 (hex)."""
    validate_clip(clip, f"clip {clip.id!r} (saving to {path})")
    return _write(path, _clip_arrays(clip, "clip"))


def save_scenario(path: PathLike, scenario: Scenario) -> str:
    """Validate ``scenario`` and write it atomically to ``path``; returns the file's sha256 (hex)."""
    validate_scenario(scenario, f"scenario {scenario.clip.id!r} (saving to {path})")
    return _write(path, _scenario_arrays(scenario))


def _read_meta(reader: NpzReader) -> dict[str, Any]:
    """The JSON metadata of an open clip / scenario file, with its schema version checked."""
    raw = reader.get("meta")
    where = f"file {reader.path}: field 'meta'"
    if raw.dtype != np.uint8 or raw.ndim != 1:
        raise ClipFileError(f"{where} is not valid JSON metadata: expected uint8[B], got {raw.dtype}{list(raw.shape)}")
    meta = parse_json(raw.tobytes(), where, ClipFileError)
    if not isinstance(meta, dict):
        raise ClipFileError(f"{where} is not valid JSON metadata: not a JSON object")
    version = meta.get("schema_version")
    if version != CLIP_SCHEMA_VERSION:
        raise ClipFileError(f"file {reader.path}: unknown schema_version {version!r} (this adr1 reads {CLIP_SCHEMA_VERSION})")
    for key in ("kind", "id", "source", "command", "speed_limit", "history", "failure", "tags", "grid_name"):
        if key not in meta:
            raise ClipFileError(f"file {reader.path}: field 'meta' lacks {key!r}")
    if meta["kind"] not in ("clip", "scenario"):
        raise ClipFileError(f"file {reader.path}: field 'meta' has unknown kind {meta['kind']!r}")
    return meta


def _read_clip(reader: NpzReader, meta: dict[str, Any]) -> Clip:
    grid_array = reader.get("grid")
    try:
        grid = grid_from_name_and_array(str(meta["grid_name"]), grid_array)
    except ValueError as err:
        raise ClipFileError(f"file {reader.path}: field 'grid' is not a grid spec: {err}") from None
    failure = meta["failure"]
    if failure is not None:
        try:
            failure = Failure(type=failure["type"], frame=failure["frame"], target=tuple(failure["target"]))
        except (KeyError, TypeError) as err:
            raise ClipFileError(f"file {reader.path}: field 'meta' has a malformed failure {failure!r}: {err}") from None
    ego_poses = reader.get("ego_poses")
    if ego_poses.ndim != 2:
        raise ClipFileError(
            f"file {reader.path}: field 'ego_poses' must be float[T, 3] (x, y, yaw per frame), got shape {list(ego_poses.shape)}"
        )
    voxels = {key: _voxels(reader, key, len(ego_poses), grid) for key in ("semantics", "ego", "valid", "instances")}
    return Clip(
        id=meta["id"],
        grid=grid,
        **voxels,
        ego_poses=ego_poses,
        ego_speed=reader.get("ego_speed"),
        ego_accel=reader.get("ego_accel"),
        command=meta["command"],
        agents=_read_table(reader, "agents"),
        speed_limit=meta["speed_limit"],
        route=reader.get("route"),
        source=meta["source"],
        history=meta["history"],
        failure=failure,
        tags=tuple(meta["tags"]) if isinstance(meta["tags"], list) else meta["tags"],
    )


def _voxels(reader: NpzReader, key: str, frames: int, grid: GridSpec) -> np.ndarray:
    """Field ``key``, one voxel grid per frame; its declared shape must be ``[frames, X, Y, Z]`` before anything is read."""
    shape = reader.declared(key)[1]
    if shape != (frames, *grid.shape):
        raise ClipFileError(
            f"file {reader.path}: field {key!r} declares shape {list(shape)}, not {[frames, *grid.shape]} "
            f"(the {frames} frames of 'ego_poses' on grid {grid.describe()}); not read"
        )
    return reader.get(key)


def _split(reader: NpzReader, key: str, flat: np.ndarray) -> list[np.ndarray]:
    offsets = reader.get(f"{key}_offsets")
    if (
        offsets.dtype != np.int64
        or offsets.ndim != 1
        or offsets.size < 1
        or offsets[0] != 0
        or offsets[-1] != len(flat)
        or (np.diff(offsets) < 0).any()
    ):
        raise ClipFileError(f"file {reader.path}: field '{key}_offsets' does not partition '{key}' ({len(flat)} rows)")
    return [flat[a:b] for a, b in pairwise(offsets)]


def _geometry(reader: NpzReader, key: str, data: np.ndarray) -> Any:
    try:
        return shapely.from_wkb(data.tobytes())
    except shapely.errors.ShapelyError as err:
        raise ClipFileError(f"file {reader.path}: field {key!r} is not valid WKB: {err}") from None


def load_clip(path: PathLike) -> Clip:
    """Read and validate the clip stored at ``path`` (a clip file, or the clip of a scenario file).

    Raises ``FileNotFoundError`` for a missing file, :class:`ClipFileError` for a truncated or
    corrupt file or a missing field, and :class:`ClipValidationError` for content that breaks
    the data model; every message names the file.
    """
    with NpzReader(path) as reader:
        clip = _read_clip(reader, _read_meta(reader))
    validate_clip(clip, f"file {path}")
    return clip


def load_scenario(path: PathLike) -> Scenario:
    """Read and validate the scenario stored at ``path``; errors as for :func:`load_clip`."""
    with NpzReader(path) as reader:
        meta = _read_meta(reader)
        if meta["kind"] != "scenario":
            raise ClipFileError(f"file {path}: holds a {meta['kind']!r}, not a scenario")
        lanes_wkb = reader.get("lanes_wkb")
        scenario = Scenario(
            clip=_read_clip(reader, meta),
            drivable=_geometry(reader, "drivable_wkb", reader.get("drivable_wkb")),
            lanes=[_geometry(reader, "lanes_wkb", part) for part in _split(reader, "lanes_wkb", lanes_wkb)],
            lane_centerlines=_split(reader, "lane_centerlines", reader.get("lane_centerlines")),
            agent_futures=_read_table(reader, "agent_futures"),
            static_objects=_read_table(reader, "static_objects"),
            expert_trajectory=reader.get("expert_trajectory"),
        )
    validate_scenario(scenario, f"file {path}")
    return scenario
