"""Sight lines from one point through a voxel grid, for every voxel at once.

The sight line of voxel ``v`` from an origin ``o`` (metres, the grid's frame) is the ray
from ``o`` to ``v``'s centre. Voxels are taken in shells of growing L-infinity distance from
``o`` (in voxel units): the sight line of ``v`` crosses the plane of voxel centres one step
nearer ``o`` along its dominant axis at one point, and the light reaching ``v`` is the
bilinear interpolation, at that point, of the light reaching the four voxels around it times
their transparency (free 1, occupied 0), as the XDraw viewshed algorithm (Franklin & Ray
1994) interpolates terrain sight lines. Going outward instead gives the share of each sight
line that ends on an occupied voxel beyond ``v``. One pass over the shells (a NumPy step per
shell, ~100 at the Occ3D grid) serves every voxel; the cost does not depend on how many rays
a sensor has. A voxel is in sight when at least half of its light arrives.

Approximations: the interpolation blurs shadow edges by about a voxel, and a voxel whose
four neighbours include one of the same shell (possible only near a diagonal, with weight
under 1/distance) reads that neighbour as lit.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import pairwise

import numpy as np

from adr1.occupancy.grid import GridSpec

SEEN_LIGHT = 0.5
"""Share of a sight line's light (or of its rays that end on something) from which a voxel counts as reached."""


def _stencil(grid: GridSpec, o: np.ndarray, outward: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """For every voxel, the four voxels around its sight line's crossing of the neighbouring shell's centre plane.

    ``o`` is the origin in voxel units. Returns ``(order, starts, neighbours, weights)``:
    voxels sorted by shell (outward: farthest first), where each shell starts in that order,
    neighbours int32[N, 4] (``N`` for a point off the grid) and their bilinear weights
    float32[N, 4]. Voxels within one step of the origin have no stencil: their neighbours
    are all ``N``.
    """
    size = int(np.prod(grid.shape))
    index = [i.reshape(-1) for i in np.indices(grid.shape, dtype=np.int32)]
    rel = [index[i].astype(np.float32) + np.float32(0.5 - o[i]) for i in range(3)]
    mag = [np.abs(r) for r in rel]
    dist = np.maximum(np.maximum(mag[0], mag[1]), mag[2])
    dominant = np.where((mag[0] >= mag[1]) & (mag[0] >= mag[2]), 0, np.where(mag[1] >= mag[2], 1, 2))
    dominant[dist < 1.0] = -1
    strides = (grid.shape[1] * grid.shape[2], grid.shape[2], 1)
    neighbours = np.full((size, 4), size, dtype=np.int32)
    weights = np.zeros((size, 4), dtype=np.float32)
    for a in range(3):
        sel = np.flatnonzero(dominant == a)
        scale = np.float32(1) + np.float32(1) / dist[sel] if outward else np.float32(1) - np.float32(1) / dist[sel]
        step = np.where(rel[a][sel] > 0, 1, -1).astype(np.int32)
        plane = index[a][sel] + (step if outward else -step)
        flat = plane * np.int32(strides[a])
        inside = (plane >= 0) & (plane < grid.shape[a])
        parts = []
        for m in ((a + 1) % 3, (a + 2) % 3):
            point = rel[m][sel] * scale + np.float32(o[m] - 0.5)  # index units: voxel i's centre is at i
            base = np.floor(point).astype(np.int32)
            parts.append((m, base, point - base))
        (b, base_b, f_b), (c, base_c, f_c) = parts
        for k, (db, dc) in enumerate(((0, 0), (1, 0), (0, 1), (1, 1))):
            cb, cc = base_b + db, base_c + dc
            if outward:
                ok = inside & (cb >= 0) & (cb < grid.shape[b]) & (cc >= 0) & (cc < grid.shape[c])
            else:  # the crossing point lies between the origin and the voxel: clamp to the grid
                cb, cc = np.clip(cb, 0, grid.shape[b] - 1), np.clip(cc, 0, grid.shape[c] - 1)
                ok = np.ones(sel.size, dtype=bool)
            neighbours[sel, k] = np.where(ok, flat + cb * np.int32(strides[b]) + cc * np.int32(strides[c]), size)
            weights[sel, k] = (f_b if db else 1 - f_b) * (f_c if dc else 1 - f_c)
    shell = np.floor(dist).astype(np.int64)
    order = np.argsort(-shell if outward else shell, kind="stable")
    counts = np.bincount(shell, minlength=int(shell.max()) + 1)
    starts = np.concatenate([[0], np.cumsum(counts[::-1] if outward else counts)])
    return order, starts, neighbours, weights


def _light(occupied: np.ndarray, grid: GridSpec, o: np.ndarray, root: int) -> np.ndarray:
    """float32[N]: the share of light from the origin reaching each voxel (1 in the open, 0 in shadow)."""
    order, starts, neighbours, weights = _stencil(grid, o, outward=False)
    size = occupied.size
    light = np.ones(size + 1, dtype=np.float32)
    clear = np.append(~occupied, False).astype(np.float32)
    near = neighbours[:, 0] == size
    light[:size][near] = 0.0 if occupied[root] else 1.0
    light[root] = 1.0
    for lo, hi in pairwise(starts):
        sel = order[lo:hi]
        sel = sel[~near[sel]]
        nb = neighbours[sel]
        light[sel] = (weights[sel] * light[nb] * clear[nb]).sum(axis=1)
    return light[:size]


def _ends(occupied: np.ndarray, grid: GridSpec, o: np.ndarray) -> np.ndarray:
    """float32[N]: the share of each voxel's sight line, continued beyond it, that ends on an occupied voxel inside the grid."""
    order, starts, neighbours, weights = _stencil(grid, o, outward=True)
    size = occupied.size
    ahead = np.zeros(size + 1, dtype=np.float32)
    stop = np.append(occupied, False).astype(np.float32)
    for lo, hi in pairwise(starts):
        sel = order[lo:hi]
        nb = neighbours[sel]
        ahead[sel] = (weights[sel] * (stop[nb] + (1 - stop[nb]) * ahead[nb])).sum(axis=1)
    return ahead[:size]


def _lit_faces(lit: np.ndarray, root: tuple[int, int, int]) -> np.ndarray:
    """bool[3, X, Y, Z]: voxels whose face neighbour on the origin's side along axis 0, 1, 2 is ``lit``."""
    out = np.zeros((3, *lit.shape), dtype=bool)
    for axis, r in enumerate(root):

        def cut(lo: int | None, hi: int | None, axis: int = axis) -> tuple[slice, ...]:
            return tuple(slice(lo, hi) if a == axis else slice(None) for a in range(3))

        out[axis][cut(None, r)] = lit[cut(1, r + 1)]
        out[axis][cut(r + 1, None)] = lit[cut(r, -1)]
    return out


@dataclass(frozen=True)
class SightLines:
    """What the sight lines from one origin reach; every array is on the grid, bool[X, Y, Z] unless said.

    ``clear``: no occupied voxel lies on the sight line between the origin and the voxel's
    centre (the voxel itself may be occupied: a ray stops there). ``lit_faces`` bool[3, X, Y, Z]:
    the voxel's face on the origin's side along x, y, z has a free, clear neighbour (light
    reaches that face). ``returns``: the voxel is occupied or an occupied voxel lies beyond it
    on its sight line inside the grid (a ray through it ends on something).
    """

    clear: np.ndarray
    lit_faces: np.ndarray
    returns: np.ndarray

    @property
    def seen(self) -> np.ndarray:
        """Voxels in sight: their centre, or a face of theirs.

        The faces keep a surface seen at a grazing angle: the line to the centre of a road
        voxel 20 m away runs through the road voxels before it, the line to the free voxel
        above it does not.
        """
        return self.clear | self.lit_faces.any(axis=0)


def sight_lines(occupied: np.ndarray, grid: GridSpec, origin: np.ndarray) -> SightLines:
    """The sight lines from ``origin`` float[3] (m, the grid's frame) through ``occupied`` bool[X, Y, Z].

    An origin outside the grid sees nothing: every mask is all false.
    """
    occupied = np.asarray(occupied, dtype=bool)
    if occupied.shape != grid.shape:
        raise ValueError(f"sight_lines: occupied has shape {occupied.shape}, grid {grid.shape}")
    origin = np.asarray(origin, dtype=np.float64).reshape(3)
    lo, hi = np.array(grid.range_min), np.array(grid.range_max)
    if not ((origin >= lo) & (origin < hi)).all():
        return SightLines(np.zeros(grid.shape, dtype=bool), np.zeros((3, *grid.shape), dtype=bool), np.zeros(grid.shape, dtype=bool))
    o = (origin - lo) / np.array(grid.voxel)
    root_index = tuple(int(i) for i in np.floor(o))
    root = int(np.ravel_multi_index(root_index, grid.shape))
    flat = occupied.reshape(-1)
    clear = (_light(flat, grid, o, root) >= SEEN_LIGHT).reshape(grid.shape)
    lit = _lit_faces(clear & ~occupied, root_index)  # type: ignore[arg-type]
    returns = flat | (_ends(flat, grid, o) >= SEEN_LIGHT)
    return SightLines(clear, lit, returns.reshape(grid.shape))
