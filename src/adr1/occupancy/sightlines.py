"""Sight lines from one point through a voxel grid, for every voxel at once.

The sight line of voxel ``v`` from an origin ``o`` (metres, the grid's frame) is the ray
from ``o`` to ``v``'s centre. Voxels are taken in shells of growing L-infinity distance from
``o`` (in voxel units): the sight line of ``v`` crosses the plane of voxel centres one step
nearer ``o`` along its dominant axis at one point, and the light reaching ``v`` is the
bilinear interpolation, at that point, of the light reaching the four voxels around it times
their transparency (free 1, occupied 0), as the XDraw viewshed algorithm (Franklin & Ray
1994) interpolates terrain sight lines. Going outward instead gives the share of each sight
line that ends on an occupied voxel beyond ``v``. One pass over the shells (a few NumPy steps
per shell and dominant axis, ~100 shells at the Occ3D grid) serves every voxel; the cost does
not depend on how many rays a sensor has. A voxel is in sight when at least half of its light
arrives.

Approximations: the interpolation blurs shadow edges by about a voxel, and a voxel whose
four neighbours include one of its own shell (possible only near a diagonal, with weight
under 1/distance) reads that neighbour as it stands (lit, unless its group came first).
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import pairwise

import numpy as np

from adr1.occupancy.grid import GridSpec

SEEN_LIGHT = 0.5
"""Share of a sight line's light (or of its rays that end on something) from which a voxel counts as reached."""

Groups = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]
"""Voxels grouped by shell and dominant axis (:func:`_groups`)."""


def _groups(grid: GridSpec, o: np.ndarray) -> Groups:
    """Voxels grouped by shell and dominant axis: ``(order, starts, shells, axes)``.

    ``o`` is the origin in voxel units. ``order`` holds the flat voxel indices by shell
    (floor of the L-infinity distance of the centre), then dominant axis; group ``g`` is
    ``order[starts[g]:starts[g + 1]]``, its shell ``shells[g]`` and its axis ``axes[g]``.
    """
    rel = [np.abs(np.arange(n, dtype=np.float32) + np.float32(0.5 - o[i])) for i, n in enumerate(grid.shape)]
    mx, my, mz = rel[0][:, None, None], rel[1][None, :, None], rel[2][None, None, :]
    dist = np.maximum(np.maximum(mx, my), mz)
    dominant = np.where((mx >= my) & (mx >= mz), 0, np.where(my >= mz, 1, 2))
    key = (np.floor(dist).astype(np.int32) * 3 + dominant).astype(np.int16).reshape(-1)
    order = np.argsort(key, kind="stable")
    counts = np.bincount(key, minlength=3)
    present = np.flatnonzero(counts)
    starts = np.concatenate([[0], np.cumsum(counts[present])])
    return order, starts, present // 3, present % 3


def _stencil(grid: GridSpec, o: np.ndarray, sel: np.ndarray, axis: int, outward: bool) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """The four voxels around the crossing of the sight lines of voxels ``sel`` (dominant along ``axis``) with the next centre plane.

    The plane is the one a step nearer the origin (``outward``: farther); returns the four
    neighbours' flat indices (``N`` for a point off the grid) and their bilinear weights.
    """
    size = int(np.prod(grid.shape))
    strides = (grid.shape[1] * grid.shape[2], grid.shape[2], 1)
    index = np.unravel_index(sel, grid.shape)
    rel_a = index[axis].astype(np.float32) + np.float32(0.5 - o[axis])
    scale = np.float32(1) + np.float32(1) / np.abs(rel_a) if outward else np.float32(1) - np.float32(1) / np.abs(rel_a)
    plane = index[axis] + np.where((rel_a > 0) == outward, 1, -1)
    inside = (plane >= 0) & (plane < grid.shape[axis])
    flat = plane * strides[axis]
    (b, c) = ((axis + 1) % 3, (axis + 2) % 3)
    bases, fracs = [], []
    for m in (b, c):
        point = (index[m].astype(np.float32) + np.float32(0.5 - o[m])) * scale + np.float32(o[m] - 0.5)  # index units
        base = np.floor(point).astype(np.int64)
        bases.append(base)
        fracs.append(point - base)
    neighbours, weights = [], []
    for db, dc in ((0, 0), (1, 0), (0, 1), (1, 1)):
        cb, cc = bases[0] + db, bases[1] + dc
        if outward:
            ok = inside & (cb >= 0) & (cb < grid.shape[b]) & (cc >= 0) & (cc < grid.shape[c])
            neighbours.append(np.where(ok, flat + cb * strides[b] + cc * strides[c], size))
        else:  # the crossing point lies between the origin and the voxel: clamp to the grid
            cb, cc = np.clip(cb, 0, grid.shape[b] - 1), np.clip(cc, 0, grid.shape[c] - 1)
            neighbours.append(flat + cb * strides[b] + cc * strides[c])
        weights.append((fracs[0] if db else 1 - fracs[0]) * (fracs[1] if dc else 1 - fracs[1]))
    return neighbours, weights


def _light(occupied: np.ndarray, grid: GridSpec, o: np.ndarray, root: int, groups: Groups) -> np.ndarray:
    """float32[N]: the share of light from the origin reaching each voxel (1 in the open, 0 in shadow)."""
    order, starts, shells, axes = groups
    size = occupied.size
    light = np.ones(size + 1, dtype=np.float32)
    clear = np.append(~occupied, False).astype(np.float32)
    for (lo, hi), shell, axis in zip(pairwise(starts), shells, axes):
        sel = order[lo:hi]
        if shell == 0:  # within one step of the origin: only the root's own voxel lies between
            light[sel] = 0.0 if occupied[root] else 1.0
            continue
        neighbours, weights = _stencil(grid, o, sel, int(axis), outward=False)
        light[sel] = sum(w * light[nb] * clear[nb] for nb, w in zip(neighbours, weights))
    light[root] = 1.0
    return light[:size]


def _ends(occupied: np.ndarray, grid: GridSpec, o: np.ndarray, groups: Groups) -> np.ndarray:
    """float32[N]: the share of each voxel's sight line, continued beyond it, that ends on an occupied voxel inside the grid."""
    order, starts, shells, axes = groups
    size = occupied.size
    ahead = np.zeros(size + 1, dtype=np.float32)
    stop = np.append(occupied, False).astype(np.float32)
    for g in range(len(shells) - 1, -1, -1):
        if shells[g] == 0:
            continue
        sel = order[starts[g] : starts[g + 1]]
        neighbours, weights = _stencil(grid, o, sel, int(axes[g]), outward=True)
        ahead[sel] = sum(w * (stop[nb] + (1 - stop[nb]) * ahead[nb]) for nb, w in zip(neighbours, weights))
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
    groups = _groups(grid, o)
    clear = (_light(flat, grid, o, root, groups) >= SEEN_LIGHT).reshape(grid.shape)
    lit = _lit_faces(clear & ~occupied, root_index)  # type: ignore[arg-type]
    returns = flat | (_ends(flat, grid, o, groups) >= SEEN_LIGHT)
    return SightLines(clear, lit, returns.reshape(grid.shape))
