"""The regions RFB measures in: V_crit around the commanded path, and dilated agent boxes.

Everything is in the clip's anchor frame (metres, radians) on a :class:`GridSpec`; poses are
rear-axle ``(x, y, yaw)`` as in :class:`~adr1.occupancy.ego.EgoSpec`. Columns belong to a
rectangle by the rule of :func:`~adr1.occupancy.boxes.box_columns` (column centre inside,
half-open), so a region agrees voxel for voxel with the ego stamp and the agent boxes.
"""

from __future__ import annotations

import numpy as np

from adr1.occupancy.boxes import box_columns_batch, box_voxels
from adr1.occupancy.ego import NAVSIM_EGO, EgoSpec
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
    for a, b in zip(poses[:-1], poses[1:]):
        n = max(int(np.ceil(np.hypot(*(b[:2] - a[:2])) / spacing)), 1)
        u = np.arange(1, n + 1)[:, None] / n
        step = np.array([b[0] - a[0], b[1] - a[1], wrap_angle(b[2] - a[2])])
        out.append(a + u * step)
    sweep = np.vstack(out)
    sweep[:, 2] = wrap_angle(sweep[:, 2])
    return sweep


def critical_columns(grid: GridSpec, trajectory: np.ndarray, start: np.ndarray | None = None,
                     spec: EgoSpec = NAVSIM_EGO, margin: float = CRITICAL_MARGIN_M) -> np.ndarray:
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


def critical_volume(grid: GridSpec, trajectory: np.ndarray, start: np.ndarray | None = None,
                    spec: EgoSpec = NAVSIM_EGO, margin: float = CRITICAL_MARGIN_M) -> np.ndarray:
    """bool[X, Y, Z]: V_crit, the :func:`critical_columns` at all heights."""
    columns = critical_columns(grid, trajectory, start, spec, margin)
    return np.broadcast_to(columns[:, :, None], grid.shape).copy()


def dilated_box_voxels(grid: GridSpec, center: np.ndarray, size: np.ndarray, yaw: float,
                       margin: float = CRITICAL_MARGIN_M) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Voxel indices ``(ix, iy, iz)`` of a box (centre m, size lwh m, yaw rad) grown by ``margin`` on every side."""
    return box_voxels(grid, np.asarray(center, dtype=np.float64), np.asarray(size, dtype=np.float64) + 2 * margin, yaw)
