"""Asking a world model in one frame convention and reading its answer in another.

A model imagines in its declared ``frame`` (:class:`~adr1.world_model.protocol.WorldModel`);
the benchmark scores in ``RFBConfig.frame`` and the reward works in the anchor frame. Future
frame k of an imagination for trajectory g is ego-centred at the commanded pose
``trajectories[g, k]`` (anchor frame), so converting is the rigid warp along those poses
(:mod:`adr1.occupancy.frames`): semantics nearest-label (fill free), ego channel warped as
imagined (fill False), class probabilities warped class by class (uncovered voxels: free with
probability 1). A conversion is not native imagination: voxels the warp does not cover hold
free, and the benchmark's ``valid`` mask (coverage of the truth) is what leaves them out.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from adr1.occupancy.classes import FREE
from adr1.occupancy.frames import check_frame, to_anchor_frame, to_ego_frames
from adr1.occupancy.grid import GridSpec
from adr1.world_model.protocol import History, Imagination, WorldModel, check_imagination, check_trajectories

Warp = Callable[[np.ndarray, GridSpec, np.ndarray, Any], tuple[np.ndarray, np.ndarray]]


def _probabilities(prob: np.ndarray, grid: GridSpec, poses: np.ndarray, warp: Warp) -> np.ndarray:
    """float[F, C, X, Y, Z] warped class by class; uncovered voxels become certainly free."""
    out = np.empty_like(prob)
    covered = None
    for c in range(prob.shape[1]):
        out[:, c], covered = warp(prob[:, c], grid, poses, prob.dtype.type(0))
    assert covered is not None  # prob has at least one class
    out[:, FREE][~covered] = 1
    return out


def imagination_in_frame(imagination: Imagination, grid: GridSpec, trajectories: np.ndarray, src: str, dst: str) -> Imagination:
    """``imagination`` (G futures for ``trajectories`` float[G, F, 3], convention ``src``) in convention ``dst``."""
    if check_frame(src, "imagination frame") == check_frame(dst, "target frame"):
        return imagination
    traj = check_trajectories(trajectories, imagination.horizon, "imagination_in_frame trajectories")
    warp: Warp = to_ego_frames if dst == "ego" else to_anchor_frame
    sem = np.stack([warp(imagination.semantics[g], grid, traj[g], FREE)[0] for g in range(traj.shape[0])])
    ego = np.stack([warp(imagination.ego[g], grid, traj[g], False)[0] for g in range(traj.shape[0])])
    prob = None
    if imagination.probabilities is not None:
        prob = np.stack([_probabilities(imagination.probabilities[g], grid, traj[g], warp) for g in range(traj.shape[0])])
    return Imagination(sem, ego, prob)


def imagine_in_frame(model: WorldModel, history: History, trajectories: np.ndarray, frame: str, where: str | None = None) -> Imagination:
    """``model``'s imagination for ``trajectories`` float[G, F, 3], read in convention ``frame``.

    The model gets ``history`` in its own ``frame`` (converted if need be); its answer is
    checked (:func:`~adr1.world_model.protocol.check_imagination`) and converted into ``frame``.
    """
    where = where or f"world model {model.name!r} on clip {history.clip_id!r}"
    if not hasattr(model, "frame"):
        raise ValueError(f"{where}: the model declares no frame; give it frame = 'ego' or 'anchor' (the frame it imagines in)")
    own = check_frame(model.frame, f"{where}: the model's declared frame")
    imagination = model.imagine(history.in_frame(own), trajectories)
    check_imagination(imagination, history.grid, np.asarray(trajectories), where)
    return imagination_in_frame(imagination, history.grid, trajectories, own, frame)
