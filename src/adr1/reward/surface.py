"""Per-frame terms read from the columns under the ego footprint: off-road, stability, clearance.

Inputs are the footprint columns of P poses (:class:`adr1.occupancy.boxes.BoxColumns`, box p = pose p) and
their voxels ``columns`` int[N, Z], gathered from each pose's frame, or those columns'
surfaces (:func:`column_surfaces`). A column's *surface* is its lowest non-free voxel
(:func:`adr1.occupancy.surface_index`).
"""

from __future__ import annotations

import numpy as np

from adr1.occupancy.boxes import BoxColumns
from adr1.occupancy.contact import surface_class, surface_index
from adr1.occupancy.grid import GridSpec
from adr1.reward.membership import in_classes


def column_surfaces(columns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(level, cls)`` int64 / uint8[N]: each column's surface level (-1 if empty) and class (``FREE`` if empty)."""
    return surface_index(columns), surface_class(columns)


def _fraction(hits: np.ndarray, size: np.ndarray) -> np.ndarray:
    return np.divide(hits, size, out=np.zeros(size.shape), where=size > 0)


def offroad_terms(fp: BoxColumns, surface: tuple[np.ndarray, np.ndarray], non_drivable: frozenset[int]) -> np.ndarray:
    """float64[P]: fraction of footprint columns whose surface class is in ``non_drivable``.

    An empty column has surface ``FREE`` (17) and counts only if 17 is in ``non_drivable``;
    a pose with no footprint column inside the grid scores 0.
    """
    return _fraction(fp.per_box(in_classes(surface[1], non_drivable)), fp.counts)


def stability_terms(fp: BoxColumns, surface: tuple[np.ndarray, np.ndarray], grid: GridSpec, drivable: frozenset[int]) -> np.ndarray:
    """float64[P]: population variance (m^2) of the surface heights of the footprint columns whose surface is drivable.

    A column's height is the centre z of its surface voxel; the variance is taken over the
    integer level indices and scaled by the voxel height squared, so a flat surface gives
    exactly 0. Fewer than two such columns give 0.
    """
    level, cls = surface
    use = in_classes(cls, drivable) & (level >= 0)
    n = fp.per_box(use)
    mean = fp.per_box(level * use) / np.maximum(n, 1)
    var = fp.per_box((level - mean[fp.box]) ** 2 * use) / np.maximum(n, 1)
    return np.where(n >= 2, var * grid.voxel[2] ** 2, 0.0)


def clearance_terms(fp: BoxColumns, columns: np.ndarray, bubble: np.ndarray, classes: frozenset[int]) -> np.ndarray:
    """float64[P]: fraction of the bubble voxels (footprint columns x ``bubble`` levels bool[P, Z]) of a class in ``classes``.

    An empty bubble (no footprint column in the grid, or the bubble above the grid) scores 0.
    """
    lo, hi = level_span(bubble)
    hits = (in_classes(columns[:, lo:hi], classes) & bubble[fp.box, lo:hi]).sum(axis=1)
    return _fraction(fp.per_box(hits), fp.counts * bubble.sum(axis=1))


def level_span(levels: np.ndarray) -> tuple[int, int]:
    """``(lo, hi)``: the smallest z range holding every level marked in ``levels`` bool[P, Z] (``(0, 0)`` if none)."""
    used = np.nonzero(levels.any(axis=0))[0]
    return (int(used[0]), int(used[-1]) + 1) if used.size else (0, 0)
