"""The ego footprint at many poses at once, and the ego's z levels.

:func:`adr1.occupancy.ego_columns` finds the columns under the footprint one pose at a
time (about 0.3 ms each); the reward needs them for G x F poses per call. This module
applies the very same rule to all poses together: a column belongs to the footprint when
its centre lies inside the half-open footprint rectangle (``box_columns``' rule, same
arithmetic and tolerance, so the columns are identical), tested over a W_x x W_y window of
columns per pose (the rectangle's circumscribed square, whatever the yaw).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from adr1.occupancy.boxes import _EPS as BOX_EPS  # box_columns' edge tolerance: the columns must match it exactly
from adr1.occupancy.boxes import box_z_range, voxel_top
from adr1.occupancy.ego import NAVSIM_EGO, EgoSpec
from adr1.occupancy.grid import GridSpec


@dataclass(frozen=True)
class Footprints:
    """Footprint columns of P poses, flattened and sorted by pose.

    Column ``n`` is ``(ix[n], iy[n])`` (grid indices, inside the grid) under the footprint of
    pose ``pose[n]``; pose ``p`` owns columns ``starts[p] <= n < starts[p + 1]``.
    """

    pose: np.ndarray
    ix: np.ndarray
    iy: np.ndarray
    starts: np.ndarray

    @property
    def counts(self) -> np.ndarray:
        """int64[P]: footprint columns inside the grid per pose."""
        return np.diff(self.starts)

    def columns(self, p: int) -> tuple[np.ndarray, np.ndarray]:
        """Grid indices ``(ix, iy)`` of pose ``p``'s footprint columns, as :func:`ego_columns` gives them."""
        sl = slice(int(self.starts[p]), int(self.starts[p + 1]))
        return self.ix[sl], self.iy[sl]

    def gather(self, volumes: np.ndarray) -> np.ndarray:
        """The footprint columns [N, Z] of volumes [..., X, Y, Z] whose leading axes hold the P poses' frames in C order.

        Only those columns are read, so a broadcast (stride-0) array is never expanded.
        """
        lead = np.unravel_index(self.pose, volumes.shape[:-3])
        return volumes[(*lead, self.ix, self.iy)]

    def per_pose(self, values: np.ndarray) -> np.ndarray:
        """float64[P]: the sum of per-column ``values`` float[N] over each pose's columns."""
        return np.bincount(self.pose, weights=values, minlength=self.starts.size - 1)


def window_size(grid: GridSpec, spec: EgoSpec = NAVSIM_EGO) -> tuple[int, int]:
    """``(W_x, W_y)``: columns per window axis that hold the footprint at any yaw and offset."""
    diameter = math.hypot(spec.length, spec.width)
    return tuple(int(math.ceil(diameter / v)) + 2 for v in grid.voxel[:2])  # type: ignore[return-value]


def footprints(grid: GridSpec, poses: np.ndarray, spec: EgoSpec = NAVSIM_EGO) -> Footprints:
    """Footprint columns of rear-axle poses float[P, 3] (anchor frame, m, rad); poses must be finite."""
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    centers = spec.box_centers(poses)
    half = 0.5 * np.hypot(spec.length, spec.width)
    yaw = poses[:, 2]
    c, s = np.cos(yaw)[:, None, None], np.sin(yaw)[:, None, None]
    size = window_size(grid, spec)
    starts, offsets, in_grid = [], [], []
    for axis in (0, 1):
        lo = np.floor((centers[:, axis] - half - grid.range_min[axis]) / grid.voxel[axis]).astype(np.int64)
        idx = lo[:, None] + np.arange(size[axis])
        starts.append(lo)
        offsets.append(grid.range_min[axis] + (idx + 0.5) * grid.voxel[axis] - centers[:, axis, None])
        in_grid.append((idx >= 0) & (idx < grid.shape[axis]))
    px, py = offsets[0][:, :, None], offsets[1][:, None, :]
    along = c * px + s * py
    across = -s * px + c * py
    half_l, half_w = 0.5 * spec.length, 0.5 * spec.width
    inside = ((along >= -half_l - BOX_EPS) & (along < half_l - BOX_EPS) & (across >= -half_w - BOX_EPS) & (across < half_w - BOX_EPS)
              & in_grid[0][:, :, None] & in_grid[1][:, None, :])
    pose, a, b = np.nonzero(inside)
    counts = inside.sum(axis=(1, 2))
    return Footprints(pose=pose, ix=starts[0][pose] + a, iy=starts[1][pose] + b, starts=np.concatenate([[0], np.cumsum(counts)]))


def ego_levels(grid: GridSpec, base_z: np.ndarray, spec: EgoSpec, bubble_m: float) -> tuple[np.ndarray, np.ndarray]:
    """z levels of the ego body and of the clearance bubble above its roof, bool[P, Z] each.

    ``base_z`` float[P] is the height (m) of the surface each body stands on, ``roof = base
    + height``. The body holds the levels :func:`adr1.occupancy.stamp_ego` fills (centres
    in ``(voxel_top(base), roof]``: from the top of the voxel holding the surface); the
    bubble the levels above the body whose span overlaps ``(roof, roof + bubble_m]``, so a
    bubble thinner than a voxel still takes the level just above the body.
    """
    base_z = np.asarray(base_z, dtype=np.float64).reshape(-1)
    levels = np.arange(grid.shape[2])
    edges = grid.edges(2)
    body = np.zeros((base_z.size, grid.shape[2]), dtype=bool)
    bubble = np.zeros_like(body)
    values, where = np.unique(base_z, return_inverse=True)
    for n, base in enumerate(values):
        roof = float(base) + spec.height
        k0, k1 = box_z_range(grid, float(voxel_top(grid, float(base))), roof)
        rows = where == n
        body[rows] = (levels >= k0) & (levels < k1)
        bubble[rows] = (levels >= k1) & (edges[:-1] < roof + bubble_m) & (edges[1:] > roof)
    return body, bubble
