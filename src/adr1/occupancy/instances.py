"""Agent instances and boxes of an occupancy sequence from its voxels alone: :func:`decompose_instances`.

Input and output are in one frame of reference for the whole sequence (a clip's anchor frame:
x forward, y left, z up, metres). Per frame and per dynamic class, DBSCAN (scikit-learn)
clusters the voxel centres; voxels DBSCAN calls noise get no instance. Clusters are tracked
from frame to frame by the Hungarian assignment (``scipy.optimize.linear_sum_assignment``) on
the xy distance between each track's constant-velocity prediction and each cluster's
centroid, same class only, pairs farther than a gate left unmatched; a track survives
``max_missed`` frames without a match. Boxes are oriented by PCA of the cluster's occupied
columns (length along the principal axis), span the occupied voxels, and keep their heading
continuous along a track, turned to the direction of travel when the track moves. Velocities
(m/s) are backward differences of the box centres over the frame times (0 at a track's first
observation). Ids are stable across the T frames (1, 2, ... in order of first appearance;
0 = no instance).

Causal: every row of frame ``k`` (its id, box, yaw and velocity) and the instance ids of
frame ``k`` depend on frames ``0 .. k`` only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import linear_sum_assignment
from sklearn.cluster import DBSCAN

from adr1.occupancy.agents import AgentRow, AgentTable
from adr1.occupancy.classes import DYNAMIC, check_class_ids, class_mask
from adr1.occupancy.grid import GridSpec
from adr1.occupancy.warp import wrap_angle

MOVING_SPEED = 0.5
"""m/s: a track faster than this on average so far has its boxes turned to face the direction of travel."""
_FORBIDDEN = 1e9
_DYNAMIC_TABLE = class_mask(DYNAMIC)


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


def oriented_box(grid: GridSpec, voxels: tuple[np.ndarray, np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray, float]:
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
    frame_dt: float,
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
        raise ValueError(
            f"decompose_instances: need eps_m > 0, min_samples >= 1, gate_m > 0, max_missed >= 0 and frame_dt > 0,"
            f" got {eps}, {min_samples}, {gate_m}, {max_missed}, {frame_dt}"
        )
    clusters = [_clusters(frame, t, grid, eps, min_samples) for t, frame in enumerate(semantics)]
    track_of = _track(clusters, gate_m, max_missed)
    instances = np.zeros(semantics.shape, dtype=np.int32)
    observed: dict[int, list[tuple[int, np.ndarray, np.ndarray, float]]] = {}
    cls_of: dict[int, int] = {}
    for frame_clusters, frame_tracks in zip(clusters, track_of):
        for cluster, track in zip(frame_clusters, frame_tracks):
            ident = track + 1
            instances[(np.full(cluster.voxels[0].shape, cluster.frame), *cluster.voxels)] = ident
            observed.setdefault(ident, []).append((cluster.frame, *oriented_box(grid, cluster.voxels)))
            cls_of[ident] = cluster.cls
    rows: list[AgentRow] = []
    for ident, obs in observed.items():
        frames = np.array([o[0] for o in obs])
        centres = np.array([o[1] for o in obs])
        velocity = np.zeros((frames.size, 2))
        velocity[1:] = np.diff(centres[:, :2], axis=0) / (np.diff(frames) * frame_dt)[:, None]
        yaws = _continuous_yaws(np.array([o[3] for o in obs]), velocity)
        rows.extend((int(f), ident, cls_of[ident], c, o[2], float(y), v) for f, c, o, y, v in zip(frames, centres, obs, yaws, velocity))
    return instances, AgentTable.from_rows(rows)
