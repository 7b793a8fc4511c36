"""Time to collision in occupancy: NAVSIM's TTC sub-score read from (imagined) future frames.

NAVSIM flags a trajectory when, at any state where the ego moves, its box moved on at
constant speed along its heading for 0, 0.3, 0.6 or 0.9 s meets an object at that later
time. Here the states are the F poses (``frame_dt`` apart, anchor frame), the speed of
pose k is its displacement from pose k-1 (the origin for the first) over ``frame_dt``, and
"an object at that later time" is an obstacle voxel (the collision classes) at the ego's
body levels in frame ``k + round(τ / frame_dt)`` (the last frame where that lies beyond
the horizon): the world is only known at the frames.
"""

from __future__ import annotations

import numpy as np

from adr1.occupancy.ego import ego_footprints
from adr1.occupancy.grid import GridSpec
from adr1.reward.config import TTC_STOPPED_SPEED, RewardConfig
from adr1.reward.membership import in_classes
from adr1.reward.surface import level_span
from adr1.reward.task import pose_speeds


def projected_poses(trajectories: np.ndarray, frame_dt: float, lookahead_s: tuple[float, ...]) -> np.ndarray:
    """float64[G, F, L, 3]: each pose float[G, F, 3] moved on along its heading at its speed for each of the L lookahead times."""
    speed = pose_speeds(trajectories, frame_dt)[..., None] * np.asarray(lookahead_s)  # [G, F, L] m
    poses = np.repeat(trajectories[:, :, None, :], len(lookahead_s), axis=2)
    poses[..., 0] += speed * np.cos(trajectories[..., 2])[..., None]
    poses[..., 1] += speed * np.sin(trajectories[..., 2])[..., None]
    return poses


def lookahead_frames(frames: int, frame_dt: float, lookahead_s: tuple[float, ...]) -> np.ndarray:
    """int64[F, L]: the frame whose world projection ``l`` of pose ``k`` is tested against (clipped to the last frame)."""
    ahead = np.rint(np.asarray(lookahead_s) / frame_dt).astype(np.int64)
    return np.minimum(np.arange(frames)[:, None] + ahead[None], frames - 1)


def ttc_terms(semantics: np.ndarray, trajectories: np.ndarray, grid: GridSpec, body: np.ndarray, config: RewardConfig) -> np.ndarray:
    """float64[G, F]: 1 where pose k's projected box meets an obstacle voxel of its lookahead frame (module docstring), else 0.

    ``semantics`` int[G, F, X, Y, Z] and ``trajectories`` float64[G, F, 3] as in
    :func:`~adr1.reward.compute_rewards`; ``body`` bool[G*F, Z] the ego body levels at each pose
    (the projection keeps the levels of the pose it starts from). An ego at or below
    NAVSIM's 5e-3 m/s is never flagged.
    """
    g, f = trajectories.shape[:2]
    looks = config.ttc_lookahead_s
    n = len(looks)
    fp = ego_footprints(grid, projected_poses(trajectories, config.frame_dt, looks).reshape(-1, 3), config.footprint(grid))
    frame = lookahead_frames(f, config.frame_dt, looks)  # [F, L]
    rollout, rest = np.divmod(fp.box, f * n)
    k, look = np.divmod(rest, n)
    columns = semantics[rollout, frame[k, look], fp.ix, fp.iy]  # [M, Z]
    pose = rollout * f + k
    lo, hi = level_span(body)
    hit = (in_classes(columns[:, lo:hi], config.collision_classes) & body[pose, lo:hi]).any(axis=1)
    flagged = fp.per_box(hit).reshape(g, f, n).max(axis=2) > 0
    moving = pose_speeds(trajectories, config.frame_dt) > TTC_STOPPED_SPEED
    return (flagged & moving).astype(np.float64)
