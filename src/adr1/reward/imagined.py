"""The ego a world model imagined, as the collision and off-road terms read it.

A world model answers with an ego channel bool[G, F, X, Y, Z] beside its world
(:class:`~adr1.world_model.protocol.Imagination`, brought into the anchor frame). Given it, the
collision term's ego E is the imagined ego's voxels (VC-IoU ``|C_j ∩ E| / |C_j ∪ E|`` with the
imagined voxels, the paper's reading) and the off-road term reads the columns under it (every
BEV column holding an imagined ego voxel), frame by frame:

- an imagined ego that is exactly the commanded stamp (the footprint columns of
  ``RewardConfig.ego`` at the commanded pose times the body levels, as
  :func:`~adr1.occupancy.ego.stamp_ego` fills them: what copy-last, warp-last, constant velocity
  and the oracle answer with) is read as the commanded box, contact margin included, so a model
  that stamps the commanded ego scores the same whichever ego is read;
- an empty one (the model imagined no ego in that frame) falls back to the commanded box, and
  the frame is counted in ``RewardBreakdown.ego_fallback``;
- frames past the imagined ones (the critic's extrapolated 3.5 s and 4 s,
  :func:`~adr1.world_model.horizon.extend_horizon`, which has no ego to extend) read the
  commanded box and are not counted as fallbacks.

The contact margin grows the commanded box only: an imagined ego is the voxels the model put it in.
"""

from __future__ import annotations

import numpy as np

from adr1.occupancy.ego import ego_footprints
from adr1.occupancy.grid import GridSpec
from adr1.reward.collision import collision_penalty, touching_components
from adr1.reward.config import RewardConfig
from adr1.reward.membership import in_classes
from adr1.reward.surface import column_surfaces

EGO_SOURCES: tuple[str, ...] = ("imagined", "commanded")
"""Which ego a caller hands the reward: the one the world model imagined (``ego=``), or none (the commanded box everywhere)."""


def check_ego(where: str, ego: np.ndarray, semantics: np.ndarray) -> np.ndarray:
    """``ego`` bool[G, F', X, Y, Z] with ``F' <= F`` of ``semantics`` [G, F, X, Y, Z], or a ``ValueError`` naming it."""
    if not isinstance(ego, np.ndarray) or ego.dtype != np.bool_ or ego.ndim != 5:
        got = f"{ego.dtype}{list(ego.shape)}" if isinstance(ego, np.ndarray) else type(ego).__name__
        raise ValueError(f"{where}: ego must be the imagined ego channel bool[G, F, X, Y, Z] (or None), got {got}")
    s = semantics.shape
    if ego.shape[0] != s[0] or ego.shape[2:] != s[2:] or ego.shape[1] > s[1]:
        raise ValueError(
            f"{where}: ego has shape {list(ego.shape)} but future_semantics has {list(s)}; the imagined ego needs the same"
            f" rollouts and grid and at most its {s[1]} frames"
        )
    return ego


def ego_readings(
    ego: np.ndarray, trajectories: np.ndarray, body: np.ndarray, grid: GridSpec, config: RewardConfig
) -> tuple[np.ndarray, np.ndarray]:
    """``(imagined, fallback)`` bool[G * F] per pose (rollout-major): read the imagined ego, or fell back to the commanded box.

    ``ego`` bool[G, F', X, Y, Z] (anchor frame), ``trajectories`` float64[G, F, 3], ``body``
    bool[G * F, Z] the body levels at each pose. Neither flag: the commanded box is read (the
    imagined ego is exactly the commanded stamp, or the frame lies past the imagined ones).
    """
    G, F = trajectories.shape[:2]
    frames = ego.shape[1]
    # count_nonzero frame by frame is ~20x faster than with axis=1 on bool volumes
    count = np.array([np.count_nonzero(volume) for volume in ego.reshape(G * frames, -1)], dtype=np.int64)
    stamp = ego_footprints(grid, trajectories[:, :frames].reshape(-1, 3), config.ego)
    levels = body.reshape(G, F, -1)[:, :frames].reshape(G * frames, -1)
    on_stamp = stamp.per_box((stamp.gather(ego) & levels[stamp.box]).sum(axis=1))
    size = stamp.counts * levels.sum(axis=1)
    commanded = (count == size) & (on_stamp == size)
    pad = ((0, 0), (0, F - frames))
    imagined = np.pad((~commanded & (count > 0)).reshape(G, frames), pad)
    fallback = np.pad((~commanded & (count == 0)).reshape(G, frames), pad)
    return imagined.reshape(-1), fallback.reshape(-1)


def imagined_terms(
    semantics: np.ndarray, ego: np.ndarray, poses: np.ndarray, frames: int, config: RewardConfig, margin: tuple[int, int]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(collision, hits, offroad)`` float64 / int64 / float64[n]: the two terms at the ``poses`` int[n] that read the imagined ego.

    ``semantics`` int[G, F, X, Y, Z] and ``ego`` bool[G, F', X, Y, Z]; pose ``p`` is rollout
    ``p // frames``, frame ``p % frames`` (each with at least one imagined ego voxel).
    ``collision``: ``Σ_j c_base 1(VC-IoU_j > 0) + c_iou VC-IoU_j`` over the obstacle components
    touching the imagined voxels; ``hits``: how many; ``offroad``: the share of the imagined ego's
    columns whose surface class is in ``config.non_drivable``. ``margin`` as in
    :func:`~adr1.reward.collision.touching_components`.
    """
    collision, offroad = np.zeros(poses.size), np.zeros(poses.size)
    hits = np.zeros(poses.size, dtype=np.int64)
    obstacles = config.collision_classes
    _, Y, Z = semantics.shape[2:]
    for n, p in enumerate(poses):
        world = semantics[p // frames, p % frames]
        # flatnonzero and divmod: ~10x faster than a 3-D nonzero or an any() over z on a full frame
        voxel = np.flatnonzero(ego[p // frames, p % frames])
        column, iz = np.divmod(voxel, Z)
        ix, iy = np.divmod(column, Y)
        if in_classes(world[ix, iy, iz], obstacles).any():
            inter, sizes = touching_components(obstacles, world, ix, iy, iz, margin)
            collision[n] = collision_penalty(inter, sizes, ix.size, config.c_base, config.c_iou)
            hits[n] = inter.size
        first = np.r_[True, column[1:] != column[:-1]]  # C order: a column's voxels are consecutive
        offroad[n] = float(in_classes(column_surfaces(world[ix[first], iy[first]])[1], config.non_drivable).mean())
    return collision, hits, offroad
