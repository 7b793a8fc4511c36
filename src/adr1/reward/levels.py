"""The ego's z levels at each pose: its body, and the clearance bubble above its roof."""

from __future__ import annotations

import numpy as np

from adr1.occupancy.ego import EgoSpec, ego_body_levels
from adr1.occupancy.grid import GridSpec


def ego_levels(grid: GridSpec, base_z: np.ndarray, spec: EgoSpec, bubble_m: float) -> tuple[np.ndarray, np.ndarray]:
    """z levels of the ego body and of the clearance bubble above its roof, bool[P, Z] each.

    ``base_z`` float[P] is the height (m) of the surface each body stands on, ``roof = base
    + height``. The body holds the levels :func:`adr1.occupancy.stamp_ego` fills
    (:func:`adr1.occupancy.ego.ego_body_levels`); the bubble the levels above the body whose
    span overlaps ``(roof, roof + bubble_m]``, so a bubble thinner than a voxel still takes
    the level just above the body.
    """
    base_z = np.asarray(base_z, dtype=np.float64).reshape(-1)
    body = ego_body_levels(grid, base_z, spec)
    levels = np.arange(grid.shape[2])
    above = np.where(body.any(axis=1), grid.shape[2] - np.argmax(body[:, ::-1], axis=1), 0)
    edges = grid.edges(2)
    roof = (base_z + spec.height)[:, None]
    bubble = (levels >= above[:, None]) & (edges[:-1] < roof + bubble_m) & (edges[1:] > roof)
    return body, bubble
