"""Rasterising oriented 3D boxes into a voxel grid.

A box is ``centre (x, y, z)``, ``size (length, width, height)`` and ``yaw`` (radians,
counter-clockwise from +x), all in the grid's frame, metres. A column ``(i, j)`` belongs
to the box when its centre lies inside the box's footprint rectangle, taken half-open in
the box's own axes (``-L/2 <= along < L/2``, likewise across), so two disjoint boxes never
share a voxel and a box whose edges fall on column centres covers exactly its size. A box
too small to hold any column centre (a pedestrian or a cone on a coarse grid) covers the
column containing its centre, so small objects never vanish. A z level belongs to it when the level's centre lies in
``(z_bottom, z_top]``; a box thinner than a voxel still covers the level containing its
middle. With the Occ3D convention (surface voxels at z index 0, ground top at -0.6 m) an
object standing on flat ground therefore starts on top of the surface voxel.
"""

from __future__ import annotations

import numpy as np

from adr1.occupancy.grid import GridSpec

_EPS = 1e-6


def rectangle_corners(cx: np.ndarray, cy: np.ndarray, yaw: np.ndarray, length: np.ndarray, width: np.ndarray) -> np.ndarray:
    """Corners float[..., 4, 2] of rectangles, counter-clockwise from front-left."""
    cx, cy, yaw, length, width = np.broadcast_arrays(*(np.asarray(a, dtype=np.float64) for a in (cx, cy, yaw, length, width)))
    c, s = np.cos(yaw), np.sin(yaw)
    local = np.array([[0.5, 0.5], [-0.5, 0.5], [-0.5, -0.5], [0.5, -0.5]])
    lx = local[:, 0] * length[..., None]
    ly = local[:, 1] * width[..., None]
    x = cx[..., None] + c[..., None] * lx - s[..., None] * ly
    y = cy[..., None] + s[..., None] * lx + c[..., None] * ly
    return np.stack([x, y], axis=-1)


def box_columns(grid: GridSpec, cx: float, cy: float, yaw: float, length: float, width: float) -> tuple[np.ndarray, np.ndarray]:
    """Indices ``(ix, iy)`` of the grid columns whose centres lie inside the rectangle.

    Columns outside the grid are dropped. Only the rectangle's bounding window is tested.
    """
    half = 0.5 * np.hypot(length, width)
    lo_i = max(int(np.floor((cx - half - grid.range_min[0]) / grid.voxel[0])), 0)
    hi_i = min(int(np.ceil((cx + half - grid.range_min[0]) / grid.voxel[0])), grid.shape[0] - 1)
    lo_j = max(int(np.floor((cy - half - grid.range_min[1]) / grid.voxel[1])), 0)
    hi_j = min(int(np.ceil((cy + half - grid.range_min[1]) / grid.voxel[1])), grid.shape[1] - 1)
    if lo_i > hi_i or lo_j > hi_j:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty
    ii, jj = np.meshgrid(np.arange(lo_i, hi_i + 1), np.arange(lo_j, hi_j + 1), indexing="ij")
    px = grid.range_min[0] + (ii + 0.5) * grid.voxel[0] - cx
    py = grid.range_min[1] + (jj + 0.5) * grid.voxel[1] - cy
    c, s = np.cos(yaw), np.sin(yaw)
    along = c * px + s * py
    across = -s * px + c * py
    inside = (along >= -0.5 * length - _EPS) & (along < 0.5 * length - _EPS) & (across >= -0.5 * width - _EPS) & (across < 0.5 * width - _EPS)
    if not inside.any():
        return _centre_column(grid, cx, cy)
    return ii[inside].ravel(), jj[inside].ravel()


def _centre_column(grid: GridSpec, cx: float, cy: float) -> tuple[np.ndarray, np.ndarray]:
    """The column containing ``(cx, cy)``, or none outside the grid: where an object too small for any column centre goes."""
    i, j = int(grid.index_of(cx, 0)), int(grid.index_of(cy, 1))
    if 0 <= i < grid.shape[0] and 0 <= j < grid.shape[1]:
        return np.array([i]), np.array([j])
    empty = np.zeros(0, dtype=np.int64)
    return empty, empty


def box_z_range(grid: GridSpec, z_bottom: float, z_top: float) -> tuple[int, int]:
    """``(k0, k1)``: the z levels ``k0 <= k < k1`` whose centres lie in ``(z_bottom, z_top]``.

    A box thinner than the gap between two centres covers the level containing its middle.
    The result is clipped to the grid and may be empty (``k0 == k1``) above or below it.
    """
    zc = grid.centers(2)
    inside = np.nonzero((zc > z_bottom + _EPS) & (zc <= z_top + _EPS))[0]
    if inside.size:
        return int(inside[0]), int(inside[-1]) + 1
    k = int(grid.index_of(0.5 * (z_bottom + z_top), 2))
    if 0 <= k < grid.shape[2]:
        return k, k + 1
    return 0, 0


def voxel_top(grid: GridSpec, z: np.ndarray | float) -> np.ndarray:
    """Top (m) of the z level holding a surface whose top is at height ``z``.

    An object standing on that surface starts here, so it never shares a voxel with the
    surface, whatever the surface height (flat road: -0.6 m on both presets' level 0).
    """
    k = grid.index_of(np.asarray(z, dtype=np.float64) - _EPS, 2)
    return grid.range_min[2] + (k + 1) * grid.voxel[2]


def box_voxels(grid: GridSpec, center: np.ndarray, size: np.ndarray, yaw: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Voxel indices ``(ix, iy, iz)`` covered by one oriented box."""
    cx, cy, cz = (float(v) for v in center)
    length, width, height = (float(v) for v in size)
    ix, iy = box_columns(grid, cx, cy, float(yaw), length, width)
    k0, k1 = box_z_range(grid, cz - 0.5 * height, cz + 0.5 * height)
    nz = k1 - k0
    if nz <= 0 or ix.size == 0:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty, empty
    iz = np.tile(np.arange(k0, k1), ix.size)
    return np.repeat(ix, nz), np.repeat(iy, nz), iz


def rasterise_boxes(
    volume: np.ndarray,
    grid: GridSpec,
    centers: np.ndarray,
    sizes: np.ndarray,
    yaws: np.ndarray,
    values: np.ndarray | int | bool,
) -> np.ndarray:
    """Write ``values[n]`` into the voxels of box ``n`` of ``volume`` (in place; returned).

    ``centers`` and ``sizes`` are float[N, 3] (metres), ``yaws`` float[N] (radians);
    later boxes overwrite earlier ones where they overlap.
    """
    grid.check_array(volume, "rasterise_boxes volume")
    centers = np.asarray(centers, dtype=np.float64).reshape(-1, 3)
    sizes = np.asarray(sizes, dtype=np.float64).reshape(-1, 3)
    yaws = np.asarray(yaws, dtype=np.float64).reshape(-1)
    values = np.broadcast_to(np.asarray(values), (centers.shape[0],))
    for n in range(centers.shape[0]):
        ix, iy, iz = box_voxels(grid, centers[n], sizes[n], yaws[n])
        volume[ix, iy, iz] = values[n]
    return volume
