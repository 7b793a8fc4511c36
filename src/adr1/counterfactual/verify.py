"""Geometric verification: which failures a clip's ego channel actually shows, and when.

Definitions (those of :mod:`adr1.occupancy.contact`, on the stored voxels):

* **dynamic** at frame k: an ego voxel is also a dynamic-class voxel (bicycle, bus, car,
  construction vehicle, motorcycle, pedestrian, trailer, truck);
* **static** at frame k: an ego voxel is also a static-obstacle voxel (others, barrier,
  traffic cone, manmade, vegetation) — a curb is sidewalk, a ground class, and never counts;
* **off-road** at frame k: at least ``offroad_threshold`` of the footprint's columns have a
  non-drivable surface (other_flat, sidewalk, terrain, vegetation).

Only future frames (``history .. T-1``) are examined; frame numbers are clip frame indices.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from adr1.data.clip import Clip
from adr1.occupancy.classes import DYNAMIC, STATIC_OBSTACLE
from adr1.occupancy.contact import ego_overlap, offroad_fraction
from adr1.occupancy.ego import NAVSIM_EGO, EgoSpec

REJECTION_REASONS: tuple[str, ...] = ("no_target", "limits", "leaves_grid", "not_reached", "wrong_failure_first")
"""Why a candidate is rejected: no target of the mode in reach; a kinematic limit broken; a
future footprint not wholly inside the grid; the planned failure never happens in the
horizon; another failure comes first (see :func:`judge`)."""


@dataclass(frozen=True)
class FailureFrames:
    """The first clip frame index of each failure type in a clip's future, ``None`` where it never happens."""

    dynamic: int | None
    static: int | None
    offroad: int | None

    def of(self, mode: str) -> int | None:
        """First frame of ``mode`` (dynamic / static / offroad)."""
        return getattr(self, mode)

    @property
    def first(self) -> int | None:
        """First frame of any failure."""
        frames = [f for f in (self.dynamic, self.static, self.offroad) if f is not None]
        return min(frames) if frames else None

    @property
    def safe(self) -> bool:
        """No failure of any type in the future frames."""
        return self.first is None


def _first(flags: np.ndarray, offset: int) -> int | None:
    hits = np.nonzero(flags)[0]
    return int(hits[0]) + offset if hits.size else None


def failure_frames(clip: Clip, offroad_threshold: float, spec: EgoSpec = NAVSIM_EGO) -> FailureFrames:
    """The first future frame of each failure type shown by ``clip``'s ego channel and poses."""
    h = clip.history
    semantics, ego = clip.semantics[h:], clip.ego[h:]
    occupied = np.nonzero(ego.any(axis=(0, 3)))
    if occupied[0].size:
        # Only the columns the ego touches can overlap; cropping to them changes no count.
        x0, x1 = occupied[0].min(), occupied[0].max() + 1
        y0, y1 = occupied[1].min(), occupied[1].max() + 1
        sem_crop, ego_crop = semantics[:, x0:x1, y0:y1], ego[:, x0:x1, y0:y1]
        dynamic = ego_overlap(sem_crop, ego_crop, DYNAMIC) > 0
        static = ego_overlap(sem_crop, ego_crop, STATIC_OBSTACLE) > 0
    else:
        dynamic = static = np.zeros(semantics.shape[0], dtype=bool)
    offroad = offroad_fraction(semantics, clip.grid, clip.ego_poses[h:], spec) >= offroad_threshold
    return FailureFrames(dynamic=_first(dynamic, h), static=_first(static, h), offroad=_first(offroad, h))


def judge(mode: str, frames: FailureFrames, allow_offroad_before_collision: bool = True) -> str | None:
    """``None`` if ``frames`` show the planned failure ``mode`` first, else the rejection reason.

    ``not_reached``: the planned failure never happens. ``wrong_failure_first``: for an
    off-road plan, a collision at or before the off-road onset; for a collision plan, a
    collision of the other kind at or before the planned one, or (when
    ``allow_offroad_before_collision`` is false) an off-road onset strictly before it.
    """
    frame = frames.of(mode)
    if frame is None:
        return "not_reached"
    if mode == "offroad":
        collisions = [f for f in (frames.dynamic, frames.static) if f is not None]
        return "wrong_failure_first" if collisions and min(collisions) <= frame else None
    other = frames.static if mode == "dynamic" else frames.dynamic
    if other is not None and other <= frame:
        return "wrong_failure_first"
    if not allow_offroad_before_collision and frames.offroad is not None and frames.offroad < frame:
        return "wrong_failure_first"
    return None
