"""Agent instances and boxes for an occupancy sequence in one anchor frame.

Two sources, both returning ``(instances int32[T, X, Y, Z], AgentTable)`` with ids stable
across the T frames (1, 2, ... in order of first appearance; 0 = no instance), box centres
``(x, y, z)`` and sizes ``(length, width, height)`` in metres, yaw in radians and velocity
``(vx, vy)`` in m/s, all in the anchor frame (x forward, y left, z up):

- :func:`decompose_instances` needs nothing but the semantics. Per frame and per dynamic
  class, DBSCAN (scikit-learn) clusters the voxel centres; voxels DBSCAN calls noise get no
  instance. Clusters are tracked from frame to frame by the Hungarian assignment
  (``scipy.optimize.linear_sum_assignment``) on the xy distance between each track's
  constant-velocity prediction and each cluster's centroid, same class only, pairs farther
  than a gate left unmatched; a track survives ``max_missed`` frames without a match. Boxes
  are oriented by PCA of the cluster's occupied columns (length along the principal axis),
  span the occupied voxels, and keep their heading continuous along a track, turned to the
  direction of travel when the track moves. Velocities are backward differences of the box
  centres over the frame times (0 at a track's first observation).
- :func:`annotation_instances` uses nuScenes' annotated boxes (read with nuscenes-devkit, the
  optional ``nuscenes`` extra, through :func:`open_nuscenes` and :func:`sample_boxes`): boxes
  of the dynamic classes are moved from the global frame into the anchor frame, and the
  dynamic-class voxels inside each box (grown by a margin) take its instance id. Velocities
  are backward differences to the instance's previous annotation (:func:`annotation_velocity`).

Both are causal: every row of frame ``k`` (its id, box, yaw and velocity) and the instance
ids of frame ``k`` depend on frames ``0 .. k`` only, so the agents a model or planner sees at
the current frame carry nothing of the future frames of a clip.

Categories map to our class ids as nuScenes-lidarseg's 16-class challenge does (Occ3D's
classes 0..16); categories that mapping ignores (animals, ambulances, police cars,
strollers, debris, ...) become 0 ``others``, which is not a dynamic class, so they are no
agents.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.optimize import linear_sum_assignment
from sklearn.cluster import DBSCAN

from adr1.data.clip import FRAME_DT, AgentTable
from adr1.occupancy.boxes import box_voxels
from adr1.occupancy.classes import CLASS_ID, DYNAMIC, check_class_ids, class_mask
from adr1.occupancy.grid import GridSpec
from adr1.occupancy.warp import matrix_from_quaternion, wrap_angle

AGENT_REACH_M = 20.0
"""Annotated agents up to this far (m) beyond the grid's x/y range are kept in the agent table."""
MOVING_SPEED = 0.5
"""m/s: a track faster than this on average so far has its boxes turned to face the direction of travel."""
MAX_VELOCITY_GAP_S = 1.5
"""An annotation whose previous one is older than this (s) gets velocity 0, as nuscenes-devkit's ``box_velocity`` refuses it."""
_FORBIDDEN = 1e9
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


# -- decomposition of the voxels alone -------------------------------------------------------------


_Row = tuple[int, int, int, np.ndarray, np.ndarray, float, np.ndarray]
"""One agent-table row: frame, id, class id, centre xyz, size lwh, yaw, velocity xy."""


@dataclass
class _Cluster:
    """One DBSCAN cluster: its frame, class, voxel indices and centroid (m)."""

    frame: int
    cls: int
    voxels: tuple[np.ndarray, np.ndarray, np.ndarray]
    centroid: np.ndarray


@dataclass
class _Track:
    """One tracked agent: its class and the frames and centroids it was seen at."""

    cls: int
    frames: list[int] = field(default_factory=list)
    centroids: list[np.ndarray] = field(default_factory=list)

    def predict(self, frame: int) -> np.ndarray:
        """Constant-velocity xy position at ``frame`` from the last two observations (the last one if seen once)."""
        last = self.centroids[-1][:2]
        if len(self.frames) < 2:
            return last
        step = (last - self.centroids[-2][:2]) / (self.frames[-1] - self.frames[-2])
        return last + step * (frame - self.frames[-1])


def _clusters(frame: np.ndarray, index: int, grid: GridSpec, eps_m: float, min_samples: int) -> list[_Cluster]:
    """DBSCAN clusters of one frame's dynamic voxels, never mixing classes, in a deterministic order."""
    ix, iy, iz = np.nonzero(_DYNAMIC_TABLE[frame])
    if ix.size == 0:
        return []
    cls = frame[ix, iy, iz]
    centres = np.stack([grid.centers(0)[ix], grid.centers(1)[iy], grid.centers(2)[iz]], axis=1)
    # One DBSCAN for all classes: a fourth coordinate puts each class farther than eps from every other.
    separated = np.concatenate([centres, cls[:, None] * (4.0 * eps_m)], axis=1)
    labels = DBSCAN(eps=eps_m, min_samples=min_samples, algorithm="ball_tree").fit_predict(separated)
    out = []
    for label in range(int(labels.max()) + 1):
        member = np.flatnonzero(labels == label)
        out.append(_Cluster(index, int(cls[member[0]]), (ix[member], iy[member], iz[member]), centres[member].mean(axis=0)))
    return out


def _track(clusters: list[list[_Cluster]], gate_m: float, max_missed: int) -> list[list[int]]:
    """Track index of every cluster of every frame (Hungarian on predicted-centroid distance, gated, same class)."""
    tracks: list[_Track] = []
    assigned: list[list[int]] = []
    for t, current in enumerate(clusters):
        live = [i for i, tr in enumerate(tracks) if t - tr.frames[-1] <= max_missed + 1]
        match = [-1] * len(current)
        if live and current:
            pred = np.array([tracks[i].predict(t) for i in live])
            centroids = np.array([c.centroid[:2] for c in current])
            cost = np.linalg.norm(pred[:, None, :] - centroids[None, :, :], axis=-1)
            same = np.array([[tracks[i].cls == c.cls for c in current] for i in live])
            cost = np.where(same & (cost <= gate_m), cost, _FORBIDDEN)
            for r, col in zip(*linear_sum_assignment(cost)):
                if cost[r, col] < _FORBIDDEN:
                    match[col] = live[r]
        for j, cluster in enumerate(current):
            if match[j] < 0:
                tracks.append(_Track(cluster.cls))
                match[j] = len(tracks) - 1
            tracks[match[j]].frames.append(t)
            tracks[match[j]].centroids.append(cluster.centroid)
        assigned.append(match)
    return assigned


def _oriented_box(grid: GridSpec, voxels: tuple[np.ndarray, np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray, float]:
    """``(centre xyz, size lwh, yaw)`` of the PCA-oriented box spanning a cluster's voxels (metres, radians)."""
    ix, iy, iz = voxels
    columns = np.unique(ix.astype(np.int64) * grid.shape[1] + iy)
    px, py = grid.centers(0)[columns // grid.shape[1]], grid.centers(1)[columns % grid.shape[1]]
    yaw = 0.0
    if columns.size >= 2:
        values, vectors = np.linalg.eigh(np.cov(np.stack([px, py]), bias=True))
        axis = vectors[:, int(np.argmax(values))]
        yaw = float(math.atan2(axis[1], axis[0]))
    c, s = math.cos(yaw), math.sin(yaw)
    along, across = c * px + s * py, -s * px + c * py
    length = float(np.ptp(along)) + grid.voxel[0]
    width = float(np.ptp(across)) + grid.voxel[1]
    ma, mc = 0.5 * (along.max() + along.min()), 0.5 * (across.max() + across.min())
    if width > length:
        length, width, yaw = width, length, yaw + 0.5 * math.pi
    bottom = grid.range_min[2] + int(iz.min()) * grid.voxel[2]
    top = grid.range_min[2] + (int(iz.max()) + 1) * grid.voxel[2]
    centre = np.array([c * ma - s * mc, s * ma + c * mc, 0.5 * (bottom + top)])
    return centre, np.array([length, width, top - bottom]), yaw


def _continuous_yaws(yaws: np.ndarray, velocity: np.ndarray) -> np.ndarray:
    """Box yaws of one track made continuous (each within 90° of the last), facing the motion seen so far.

    Causal: yaw ``i`` reads observations ``0 .. i`` only. It is turned by 180° when the
    track's mean speed over observations ``1 .. i`` (the first has no velocity) exceeds
    :data:`MOVING_SPEED` and its velocities so far point, summed, against the box heading.
    """
    out = yaws.astype(np.float64).copy()
    for i in range(1, out.size):
        if abs(float(wrap_angle(out[i] - out[i - 1]))) > 0.5 * math.pi:
            out[i] += math.pi
    seen = np.arange(out.size)
    mean_speed = np.cumsum(np.linalg.norm(velocity, axis=1)) / np.maximum(seen, 1)
    along = np.cumsum(np.cos(out) * velocity[:, 0] + np.sin(out) * velocity[:, 1])
    out[(seen >= 1) & (mean_speed > MOVING_SPEED) & (along < 0.0)] += math.pi
    return wrap_angle(out)


def decompose_instances(
    semantics: np.ndarray,
    grid: GridSpec,
    *,
    eps_m: float | None = None,
    min_samples: int = 2,
    gate_m: float = 6.0,
    max_missed: int = 1,
    frame_dt: float = FRAME_DT,
) -> tuple[np.ndarray, AgentTable]:
    """Instances and agent boxes of the dynamic-class voxels of ``semantics`` uint8[T, X, Y, Z] (one anchor frame).

    ``eps_m`` is DBSCAN's neighbourhood radius in metres (default two voxel edges, which
    bridges one-voxel holes in lidar-built labels), ``min_samples`` its core-point count
    (default 2: an isolated single voxel is noise), ``gate_m`` the largest xy distance (m)
    between a track's predicted position and a cluster it may take, ``max_missed`` how many
    frames a track may go unseen and still be continued, ``frame_dt`` the seconds between
    frames (for velocities: backward differences, 0 at a track's first observation). See the
    module docstring for the method; frame ``k``'s instances and rows depend on frames
    ``0 .. k`` only. Returns
    ``(instances int32[T, X, Y, Z], agents)`` with the agent rows sorted by frame, then id.
    """
    grid.check_array(semantics, "decompose_instances semantics", leading=1)
    check_class_ids(semantics, "decompose_instances semantics")
    eps = 2.0 * max(grid.voxel) if eps_m is None else float(eps_m)
    if not eps > 0 or min_samples < 1 or not gate_m > 0 or max_missed < 0 or not frame_dt > 0:
        raise ValueError(f"decompose_instances: need eps_m > 0, min_samples >= 1, gate_m > 0, max_missed >= 0 and frame_dt > 0,"
                         f" got {eps}, {min_samples}, {gate_m}, {max_missed}, {frame_dt}")
    clusters = [_clusters(frame, t, grid, eps, min_samples) for t, frame in enumerate(semantics)]
    track_of = _track(clusters, gate_m, max_missed)
    instances = np.zeros(semantics.shape, dtype=np.int32)
    observed: dict[int, list[tuple[int, np.ndarray, np.ndarray, float]]] = {}
    cls_of: dict[int, int] = {}
    for frame_clusters, frame_tracks in zip(clusters, track_of):
        for cluster, track in zip(frame_clusters, frame_tracks):
            ident = track + 1
            instances[(np.full(cluster.voxels[0].shape, cluster.frame), *cluster.voxels)] = ident
            observed.setdefault(ident, []).append((cluster.frame, *_oriented_box(grid, cluster.voxels)))
            cls_of[ident] = cluster.cls
    rows: list[_Row] = []
    for ident, obs in observed.items():
        frames = np.array([o[0] for o in obs])
        centres = np.array([o[1] for o in obs])
        velocity = np.zeros((frames.size, 2))
        velocity[1:] = np.diff(centres[:, :2], axis=0) / (np.diff(frames) * frame_dt)[:, None]
        yaws = _continuous_yaws(np.array([o[3] for o in obs]), velocity)
        rows.extend((int(f), ident, cls_of[ident], c, o[2], float(y), v) for f, c, o, y, v in zip(frames, centres, obs, yaws, velocity))
    return instances, _table(rows)


def _table(rows: list[_Row]) -> AgentTable:
    """An :class:`AgentTable` of ``rows``, sorted by frame then id."""
    if not rows:
        return AgentTable.empty()
    rows = sorted(rows, key=lambda r: (r[0], r[1]))
    return AgentTable(
        frame=np.array([r[0] for r in rows], np.int32), id=np.array([r[1] for r in rows], np.int32),
        cls=np.array([r[2] for r in rows], np.uint8), center=np.array([r[3] for r in rows], np.float32).reshape(-1, 3),
        size=np.array([r[4] for r in rows], np.float32).reshape(-1, 3), yaw=np.array([r[5] for r in rows], np.float32),
        velocity=np.array([r[6] for r in rows], np.float32).reshape(-1, 2),
    )


# -- nuScenes annotations (optional extra) ------------------------------------------------------------


class NuScenesExtraMissing(ImportError):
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
            " instances from DBSCAN instead") from None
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
        raise ValueError(f"{where}: sample {sample_token!r} is not in nuScenes {nusc.version} at {nusc.dataroot}"
                         " (is it the same nuScenes version as the Occ3D annotations?)") from None
    rows = []
    for ann_token in sample["anns"]:
        ann = nusc.get("sample_annotation", ann_token)
        cls = NUSCENES_CATEGORY_CLASS.get(ann["category_name"], CLASS_ID["others"])
        if cls not in DYNAMIC:
            continue
        width, length, height = (float(v) for v in ann["size"])
        rows.append((ann["instance_token"], cls, ann["translation"], (length, width, height), ann["rotation"],
                     annotation_velocity(nusc, ann)))
    if not rows:
        return SampleBoxes((), np.zeros(0, np.uint8), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 4)), np.zeros((0, 3)))
    inst, classes, center, size, rotation, velocity = zip(*rows)
    return SampleBoxes(tuple(inst), np.array(classes, np.uint8), np.array(center, np.float64), np.array(size, np.float64),
                       np.array(rotation, np.float64), np.array(velocity, np.float64))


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
    rows: list[_Row] = []
    for k, frame_boxes in enumerate(boxes):
        for n in sorted(range(len(frame_boxes.instance)), key=lambda i: frame_boxes.instance[i]):
            ident = ids.setdefault(frame_boxes.instance[n], len(ids) + 1)
            box = a @ matrix_from_quaternion(frame_boxes.center[n], frame_boxes.rotation[n])
            if (box[:2, 3] > low).all() and (box[:2, 3] < reach).all():
                rows.append((k, ident, int(frame_boxes.cls[n]), box[:3, 3], frame_boxes.size[n],
                             math.atan2(box[1, 0], box[0, 0]), (a[:3, :3] @ frame_boxes.velocity[n])[:2]))
    table = _table(rows)
    instances = np.zeros(semantics.shape, dtype=np.int32)
    for k, ident, centre, size, yaw in zip(table.frame, table.id, table.center, table.size, table.yaw):
        ix, iy, iz = box_voxels(grid, centre, size + 2.0 * margin, float(yaw))
        dyn = _DYNAMIC_TABLE[semantics[k, ix, iy, iz]]
        instances[k, ix[dyn], iy[dyn], iz[dyn]] = ident
    return instances, table
