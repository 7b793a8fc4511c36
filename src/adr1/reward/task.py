"""Task-oriented rewards: progress along the route and speed-limit tracking.

Positions are rear-axle points in the anchor frame (metres); the ego is at the origin at
time t, the first future pose is 0.5 s later (``frame_dt``).
"""

from __future__ import annotations

import numpy as np


def route_arclength(route: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Arc length (m) along polyline ``route`` float[N, 2] of the point nearest to each of ``points`` float[..., 2].

    Ties go to the earliest segment; zero-length segments are skipped.
    """
    route = np.asarray(route, dtype=np.float64)
    pts = np.asarray(points, dtype=np.float64)
    flat = pts.reshape(-1, 2)
    a, d = route[:-1], np.diff(route, axis=0)
    seg_len = np.hypot(d[:, 0], d[:, 1])
    keep = seg_len > 0
    a, d, seg_len = a[keep], d[keep], seg_len[keep]
    start = np.concatenate([[0.0], np.cumsum(seg_len)[:-1]])
    rel = flat[:, None, :] - a[None]
    t = np.clip((rel * d[None]).sum(axis=2) / seg_len**2, 0.0, 1.0)
    gap = rel - t[..., None] * d[None]
    best = np.argmin((gap**2).sum(axis=2), axis=1)
    rows = np.arange(flat.shape[0])
    return (start[best] + t[rows, best] * seg_len[best]).reshape(pts.shape[:-1])


def progress_reward(trajectories: np.ndarray, route: np.ndarray, speed_limit: float, horizon_s: float) -> np.ndarray:
    """float64[G] in [0, 1]: route arc length gained from the origin to the last pose, over ``speed_limit * horizon_s``."""
    s = route_arclength(route, np.concatenate([np.zeros((1, 2)), trajectories[:, -1, :2]]))
    return np.clip((s[1:] - s[0]) / (speed_limit * horizon_s), 0.0, 1.0)


def pose_speeds(trajectories: np.ndarray, frame_dt: float) -> np.ndarray:
    """float64[G, F] speeds (m/s) between consecutive poses, the first from the origin (the ego at t)."""
    xy = np.concatenate([np.zeros((trajectories.shape[0], 1, 2)), trajectories[:, :, :2]], axis=1)
    step = np.diff(xy, axis=1)
    return np.hypot(step[..., 0], step[..., 1]) / frame_dt


def velocity_reward(trajectories: np.ndarray, speed_limit: float, frame_dt: float) -> np.ndarray:
    """float64[G] in [0, 1]: mean over poses of ``max(0, 1 - |v - v_limit| / v_limit)``."""
    v = pose_speeds(trajectories, frame_dt)
    return np.maximum(0.0, 1.0 - np.abs(v - speed_limit) / speed_limit).mean(axis=1)
