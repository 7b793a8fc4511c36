"""The ego vehicle: its size, its footprint, and the ego channel stamped from poses.

Poses are ``(x, y, yaw)`` of the rear-axle centre on the ground, in metres and radians,
in the clip's anchor frame. On flat ground the road surface occupies z index 0 of the
Occ3D grid (z in [-1.0, -0.6] m) and the ego body stands on it, from ``FLAT_GROUND_TOP_Z``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from adr1.config import Config
from adr1.occupancy.boxes import BoxColumns, box_columns_batch, box_z_range, rectangle_corners, voxel_top
from adr1.occupancy.grid import GridSpec

FLAT_GROUND_TOP_Z = -0.6
"""Height (m, anchor frame) of the top of the flat road surface: the base of every standing object."""


@dataclass(frozen=True)
class EgoSpec(Config):
    """Ego vehicle dimensions in metres (NAVSIM's vehicle by default)."""

    length: float = 5.176
    width: float = 2.297
    height: float = 1.777
    rear_axle_to_rear: float = 1.127
    wheelbase: float = 3.089

    @property
    def rear_axle_to_center(self) -> float:
        """Forward distance (m) from the rear-axle centre to the box centre."""
        return 0.5 * self.length - self.rear_axle_to_rear

    def box_centers(self, poses: np.ndarray) -> np.ndarray:
        """Box-centre ``(x, y)`` float[..., 2] for rear-axle poses float[..., 3]."""
        poses = np.asarray(poses, dtype=np.float64)
        d = self.rear_axle_to_center
        return np.stack([poses[..., 0] + d * np.cos(poses[..., 2]), poses[..., 1] + d * np.sin(poses[..., 2])], axis=-1)

    def grown(self, margin: float) -> EgoSpec:
        """The same vehicle with ``margin`` (m) added on every side of its footprint (height and wheelbase kept)."""
        return replace(
            self, length=self.length + 2 * margin, width=self.width + 2 * margin, rear_axle_to_rear=self.rear_axle_to_rear + margin
        )

    def footprint_corners(self, poses: np.ndarray) -> np.ndarray:
        """Footprint corners float[..., 4, 2] (front-left, rear-left, rear-right, front-right)."""
        c = self.box_centers(poses)
        return rectangle_corners(c[..., 0], c[..., 1], np.asarray(poses)[..., 2], self.length, self.width)


NAVSIM_EGO = EgoSpec()


def ego_footprints(grid: GridSpec, poses: np.ndarray, spec: EgoSpec = NAVSIM_EGO) -> BoxColumns:
    """Grid columns under the ego footprint at each of the rear-axle poses float[P, 3] (finite), box ``p`` = pose ``p``."""
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    return box_columns_batch(grid, spec.box_centers(poses), poses[:, 2], spec.length, spec.width)


def ego_columns(grid: GridSpec, pose: np.ndarray, spec: EgoSpec = NAVSIM_EGO) -> tuple[np.ndarray, np.ndarray]:
    """Grid columns ``(ix, iy)`` under the ego footprint at one pose."""
    return ego_footprints(grid, pose, spec).columns(0)


def ego_body_levels(grid: GridSpec, base_z: np.ndarray, spec: EgoSpec = NAVSIM_EGO) -> np.ndarray:
    """z levels bool[P, Z] of the ego body standing on surfaces at heights ``base_z`` float[P] (m).

    The body fills the levels whose centres lie in ``(voxel_top(base), base + height]``: from
    the top of the voxel holding the surface, so it never shares a voxel with the ground.
    """
    base_z = np.asarray(base_z, dtype=np.float64).reshape(-1)
    levels = np.arange(grid.shape[2])
    body = np.zeros((base_z.size, grid.shape[2]), dtype=bool)
    values, where = np.unique(base_z, return_inverse=True)
    for n, base in enumerate(values):
        k0, k1 = box_z_range(grid, float(voxel_top(grid, float(base))), float(base) + spec.height)
        body[where == n] = (levels >= k0) & (levels < k1)
    return body


def stamp_ego(
    grid: GridSpec,
    poses: np.ndarray,
    spec: EgoSpec = NAVSIM_EGO,
    base_z: np.ndarray | None = None,
) -> np.ndarray:
    """The ego channel bool[T, X, Y, Z] for poses float[T, 3].

    ``base_z`` float[T] (or one float for all poses) is the height (m) of the surface the
    body stands on; by default the flat road top, ``FLAT_GROUND_TOP_Z``. The body fills the
    footprint columns at the levels of :func:`ego_body_levels`, so it never shares a voxel
    with the ground it stands on. Poses and heights must be finite.
    """
    poses = np.asarray(poses, dtype=np.float64)
    if poses.ndim != 2 or poses.shape[1] != 3:
        raise ValueError(f"ego poses must be float[T, 3], got shape {poses.shape}")
    if not np.isfinite(poses).all():
        raise ValueError("ego poses contain NaN or infinite values")
    base = np.asarray(FLAT_GROUND_TOP_Z if base_z is None else base_z, dtype=np.float64)
    if base.ndim == 0:
        base = np.full(poses.shape[0], float(base))
    if base.shape != (poses.shape[0],):
        raise ValueError(f"ego base_z must be one height or float[{poses.shape[0]}], got shape {base.shape}")
    if not np.isfinite(base).all():
        raise ValueError("ego base_z contains NaN or infinite values")
    fp = ego_footprints(grid, poses, spec)
    ego = np.zeros((poses.shape[0], *grid.shape), dtype=bool)
    ego[fp.box, fp.ix, fp.iy, :] = ego_body_levels(grid, base, spec)[fp.box]
    return ego
