"""DiffusionDrive's anchors: k-means cluster centres of the train split's expert trajectories.

Clustering runs on the metric positions (the 8 ``(x, y)`` of a trajectory flattened to 16
values, as DiffusionDrive clusters NAVSIM's); an anchor's yaw is the mean yaw of its
cluster's members. scikit-learn's ``KMeans`` with a fixed ``random_state`` makes the anchors a
function of the data and the seed.
"""

from __future__ import annotations

import numpy as np
import torch
from sklearn.cluster import KMeans

from adr1.data.clip import PLAN_POSES


def distinct_trajectories(trajectories: np.ndarray) -> int:
    """How many different position sequences (to 1 mm) ``trajectories`` float[N, 8, 3] holds."""
    xy = np.round(np.asarray(trajectories, dtype=np.float64)[..., :2].reshape(len(trajectories), -1), 3)
    return int(np.unique(xy, axis=0).shape[0]) if len(xy) else 0


def fit_anchors(trajectories: np.ndarray, k: int, seed: int) -> np.ndarray:
    """float32[k, 8, 3]: k-means anchors of expert trajectories float[N, 8, 3] (anchor frame, m, rad)."""
    traj = np.asarray(trajectories, dtype=np.float64)
    if traj.ndim != 3 or traj.shape[1:] != (PLAN_POSES, 3):
        raise ValueError(f"fit_anchors: trajectories must be float[N, {PLAN_POSES}, 3], got shape {traj.shape}")
    if not np.isfinite(traj).all():
        raise ValueError("fit_anchors: trajectories hold NaN or infinity")
    if k < 1 or distinct_trajectories(traj) < k:
        raise ValueError(f"fit_anchors: {k} anchors need at least {k} distinct trajectories, got {distinct_trajectories(traj)}")
    kmeans = KMeans(n_clusters=k, n_init=10, random_state=seed).fit(traj[..., :2].reshape(len(traj), -1))
    anchors = np.empty((k, PLAN_POSES, 3))
    anchors[..., :2] = kmeans.cluster_centers_.reshape(k, PLAN_POSES, 2)
    for c in range(k):
        anchors[c, :, 2] = traj[kmeans.labels_ == c, :, 2].mean(0)
    return anchors.astype(np.float32)


def nearest_anchor(trajectories: torch.Tensor, anchors: torch.Tensor) -> torch.Tensor:
    """int64[B]: per trajectory float[B, 8, 3], the anchor float[K, 8, 3] of least mean position distance (m)."""
    distance = (trajectories[:, None, :, :2] - anchors[None, :, :, :2]).norm(dim=-1).mean(-1)
    return distance.argmin(1)
