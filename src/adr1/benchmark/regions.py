"""The regions RFB measures in: V_crit around the commanded path, the commanded footprints, dilated agent boxes.

Poses are rear-axle ``(x, y, yaw)`` as in :class:`~adr1.occupancy.ego.EgoSpec`, metres and
radians, given in the clip's anchor frame. :func:`critical_columns` works in the frame its poses
are given in; the ``*_per_frame`` functions return one mask per future frame in either
convention (:mod:`adr1.occupancy.frames`): in the anchor frame every frame's mask is the same
region, ego-centred frame k's mask is that region seen from the ego at commanded pose k. Columns belong to a
rectangle by the rule of :func:`~adr1.occupancy.boxes.box_columns` (column centre inside,
half-open), so a region agrees voxel for voxel with the ego stamp and the agent boxes.
"""

from __future__ import annotations

from itertools import pairwise

import numpy as np

from adr1.occupancy.boxes import box_columns_batch, box_voxels
from adr1.occupancy.ego import NAVSIM_EGO, EgoSpec, ego_footprints
from adr1.occupancy.frames import check_frame, poses_in_ego_frame
from adr1.occupancy.grid import GridSpec
from adr1.occupancy.warp import wrap_angle

CRITICAL_MARGIN_M = 1.0
"""How far (m) V_crit reaches beyond the swept ego footprint, and DAF beyond an agent's box."""


def sweep_poses(trajectory: np.ndarray, start: np.ndarray, spacing: float) -> np.ndarray:
    """Poses float64[M, 3] from ``start`` through every pose of ``trajectory`` [F, 3], at most ``spacing`` m apart.

    Position is interpolated linearly and yaw along the shorter way round between
    consecutive poses; every given pose is kept.
    """
    poses = np.vstack([np.asarray(start, dtype=np.float64).reshape(1, 3), np.asarray(trajectory, dtype=np.float64)])
    out = [poses[:1]]
    for a, b in pairwise(poses):
        n = max(int(np.ceil(np.hypot(*(b[:2] - a[:2])) / spacing)), 1)
        u = np.arange(1, n + 1)[:, None] / n
        step = np.array([b[0] - a[0], b[1] - a[1], wrap_angle(b[2] - a[2])])
        out.append(a + u * step)
    sweep = np.vstack(out)
    sweep[:, 2] = wrap_angle(sweep[:, 2])
    return sweep


def critical_columns(
    grid: GridSpec, trajectory: np.ndarray, start: np.ndarray | None = None, spec: EgoSpec = NAVSIM_EGO, margin: float = CRITICAL_MARGIN_M
) -> np.ndarray:
    """bool[X, Y]: the columns of V_crit, the ego footprint swept along ``trajectory`` dilated by ``margin``.

    ``trajectory`` float[F, 3] are the commanded future poses; the sweep starts at ``start``
    (default the anchor pose, ``(0, 0, 0)``, where the ego is at t). The footprint grown by
    ``margin`` on every side (length and width + 2 * margin, same centre) is placed at
    poses no more than half a voxel apart along the path and the columns it covers are
    united.
    """
    if margin < 0:
        raise ValueError(f"V_crit margin must be >= 0 m, got {margin}")
    start = np.zeros(3) if start is None else start
    mask = np.zeros(grid.bev_shape, dtype=bool)
    poses = sweep_poses(trajectory, start, 0.5 * min(grid.voxel[:2]))
    columns = box_columns_batch(grid, spec.box_centers(poses), poses[:, 2], spec.length + 2 * margin, spec.width + 2 * margin)
    mask[columns.ix, columns.iy] = True
    return mask


def critical_columns_per_frame(
    grid: GridSpec,
    trajectory: np.ndarray,
    start: np.ndarray | None = None,
    frame: str = "anchor",
    spec: EgoSpec = NAVSIM_EGO,
    margin: float = CRITICAL_MARGIN_M,
) -> np.ndarray:
    """bool[F, X, Y]: V_crit's columns at each of the F future frames of ``trajectory`` float[F, 3] (anchor frame).

    Anchor frame: :func:`critical_columns` at every frame. Ego-centred: at frame k, the same
    swept path (from ``start`` through the F poses) expressed in the ego frame at pose k, so the
    region stays where it is in the world and moves in the grid as the ego drives through it.
    """
    traj = np.asarray(trajectory, dtype=np.float64)
    start = np.zeros(3) if start is None else np.asarray(start, dtype=np.float64)
    if check_frame(frame, "V_crit frame") == "anchor":
        return np.broadcast_to(critical_columns(grid, traj, start, spec, margin), (traj.shape[0], *grid.bev_shape)).copy()
    return np.stack(
        [critical_columns(grid, poses_in_ego_frame(traj, pose), poses_in_ego_frame(start, pose), spec, margin) for pose in traj]
    )


def footprint_columns_per_frame(grid: GridSpec, trajectory: np.ndarray, frame: str = "anchor", spec: EgoSpec = NAVSIM_EGO) -> np.ndarray:
    """bool[F, X, Y]: the columns under the ego footprint at commanded pose k, for each frame k.

    Anchor frame: the footprint at ``trajectory[k]``; ego-centred: at the origin of every frame.
    """
    traj = np.asarray(trajectory, dtype=np.float64)
    poses = traj if check_frame(frame, "footprint frame") == "anchor" else np.zeros_like(traj)
    fp = ego_footprints(grid, poses, spec)
    mask = np.zeros((traj.shape[0], *grid.bev_shape), dtype=bool)
    mask[fp.box, fp.ix, fp.iy] = True
    return mask


def critical_volume(
    grid: GridSpec, trajectory: np.ndarray, start: np.ndarray | None = None, spec: EgoSpec = NAVSIM_EGO, margin: float = CRITICAL_MARGIN_M
) -> np.ndarray:
    """bool[X, Y, Z]: V_crit, the :func:`critical_columns` at all heights."""
    columns = critical_columns(grid, trajectory, start, spec, margin)
    return np.broadcast_to(columns[:, :, None], grid.shape).copy()


def dilated_box_voxels(
    grid: GridSpec, center: np.ndarray, size: np.ndarray, yaw: float, margin: float = CRITICAL_MARGIN_M
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Voxel indices ``(ix, iy, iz)`` of a box (centre m, size lwh m, yaw rad) grown by ``margin`` on every side."""
    return box_voxels(grid, np.asarray(center, dtype=np.float64), np.asarray(size, dtype=np.float64) + 2 * margin, yaw)
