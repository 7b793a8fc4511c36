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

from dataclasses import dataclass

import numpy as np

from adr1.occupancy.grid import GridSpec

_EPS = 1e-6


def rectangle_corners(
    cx: np.ndarray | float, cy: np.ndarray | float, yaw: np.ndarray | float, length: np.ndarray | float, width: np.ndarray | float
) -> np.ndarray:
    """Corners float[..., 4, 2] of rectangles, counter-clockwise from front-left."""
    cx, cy, yaw, length, width = np.broadcast_arrays(*(np.asarray(a, dtype=np.float64) for a in (cx, cy, yaw, length, width)))
    c, s = np.cos(yaw), np.sin(yaw)
    local = np.array([[0.5, 0.5], [-0.5, 0.5], [-0.5, -0.5], [0.5, -0.5]])
    lx = local[:, 0] * length[..., None]
    ly = local[:, 1] * width[..., None]
    x = cx[..., None] + c[..., None] * lx - s[..., None] * ly
    y = cy[..., None] + s[..., None] * lx + c[..., None] * ly
    return np.stack([x, y], axis=-1)


@dataclass(frozen=True)
class BoxColumns:
    """The grid columns of N boxes, flattened and grouped by box.

    Column ``n`` is ``(ix[n], iy[n])`` (grid indices, inside the grid) of box ``box[n]``;
    box ``b`` owns columns ``starts[b] <= n < starts[b + 1]``, ordered by ``ix`` then ``iy``.
    """

    box: np.ndarray
    ix: np.ndarray
    iy: np.ndarray
    starts: np.ndarray

    @property
    def counts(self) -> np.ndarray:
        """int64[N]: columns inside the grid per box."""
        return np.diff(self.starts)

    def columns(self, b: int) -> tuple[np.ndarray, np.ndarray]:
        """Grid indices ``(ix, iy)`` of box ``b``'s columns, as :func:`box_columns` gives them."""
        sl = slice(int(self.starts[b]), int(self.starts[b + 1]))
        return self.ix[sl], self.iy[sl]

    def gather(self, volumes: np.ndarray) -> np.ndarray:
        """The columns [M, Z] of volumes [..., X, Y, Z] whose leading axes hold the N boxes' frames in C order.

        Only those columns are read, so a broadcast (stride-0) array is never expanded.
        """
        lead = np.unravel_index(self.box, volumes.shape[:-3])
        return volumes[(*lead, self.ix, self.iy)]

    def per_box(self, values: np.ndarray) -> np.ndarray:
        """float64[N]: the sum of per-column ``values`` float[M] over each box's columns."""
        return np.bincount(self.box, weights=values, minlength=self.starts.size - 1)


def box_columns_batch(
    grid: GridSpec, centers: np.ndarray, yaws: np.ndarray, lengths: np.ndarray | float, widths: np.ndarray | float
) -> BoxColumns:
    """The grid columns of N rectangles at once, each exactly as :func:`box_columns` gives them.

    ``centers`` float[N, 2] (m), ``yaws`` float[N] (rad), ``lengths`` and ``widths`` float[N]
    or one number each (m), all in the grid's frame and finite. Each box is tested over a
    window of columns as wide as the largest box's diagonal, so a batch of similar boxes (ego
    poses) is cheap; a single box is faster through :func:`box_columns`.
    """
    centers = np.asarray(centers, dtype=np.float64).reshape(-1, 2)
    n = centers.shape[0]
    box = np.empty((n, 5))
    box[:, :2] = centers
    for k, (name, given) in enumerate((("yaws", yaws), ("lengths", lengths), ("widths", widths)), start=2):
        values = np.asarray(given, dtype=np.float64)
        if values.ndim and values.shape != (n,):
            raise ValueError(f"box {name} must be one number or float[{n}], got shape {values.shape}")
        box[:, k] = values
    if not np.isfinite(box).all():
        raise ValueError("box centres, yaws and sizes must be finite")
    half = 0.5 * np.hypot(box[:, 3], box[:, 4])
    diameter = 2.0 * float(half.max()) if n else 0.0
    lo, offset = [], []
    for axis in (0, 1):
        lo.append(np.floor((box[:, axis] - half - grid.range_min[axis]) / grid.voxel[axis]).astype(np.int64))
        idx = lo[axis][:, None] + np.arange(int(np.ceil(diameter / grid.voxel[axis])) + 2)
        centre = grid.range_min[axis] + (idx + 0.5) * grid.voxel[axis] - box[:, axis, None]
        offset.append(np.where((idx >= 0) & (idx < grid.shape[axis]), centre, np.nan))  # NaN: outside the grid, never inside
    inside = _inside(offset[0][:, :, None], offset[1][:, None, :], *(box[:, k, None, None] for k in (2, 3, 4)))
    owner, rest = np.divmod(np.flatnonzero(inside), inside.shape[1] * inside.shape[2])
    a, b = np.divmod(rest, inside.shape[2])
    ix, iy = lo[0][owner] + a, lo[1][owner] + b
    counts = np.bincount(owner, minlength=n)
    small = np.nonzero(counts == 0)[0]
    if small.size:
        keep, ci, cj = point_columns(grid, box[small, 0], box[small, 1])
        if keep.any():
            owner, ix, iy = (np.concatenate([v, w[keep]]) for v, w in ((owner, small), (ix, ci), (iy, cj)))
            order = np.argsort(owner, kind="stable")
            owner, ix, iy = owner[order], ix[order], iy[order]
            counts[small[keep]] = 1
    return BoxColumns(box=owner, ix=ix, iy=iy, starts=np.concatenate([[0], np.cumsum(counts)]))


def box_columns(grid: GridSpec, cx: float, cy: float, yaw: float, length: float, width: float) -> tuple[np.ndarray, np.ndarray]:
    """Indices ``(ix, iy)`` of the grid columns of one rectangle, ordered by ``ix`` then ``iy``.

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
    inside = _inside(px, py, yaw, length, width)
    if not inside.any():
        keep, ci, cj = point_columns(grid, np.array([cx]), np.array([cy]))
        return ci[keep], cj[keep]
    return ii[inside].ravel(), jj[inside].ravel()


def _inside(px: np.ndarray, py: np.ndarray, yaw: np.ndarray | float, length: np.ndarray | float, width: np.ndarray | float) -> np.ndarray:
    """Whether column centres at offsets ``(px, py)`` (m) from a box centre lie in its half-open rectangle (broadcast)."""
    c, s = np.cos(yaw), np.sin(yaw)
    along = c * px + s * py
    across = -s * px + c * py
    return (along >= -0.5 * length - _EPS) & (along < 0.5 * length - _EPS) & (across >= -0.5 * width - _EPS) & (across < 0.5 * width - _EPS)


def point_columns(grid: GridSpec, x: np.ndarray | float, y: np.ndarray | float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(in_grid, i, j)``: the columns holding the points ``(x, y)`` (m) and whether each lies in the grid.

    Where an object too small to hold any column centre goes, so that it never vanishes.
    """
    i, j = grid.index_of(x, 0), grid.index_of(y, 1)
    return (i >= 0) & (i < grid.shape[0]) & (j >= 0) & (j < grid.shape[1]), i, j


def level_mask(grid: GridSpec, z_bottom: np.ndarray | float, z_top: np.ndarray | float) -> np.ndarray:
    """bool[..., Z]: the z levels whose centres lie in ``(z_bottom, z_top]`` (m; ``z_bottom``, ``z_top`` float[...])."""
    zc = grid.centers(2)
    return (zc > np.asarray(z_bottom)[..., None] + _EPS) & (zc <= np.asarray(z_top)[..., None] + _EPS)


def box_z_range(grid: GridSpec, z_bottom: float, z_top: float) -> tuple[int, int]:
    """``(k0, k1)``: the z levels ``k0 <= k < k1`` whose centres lie in ``(z_bottom, z_top]``.

    A box thinner than the gap between two centres covers the level containing its middle.
    The result is clipped to the grid and may be empty (``k0 == k1``) above or below it.
    """
    inside = np.nonzero(level_mask(grid, z_bottom, z_top))[0]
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
    return grid.range_min[2] + (surface_level(grid, z) + 1) * grid.voxel[2]


def surface_level(grid: GridSpec, z: np.ndarray | float) -> np.ndarray:
    """z index (int64, may lie outside the grid) of the level holding a surface whose top is at height ``z`` (m).

    A top on a voxel edge belongs to the level below the edge (flat road, -0.6 m: level 0).
    """
    return grid.index_of(np.asarray(z, dtype=np.float64) - _EPS, 2)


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
