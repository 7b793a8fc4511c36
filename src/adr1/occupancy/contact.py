"""Geometric contact checks between the ego channel and the world.

These are the ground-truth definitions of "collision" and "off-road" that the world's
safety tests, counterfactual verification and the reward share: the ego collides when an
ego voxel is also an obstacle voxel, and is off-road where the *surface* of a footprint
column (its lowest non-free voxel) is not drivable.
"""

from __future__ import annotations

import numpy as np

from adr1.occupancy.classes import FREE, NON_DRIVABLE, OBSTACLE, class_mask
from adr1.occupancy.ego import NAVSIM_EGO, EgoSpec, ego_footprints
from adr1.occupancy.grid import GridSpec


def surface_index(semantics: np.ndarray) -> np.ndarray:
    """z index of the lowest non-free voxel of every column, int64[..., X, Y] (-1 if the column is empty)."""
    occupied = semantics != FREE
    idx = np.argmax(occupied, axis=-1)
    return np.where(occupied.any(axis=-1), idx, -1)


def surface_class(semantics: np.ndarray) -> np.ndarray:
    """Class of the lowest non-free voxel of every column, uint8[..., X, Y] (``FREE`` if empty)."""
    idx = surface_index(semantics)
    picked = np.take_along_axis(semantics, np.maximum(idx, 0)[..., None], axis=-1)[..., 0]
    return np.where(idx >= 0, picked, FREE).astype(np.uint8)


def ego_overlap(semantics: np.ndarray, ego: np.ndarray, classes: frozenset[int] = OBSTACLE) -> np.ndarray:
    """Voxels per frame that are ego and of a class in ``classes``: int64[T] for arrays [T, X, Y, Z]."""
    if semantics.shape != ego.shape:
        raise ValueError(f"semantics {semantics.shape} and ego {ego.shape} must have the same shape")
    hit = class_mask(classes)[semantics] & ego
    return hit.reshape(hit.shape[0], -1).sum(axis=1)


def footprint_surface(semantics: np.ndarray, grid: GridSpec, poses: np.ndarray, spec: EgoSpec = NAVSIM_EGO) -> list[np.ndarray]:
    """Per frame, the surface classes uint8[n] of the columns under the ego footprint at ``poses[t]``."""
    grid.check_array(semantics, "footprint_surface semantics", leading=1)
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    if poses.shape[0] > semantics.shape[0]:
        raise IndexError(f"footprint_surface: {poses.shape[0]} poses for {semantics.shape[0]} frames")
    fp = ego_footprints(grid, poses, spec)
    surface = surface_class(fp.gather(semantics[: poses.shape[0]]))
    return [surface[a:b] for a, b in zip(fp.starts[:-1], fp.starts[1:])]


def offroad_fraction(
    semantics: np.ndarray, grid: GridSpec, poses: np.ndarray, spec: EgoSpec = NAVSIM_EGO, non_drivable: frozenset[int] = NON_DRIVABLE
) -> np.ndarray:
    """Per frame, the fraction of footprint columns whose surface is in ``non_drivable``: float64[T].

    A footprint that lies wholly outside the grid counts as 0 (nothing is known there).
    """
    table = class_mask(non_drivable)
    return np.array([float(table[s].mean()) if s.size else 0.0 for s in footprint_surface(semantics, grid, poses, spec)])
