"""Checking the arguments of a reward call, with errors that name the argument at fault."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from adr1.occupancy.classes import NUM_CLASSES, check_class_ids
from adr1.occupancy.ego import FLAT_GROUND_TOP_Z
from adr1.occupancy.grid import GridSpec


@dataclass(frozen=True)
class RewardInputs:
    """Checked arguments: ``semantics`` int[G, F, X, Y, Z], ``trajectories`` float64[G, F, 3],
    ``route`` float64[N, 2], ``speed_limit`` m/s, ``base_z`` float64[G, F] (m), ``comfort`` float64[G] in [0, 1]."""

    semantics: np.ndarray
    trajectories: np.ndarray
    route: np.ndarray
    speed_limit: float
    base_z: np.ndarray
    comfort: np.ndarray

    @property
    def rollouts(self) -> int:
        """G."""
        return int(self.trajectories.shape[0])

    @property
    def frames(self) -> int:
        """F."""
        return int(self.trajectories.shape[1])


def _check_ids(semantics: np.ndarray, where: str) -> None:
    # One pass instead of check_class_ids' two (max and min) over what may be hundreds of MB.
    if semantics.dtype.kind == "u" and semantics.size and int(semantics.max()) < NUM_CLASSES:
        return
    check_class_ids(semantics, where)


def check_inputs(
    where: str,
    future_semantics: np.ndarray,
    trajectories: np.ndarray,
    grid: GridSpec,
    route: np.ndarray,
    speed_limit: float,
    ego_base_z: float | np.ndarray | None,
    comfort: np.ndarray | None = None,
    check_ids: bool = True,
) -> RewardInputs:
    """Validate the arguments of :func:`adr1.reward.compute_rewards`; ``where`` prefixes every message.

    ``check_ids=False`` skips the scan of every voxel for class ids outside 0..17.
    """
    if not isinstance(future_semantics, np.ndarray) or future_semantics.ndim != 5:
        shape = getattr(future_semantics, "shape", type(future_semantics).__name__)
        raise ValueError(f"{where}: future_semantics must be an integer array [G, F, X, Y, Z], got {shape}")
    if future_semantics.dtype.kind not in "ui":
        raise ValueError(f"{where}: future_semantics must hold integer class ids (uint8), got dtype {future_semantics.dtype}")
    grid.check_array(future_semantics, f"{where}: future_semantics", leading=2)
    traj = np.asarray(trajectories)
    if traj.ndim != 3 or traj.shape[2] != 3 or traj.dtype.kind not in "fiu":
        raise ValueError(f"{where}: trajectories must be float[G, F, 3] (x, y, yaw), got {traj.dtype}{list(traj.shape)}")
    traj = traj.astype(np.float64, copy=False)
    if traj.shape[:2] != future_semantics.shape[:2]:
        raise ValueError(
            f"{where}: future_semantics has [G, F] = {list(future_semantics.shape[:2])} but trajectories has"
            f" {list(traj.shape[:2])}; each rollout needs one pose per future frame"
        )
    if traj.shape[0] == 0 or traj.shape[1] == 0:
        raise ValueError(f"{where}: need at least one rollout and one future frame, got [G, F] = {list(traj.shape[:2])}")
    finite = np.isfinite(traj).all(axis=2)
    if not finite.all():
        g, k = (int(v) for v in np.argwhere(~finite)[0])
        raise ValueError(
            f"{where}: trajectories contain NaN or infinite values ({int((~finite).sum())} poses, first at rollout {g}, frame {k})"
        )
    rt = np.asarray(route)
    if rt.ndim != 2 or rt.shape[1] != 2 or rt.shape[0] < 2 or rt.dtype.kind not in "fiu":
        raise ValueError(f"{where}: route must be a polyline float[N, 2] with N >= 2, got {rt.dtype}{list(rt.shape)}")
    rt = rt.astype(np.float64, copy=False)
    if not np.isfinite(rt).all():
        raise ValueError(f"{where}: route contains NaN or infinite values")
    if np.all(rt == rt[0]):
        raise ValueError(f"{where}: route has zero length (all {rt.shape[0]} points coincide)")
    try:
        limit = float(speed_limit)
    except (TypeError, ValueError):
        raise ValueError(f"{where}: speed_limit must be a number (m/s), got {speed_limit!r}") from None
    if not (math.isfinite(limit) and limit > 0):
        raise ValueError(f"{where}: speed_limit must be a positive speed in m/s, got {speed_limit!r}")
    base = np.asarray(FLAT_GROUND_TOP_Z if ego_base_z is None else ego_base_z, dtype=np.float64)
    try:
        base = np.broadcast_to(base, traj.shape[:2])
    except ValueError:
        raise ValueError(
            f"{where}: ego_base_z must be a height (m) or an array broadcastable to [G, F] ="
            f" {list(traj.shape[:2])}, got shape {list(base.shape)}"
        ) from None
    if not np.isfinite(base).all():
        raise ValueError(f"{where}: ego_base_z contains NaN or infinite values")
    penalty = np.zeros(traj.shape[0]) if comfort is None else np.asarray(comfort, dtype=np.float64)
    if penalty.shape != (traj.shape[0],) or not (np.isfinite(penalty).all() and (penalty >= 0).all() and (penalty <= 1).all()):
        raise ValueError(
            f"{where}: comfort must be float[G] = [{traj.shape[0]}] penalties in [0, 1], got {penalty.dtype}{list(penalty.shape)}"
        )
    if check_ids:
        _check_ids(future_semantics, f"{where}: future_semantics")
    return RewardInputs(semantics=future_semantics, trajectories=traj, route=rt, speed_limit=limit, base_z=base, comfort=penalty)
