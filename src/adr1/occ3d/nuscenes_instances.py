"""Agent instances and boxes of an Occ3D sequence from nuScenes' annotated boxes: :func:`annotation_instances`.

Returns ``(instances int32[T, X, Y, Z], AgentTable)`` like
:func:`adr1.occupancy.instances.decompose_instances` (the default source, from the voxels
alone), with ids stable across the T frames (1, 2, ... in order of first appearance; 0 = no
instance), box centres ``(x, y, z)`` and sizes ``(length, width, height)`` in metres, yaw in
radians and velocity ``(vx, vy)`` in m/s, all in the anchor frame (x forward, y left, z up).
The boxes are read with nuscenes-devkit (the optional ``nuscenes`` extra) through
:func:`open_nuscenes` and :func:`sample_boxes`: boxes of the dynamic classes are moved from the
global frame into the anchor frame, and the dynamic-class voxels inside each box (grown by a
margin) take its instance id. Velocities are backward differences to the instance's previous
annotation (:func:`annotation_velocity`).

Causal: every row of frame ``k`` (its id, box, yaw and velocity) and the instance ids of
frame ``k`` depend on frames ``0 .. k`` only, so the agents a model or planner sees at the
current frame carry nothing of the future frames of a clip.

Categories map to our class ids as nuScenes-lidarseg's 16-class challenge does (Occ3D's
classes 0..16); categories that mapping ignores (animals, ambulances, police cars,
strollers, debris, ...) become 0 ``others``, which is not a dynamic class, so they are no
agents.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from adr1.errors import Adr1Error
from adr1.occupancy.agents import AgentRow, AgentTable
from adr1.occupancy.boxes import box_voxels
from adr1.occupancy.classes import CLASS_ID, DYNAMIC, class_mask
from adr1.occupancy.grid import GridSpec
from adr1.occupancy.warp import matrix_from_quaternion

AGENT_REACH_M = 20.0
"""Annotated agents up to this far (m) beyond the grid's x/y range are kept in the agent table."""
MAX_VELOCITY_GAP_S = 1.5
"""An annotation whose previous one is older than this (s) gets velocity 0, as nuscenes-devkit's ``box_velocity`` refuses it."""
_DYNAMIC_TABLE = class_mask(DYNAMIC)

NUSCENES_CATEGORY_CLASS: dict[str, int] = {
    **{f"human.pedestrian.{k}": CLASS_ID["pedestrian"] for k in ("adult", "child", "police_officer", "construction_worker")},
    **{f"human.pedestrian.{k}": CLASS_ID["others"] for k in ("wheelchair", "stroller", "personal_mobility")},
    "animal": CLASS_ID["others"],
    "vehicle.car": CLASS_ID["car"],
    "vehicle.motorcycle": CLASS_ID["motorcycle"],
    "vehicle.bicycle": CLASS_ID["bicycle"],
    "vehicle.bus.bendy": CLASS_ID["bus"],
    "vehicle.bus.rigid": CLASS_ID["bus"],
    "vehicle.truck": CLASS_ID["truck"],
    "vehicle.construction": CLASS_ID["construction_vehicle"],
    "vehicle.emergency.ambulance": CLASS_ID["others"],
    "vehicle.emergency.police": CLASS_ID["others"],
    "vehicle.trailer": CLASS_ID["trailer"],
    "movable_object.barrier": CLASS_ID["barrier"],
    "movable_object.trafficcone": CLASS_ID["traffic_cone"],
    "movable_object.pushable_pullable": CLASS_ID["others"],
    "movable_object.debris": CLASS_ID["others"],
    "static_object.bicycle_rack": CLASS_ID["others"],
}
"""nuScenes annotation category → our class id (lidarseg-16 mapping); unknown categories are ``others``."""

NUSCENES_VERSIONS: tuple[str, ...] = ("v1.0-trainval", "v1.0-mini", "v1.0-test")
"""Table folders looked for under a nuScenes root, in this order, when no version is given."""


class NuScenesExtraMissing(Adr1Error, ImportError):
    """nuscenes-devkit (the ``nuscenes`` extra) is not installed."""


@dataclass(frozen=True)
class SampleBoxes:
    """The annotated boxes of dynamic classes of one nuScenes sample, in the global frame.

    ``instance`` holds nuScenes instance tokens; ``cls`` uint8[N] our class ids; ``center``
    float64[N, 3] (m); ``size`` float64[N, 3] as (length, width, height) in metres (nuScenes
    stores width, length, height); ``rotation`` float64[N, 4] quaternions (w, x, y, z), box to
    global; ``velocity`` float64[N, 3] in m/s, global frame, from :func:`annotation_velocity`
    (the previous annotation only; 0 at an instance's first annotation).
    """

    instance: tuple[str, ...]
    cls: np.ndarray
    center: np.ndarray
    size: np.ndarray
    rotation: np.ndarray
    velocity: np.ndarray


def open_nuscenes(root: str | os.PathLike[str], version: str | None = None) -> Any:
    """A ``nuscenes.nuscenes.NuScenes`` for the tables at ``root/<version>``.

    ``version`` defaults to the first of :data:`NUSCENES_VERSIONS` present under ``root``.
    nuscenes-devkit is imported here, never at module import: without it this raises
    :class:`NuScenesExtraMissing` saying how to install it.
    """
    try:
        from nuscenes.nuscenes import NuScenes
    except ImportError as err:
        raise NuScenesExtraMissing(
            f"--nuscenes needs nuscenes-devkit ({err}). Install the optional extra, pip install 'adr1[nuscenes]'; the devkit"
            " pins numpy < 2, so give it its own environment (see docs/occ3d.md), or import without --nuscenes to take"
            " instances from DBSCAN instead"
        ) from None
    root = Path(root)
    if version is None:
        found = [v for v in NUSCENES_VERSIONS if (root / v).is_dir()]
        if not found:
            raise FileNotFoundError(2, f"no nuScenes table folder ({', '.join(NUSCENES_VERSIONS)}) under the nuScenes root", str(root))
        version = found[0]
    elif not (root / version).is_dir():
        raise FileNotFoundError(2, f"no nuScenes table folder {version!r} under the nuScenes root", str(root / version))
    try:
        return NuScenes(version=version, dataroot=str(root), verbose=False)
    except (AssertionError, KeyError, ValueError, OSError) as err:
        raise ValueError(f"nuScenes {version} at {root} could not be loaded by nuscenes-devkit: {type(err).__name__}: {err}") from None


def annotation_velocity(nusc: Any, annotation: dict[str, Any]) -> np.ndarray:
    """Velocity float64[3] (m/s, global frame) of nuScenes ``annotation`` (a ``sample_annotation`` record).

    The backward difference to the instance's previous annotation: displacement over the
    time between the two samples. Unlike nuscenes-devkit's ``box_velocity``, which takes the
    central difference over the previous and next annotations, it never reads a later
    sample. 0 at an instance's first annotation, and where the previous one is more than
    :data:`MAX_VELOCITY_GAP_S` older (the devkit's limit) or not older at all.
    """
    if not annotation["prev"]:
        return np.zeros(3)
    prev = nusc.get("sample_annotation", annotation["prev"])
    dt = 1e-6 * (nusc.get("sample", annotation["sample_token"])["timestamp"] - nusc.get("sample", prev["sample_token"])["timestamp"])
    if not 0.0 < dt <= MAX_VELOCITY_GAP_S:
        return np.zeros(3)
    return (np.asarray(annotation["translation"], np.float64) - np.asarray(prev["translation"], np.float64)) / dt


def sample_boxes(nusc: Any, sample_token: str, where: str) -> SampleBoxes:
    """The boxes of dynamic classes annotated in nuScenes sample ``sample_token`` (``where`` names it in errors)."""
    try:
        sample = nusc.get("sample", sample_token)
    except KeyError:
        raise ValueError(
            f"{where}: sample {sample_token!r} is not in nuScenes {nusc.version} at {nusc.dataroot}"
            " (is it the same nuScenes version as the Occ3D annotations?)"
        ) from None
    rows = []
    for ann_token in sample["anns"]:
        ann = nusc.get("sample_annotation", ann_token)
        cls = NUSCENES_CATEGORY_CLASS.get(ann["category_name"], CLASS_ID["others"])
        if cls not in DYNAMIC:
            continue
        width, length, height = (float(v) for v in ann["size"])
        rows.append(
            (ann["instance_token"], cls, ann["translation"], (length, width, height), ann["rotation"], annotation_velocity(nusc, ann))
        )
    if not rows:
        return SampleBoxes((), np.zeros(0, np.uint8), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 4)), np.zeros((0, 3)))
    inst, classes, center, size, rotation, velocity = zip(*rows)
    return SampleBoxes(
        tuple(inst),
        np.array(classes, np.uint8),
        np.array(center, np.float64),
        np.array(size, np.float64),
        np.array(rotation, np.float64),
        np.array(velocity, np.float64),
    )


def annotation_instances(
    semantics: np.ndarray,
    grid: GridSpec,
    boxes: Sequence[SampleBoxes],
    anchor_from_world: np.ndarray,
    *,
    margin_m: float | None = None,
) -> tuple[np.ndarray, AgentTable]:
    """Instances and agents of ``semantics`` uint8[T, X, Y, Z] from each frame's annotated boxes.

    ``boxes[k]`` are frame ``k``'s boxes in the global frame and ``anchor_from_world``
    float[4, 4] maps global points into the anchor frame. Instance tokens get ids 1, 2, ... in
    order of first appearance (tokens sorted within a frame). A box's instance voxels are
    the dynamic-class voxels whose centres lie inside it grown by ``margin_m`` on every side
    (default half a voxel, for voxels that straddle its faces); where grown boxes overlap the
    higher id wins. Agents are kept out to :data:`AGENT_REACH_M` beyond the grid.
    """
    grid.check_array(semantics, "annotation_instances semantics", leading=1)
    if len(boxes) != semantics.shape[0]:
        raise ValueError(f"annotation_instances: {len(boxes)} frames of boxes for {semantics.shape[0]} frames of semantics")
    a = np.asarray(anchor_from_world, dtype=np.float64)
    margin = 0.5 * max(grid.voxel) if margin_m is None else float(margin_m)
    reach = np.array(grid.range_max[:2]) + AGENT_REACH_M
    low = np.array(grid.range_min[:2]) - AGENT_REACH_M
    ids: dict[str, int] = {}
    rows: list[AgentRow] = []
    for k, frame_boxes in enumerate(boxes):
        for n in sorted(range(len(frame_boxes.instance)), key=lambda i: frame_boxes.instance[i]):
            ident = ids.setdefault(frame_boxes.instance[n], len(ids) + 1)
            box = a @ matrix_from_quaternion(frame_boxes.center[n], frame_boxes.rotation[n])
            if (box[:2, 3] > low).all() and (box[:2, 3] < reach).all():
                rows.append(
                    (
                        k,
                        ident,
                        int(frame_boxes.cls[n]),
                        box[:3, 3],
                        frame_boxes.size[n],
                        math.atan2(box[1, 0], box[0, 0]),
                        (a[:3, :3] @ frame_boxes.velocity[n])[:2],
                    )
                )
    table = AgentTable.from_rows(rows)
    instances = np.zeros(semantics.shape, dtype=np.int32)
    for k, ident, centre, size, yaw in zip(table.frame, table.id, table.center, table.size, table.yaw):
        ix, iy, iz = box_voxels(grid, centre, size + 2.0 * margin, float(yaw))
        dyn = _DYNAMIC_TABLE[semantics[k, ix, iy, iz]]
        instances[k, ix[dyn], iy[dyn], iz[dyn]] = ident
    return instances, table
