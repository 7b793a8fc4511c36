"""Per-frame ego-centred volumes: frame k of a clip seen from the ego at its pose k, and back.

A clip is stored in its *anchor frame*, the ego frame at t (the last history frame). In the
*ego-centred* convention (Occ3D, OccWorld, I²-World, the paper's synthesis equation) frame k is
expressed in the ego frame at its own pose ``P_k = (x_k, y_k, yaw_k)``, the rear-axle pose of
frame k in the anchor frame (metres, radians; logged poses for the history, the commanded
trajectory for the future). A point ``v'`` of ego frame k lies at ``T_k v'`` in the anchor frame,
``T_k = pose_to_matrix(*P_k)``, so the ego-centred volume is the paper's warp
``O'_k(v') = O_k(T_k v')`` (:func:`~adr1.occupancy.warp.warp_volume`, nearest label) and
``T_k^{-1}`` brings it back. A voxel whose source point lies off the grid gets ``fill`` and is
not *covered*; callers AND coverage into their ``valid`` masks. Frame t has pose ``(0, 0, 0)``,
so there both conventions agree voxel for voxel.

The ego channel of a logged frame is not warped but re-stamped: in its own ego frame the ego
always stands at the origin, so :func:`ego_at_origin` stamps the footprint at pose
``(0, 0, 0)`` with the body's z levels taken from the stored channel (ramps included). A warped
copy of a rotated footprint would be a jagged box no ego-frame stamp matches.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from adr1.occupancy.ego import FLAT_GROUND_TOP_Z, NAVSIM_EGO, EgoSpec, ego_body_levels, ego_footprints
from adr1.occupancy.grid import GridSpec
from adr1.occupancy.warp import invert_transform, pose_to_matrix, relative_pose, warp_sequence

Frame = Literal["ego", "anchor"]
FRAMES: tuple[str, ...] = ("ego", "anchor")
ORIGIN = np.zeros(3)
"""The ego's pose in its own ego frame."""


def check_frame(frame: object, where: str = "frame") -> str:
    """``frame`` if it is ``"ego"`` or ``"anchor"``, else a ``ValueError`` naming ``where``."""
    if frame not in FRAMES:
        raise ValueError(f"{where}: unknown frame {frame!r}; choose one of {list(FRAMES)}")
    return str(frame)


def _poses(poses: np.ndarray, count: int, where: str) -> np.ndarray:
    p = np.asarray(poses, dtype=np.float64)
    if p.shape != (count, 3) or not np.isfinite(p).all():
        raise ValueError(f"{where}: poses must be finite float[{count}, 3] (x, y, yaw), got shape {p.shape}")
    return p


def ego_frame_transforms(poses: np.ndarray) -> np.ndarray:
    """float64[T, 4, 4]: ``T_k``, mapping points of ego frame k into the anchor frame, for poses float[T, 3]."""
    p = np.asarray(poses, dtype=np.float64)
    return pose_to_matrix(p[:, 0], p[:, 1], p[:, 2])


def to_ego_frames(volumes: np.ndarray, grid: GridSpec, poses: np.ndarray, fill: int | bool) -> tuple[np.ndarray, np.ndarray]:
    """Anchor-frame volumes [T, X, Y, Z] resampled frame by frame into the ego frame at ``poses[k]``.

    Returns ``(volumes [T, X, Y, Z], covered bool[T, X, Y, Z])``; uncovered voxels hold ``fill``.
    """
    grid.check_array(volumes, "to_ego_frames volumes", leading=1)
    p = _poses(poses, volumes.shape[0], "to_ego_frames")
    return warp_sequence(volumes, grid, ego_frame_transforms(p), fill)


def to_anchor_frame(volumes: np.ndarray, grid: GridSpec, poses: np.ndarray, fill: int | bool) -> tuple[np.ndarray, np.ndarray]:
    """The inverse of :func:`to_ego_frames`: ego-centred volumes [T, X, Y, Z] brought back into the anchor frame."""
    grid.check_array(volumes, "to_anchor_frame volumes", leading=1)
    p = _poses(poses, volumes.shape[0], "to_anchor_frame")
    return warp_sequence(volumes, grid, invert_transform(ego_frame_transforms(p)), fill)


def ego_at_origin(grid: GridSpec, ego: np.ndarray, spec: EgoSpec = NAVSIM_EGO) -> np.ndarray:
    """bool[T, X, Y, Z]: the ego body of each frame of ``ego`` re-stamped at the origin pose ``(0, 0, 0)``.

    Frame k keeps the z levels its stored body ``ego[k]`` fills (the stamp of
    :func:`~adr1.occupancy.ego.stamp_ego` fills the same levels in every footprint column); a
    frame with no ego voxel (its pose off the grid) stands on flat ground
    (``FLAT_GROUND_TOP_Z``).
    """
    grid.check_array(ego, "ego_at_origin ego", leading=1)
    levels = np.any(ego, axis=(1, 2))
    empty = ~levels.any(axis=1)
    if empty.any():
        levels[empty] = ego_body_levels(grid, np.array([FLAT_GROUND_TOP_Z]), spec)[0]
    ix, iy = ego_footprints(grid, ORIGIN, spec).columns(0)
    out = np.zeros(ego.shape, dtype=bool)
    out[:, ix, iy, :] = levels[:, None, :]
    return out


def restamp_at_poses(
    ego_centred: np.ndarray, anchor: np.ndarray, grid: GridSpec, poses: np.ndarray, spec: EgoSpec = NAVSIM_EGO
) -> np.ndarray:
    """``anchor`` (the ego channel ``ego_centred`` bool[..., X, Y, Z] warped into the anchor frame) with its origin stamps re-stamped.

    ``poses`` float[..., 3] are the frames' poses (anchor frame). A frame of ``ego_centred`` that is
    exactly a stamp at the origin (the footprint columns of ``spec`` at pose ``(0, 0, 0)``, every
    one holding the same z levels, and nothing else: what :func:`ego_at_origin` and the reference
    world models write) becomes the stamp at its pose with those levels, as a logged frame's ego
    channel is re-stamped rather than warped (module docstring); every other frame keeps its warp.
    """
    lead = ego_centred.shape[:-3]
    grid.check_array(ego_centred, "restamp_at_poses ego_centred", leading=len(lead))
    if anchor.shape != ego_centred.shape:
        raise ValueError(f"restamp_at_poses: anchor has shape {list(anchor.shape)}, expected {list(ego_centred.shape)}")
    count = int(np.prod(lead))
    ego = ego_centred.reshape(count, *grid.shape)
    p = _poses(np.reshape(poses, (-1, 3)), count, "restamp_at_poses")
    levels = np.any(ego, axis=(1, 2))
    ix, iy = ego_footprints(grid, ORIGIN, spec).columns(0)
    filled = np.count_nonzero(ego.reshape(count, -1), axis=1)
    stamped = (filled > 0) & (filled == ix.size * levels.sum(axis=1)) & (ego[:, ix, iy, :] == levels[:, None, :]).all(axis=(1, 2))
    if not stamped.any():
        return anchor
    rows = np.nonzero(stamped)[0]
    out = anchor.reshape(count, *grid.shape).copy()
    out[rows] = False
    fp = ego_footprints(grid, p[rows], spec)
    out[rows[fp.box], fp.ix, fp.iy, :] = levels[rows[fp.box]]
    return out.reshape(anchor.shape)


def poses_in_ego_frame(poses: np.ndarray, frame_pose: np.ndarray) -> np.ndarray:
    """Anchor-frame poses float[..., 3] expressed in the ego frame at anchor-frame pose ``frame_pose`` float[3]."""
    return relative_pose(np.asarray(frame_pose, dtype=np.float64), np.asarray(poses, dtype=np.float64))


def rotate_to_ego_frame(vectors: np.ndarray, yaw: np.ndarray | float) -> np.ndarray:
    """Anchor-frame vectors float[..., 2] (say velocities, m/s) in axes rotated by ``yaw`` (rad): ``R(-yaw) v``."""
    v = np.asarray(vectors, dtype=np.float64)
    c, s = np.cos(yaw), np.sin(yaw)
    return np.stack([c * v[..., 0] + s * v[..., 1], -s * v[..., 0] + c * v[..., 1]], axis=-1)
