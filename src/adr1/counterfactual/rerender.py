"""Step 4 of Counterfactual Synthesis: the counterfactual clip in a non-reactive world.

The world is replayed as logged: semantics, instances, validity and agents of every frame
stay exactly as in the source clip (in its anchor frame), and so do the history frames of
the ego. Only the ego's future changes: its poses are the counterfactual trajectory, its
channel is re-stamped along them with :func:`adr1.occupancy.ego.stamp_ego`, and its speed
and acceleration are recomputed from the poses (:func:`adr1.counterfactual.kinematics.motion_profile`).

The body stands on the drivable surface under its footprint: at each future frame the
highest drivable-surface voxel among the footprint's columns sets the base height,
``-0.6 m + (level - flat level) * voxel height`` — the flat road top on flat ground, one
level up per voxel of ramp. Where no footprint column is drivable (the ego is wholly off
the road) the previous frame's base is kept, so the body meets a curb instead of climbing it.

The driving command is kept: it is the route's instruction (NAVSIM's command comes from the
mission, not from the driven path), and a counterfactual departs from that route.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from adr1.counterfactual.kinematics import EgoState, motion_profile
from adr1.data.clip import FRAME_DT, Clip
from adr1.occupancy.boxes import surface_level
from adr1.occupancy.classes import DRIVABLE, class_mask
from adr1.occupancy.contact import surface_class, surface_index
from adr1.occupancy.ego import FLAT_GROUND_TOP_Z, NAVSIM_EGO, EgoSpec, ego_footprints, stamp_ego
from adr1.occupancy.grid import GridSpec

_DRIVABLE_TABLE = class_mask(DRIVABLE)


def drivable_base_z(
    semantics: np.ndarray, grid: GridSpec, poses: np.ndarray, start: float = FLAT_GROUND_TOP_Z, spec: EgoSpec = NAVSIM_EGO
) -> np.ndarray:
    """Base heights float64[T] (m) of the ego body at poses float[T, 3] over semantics uint8[T, X, Y, Z].

    ``start`` is the base used until a frame has a drivable column under the footprint.
    """
    grid.check_array(semantics, "drivable_base_z semantics", leading=1)
    flat_level = int(surface_level(grid, FLAT_GROUND_TOP_Z))
    base = np.empty(len(poses))
    current = float(start)
    footprints = ego_footprints(grid, poses, spec)
    for t in range(len(poses)):
        ix, iy = footprints.columns(t)
        if ix.size:
            column = semantics[t, ix, iy, :]
            drivable = _DRIVABLE_TABLE[surface_class(column)]
            if drivable.any():
                level = int(surface_index(column)[drivable].max())
                current = FLAT_GROUND_TOP_Z + (level - flat_level) * grid.voxel[2]
        base[t] = current
    return base


def counterfactual_clip(source: Clip, state: EgoState, future_poses: np.ndarray, clip_id: str, spec: EgoSpec = NAVSIM_EGO) -> Clip:
    """``source`` with its future ego replaced by ``future_poses`` float[F, 3] (no failure label yet).

    ``state`` is the source's ego at the current frame (its speed is ``v_0`` of the profile).
    The arrays of the world are shared with ``source``, not copied.
    """
    h = source.history
    future_poses = np.asarray(future_poses, dtype=np.float32)
    if future_poses.shape != (source.future, 3):
        raise ValueError(f"clip {source.id!r}: counterfactual poses must be float[{source.future}, 3], got {future_poses.shape}")
    poses = np.concatenate([source.ego_poses[:h], future_poses], axis=0)
    start = drivable_base_z(source.semantics[h - 1 : h], source.grid, source.ego_poses[h - 1 : h], spec=spec)[0]
    base = drivable_base_z(source.semantics[h:], source.grid, future_poses, start=start, spec=spec)
    ego = source.ego.copy()
    ego[h:] = stamp_ego(source.grid, future_poses, spec, base_z=base)
    profile = motion_profile(state, future_poses, FRAME_DT)
    speed = np.concatenate([source.ego_speed[:h], profile.speed.astype(np.float32)])
    accel = np.concatenate([source.ego_accel[:h], profile.accel.astype(np.float32)])
    return dataclasses.replace(source, id=clip_id, ego=ego, ego_poses=poses, ego_speed=speed, ego_accel=accel, failure=None)
