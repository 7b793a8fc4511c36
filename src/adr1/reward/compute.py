"""The batched 4D reward: :func:`compute_rewards` for G rollouts of F imagined future frames.

It reads only the voxels near the ego: the footprint columns of all G x F poses, gathered
at once, give off-road, stability, clearance and the ego/obstacle contact test; only
frames where the ego box holds an obstacle voxel are labelled, in a crop that grows until
every component touching the ego is whole. Given the ego a world model imagined, the collision
and off-road terms read it where it exists (:mod:`adr1.reward.imagined`). The result equals
:func:`adr1.reward.reference.reference_rewards`, which labels every full frame.
"""

from __future__ import annotations

import math

import numpy as np

from adr1.occupancy.ego import ego_footprints
from adr1.occupancy.grid import GridSpec
from adr1.reward.breakdown import RewardBreakdown
from adr1.reward.collision import CROP_MARGIN_M, box_voxels, collision_penalty, touching_components
from adr1.reward.config import RewardConfig
from adr1.reward.imagined import check_ego, ego_readings, imagined_terms
from adr1.reward.inputs import check_inputs
from adr1.reward.levels import ego_levels
from adr1.reward.membership import in_classes
from adr1.reward.surface import clearance_terms, column_surfaces, level_span, offroad_terms, stability_terms
from adr1.reward.task import progress_reward, velocity_reward
from adr1.reward.ttc import ttc_terms


def compute_rewards(
    future_semantics: np.ndarray,
    trajectories: np.ndarray,
    grid: GridSpec,
    route: np.ndarray,
    speed_limit: float,
    config: RewardConfig = RewardConfig(),
    ego_base_z: float | np.ndarray | None = None,
    comfort: np.ndarray | None = None,
    *,
    ego: np.ndarray | None = None,
    check_ids: bool = True,
    crop_margin_m: float = CROP_MARGIN_M,
) -> RewardBreakdown:
    """The 4D reward of G rollouts in one call.

    ``future_semantics`` uint8[G, F, X, Y, Z]: the (imagined or true) world of the F future
    frames of each rollout in the anchor frame, ego not included. ``trajectories``
    float[G, F, 3]: the commanded rear-axle poses (x, y, yaw; m, rad) at those frames,
    ``config.frame_dt`` apart, the first one after the ego's pose (0, 0, 0) at t.
    ``route`` float[N, 2]: the centreline (m, anchor frame) to progress along;
    ``speed_limit`` m/s. ``ego_base_z``: height (m) the ego stands on, a number or an array
    broadcastable to [G, F]; default flat ground, ``FLAT_GROUND_TOP_Z`` (-0.6 m).
    ``comfort`` float[G] in [0, 1]: the comfort penalty of each rollout's plan, 1 when it fails
    one of NAVSIM's comfort checks (the critic measures it on the tracked plan,
    :mod:`adr1.rl.critics`); a property of the whole plan, not of the frames, so it is given,
    not computed here. ``None``: not measured, 0 (the RFB scores safety only).
    ``ego`` bool[G, F', X, Y, Z] (F' <= F, anchor frame, frames 1..F' of the semantics): the ego
    the world model imagined. Given it, the collision and off-road terms of a frame read the
    imagined ego's voxels and columns (an exact commanded stamp is read as the commanded box; an
    empty one falls back to it and is flagged in ``ego_fallback``; frames past F' read the
    commanded box: :mod:`adr1.reward.imagined`). ``None``: the commanded box everywhere.
    Clearance, stability, TTC, progress and velocity always read the commanded box and poses.
    ``check_ids=False`` skips scanning every voxel for class ids above 17 (an argmax over
    18 classes cannot produce one). ``crop_margin_m`` only tunes speed: the first
    labelling crop's margin around the footprint; the result does not depend on it.
    """
    inp = check_inputs("compute_rewards", future_semantics, trajectories, grid, route, speed_limit, ego_base_z, comfort, check_ids)
    if not (math.isfinite(crop_margin_m) and crop_margin_m >= 0):
        raise ValueError(f"compute_rewards: crop_margin_m must be a non-negative number of metres, got {crop_margin_m}")
    G, F = inp.rollouts, inp.frames
    poses = inp.trajectories.reshape(G * F, 3)
    spec = config.footprint(grid)
    fp = ego_footprints(grid, poses, spec)
    columns = fp.gather(inp.semantics)
    body, bubble = ego_levels(grid, inp.base_z, spec, config.clearance_margin)

    obstacles = config.collision_classes
    lo, hi = level_span(body)
    contact = fp.per_box((in_classes(columns[:, lo:hi], obstacles) & body[fp.box, lo:hi]).any(axis=1)) > 0
    imagined = fallback = np.zeros(G * F, dtype=bool)
    if ego is not None:
        ego = check_ego("compute_rewards", ego, inp.semantics)
        imagined, fallback = ego_readings(ego, inp.trajectories, body, grid, config)
    collision = np.zeros(G * F)
    hits = np.zeros(G * F, dtype=np.int64)
    margin = (math.ceil(crop_margin_m / grid.voxel[0]) + 1, math.ceil(crop_margin_m / grid.voxel[1]) + 1)
    for p in np.nonzero(contact & ~imagined)[0]:
        ix, iy = fp.columns(int(p))
        k = np.nonzero(body[p])[0]
        inter, sizes = touching_components(obstacles, inp.semantics[p // F, p % F], *box_voxels(ix, iy, int(k[0]), int(k[-1]) + 1), margin)
        collision[p] = collision_penalty(inter, sizes, ix.size * k.size, config.c_base, config.c_iou)
        hits[p] = inter.size

    surface = column_surfaces(columns)
    offroad = offroad_terms(fp, surface, config.non_drivable)
    if ego is not None and imagined.any():
        read = np.nonzero(imagined)[0]
        collision[read], hits[read], offroad[read] = imagined_terms(inp.semantics, ego, read, F, config, margin)
    frames = {
        "collision_frames": collision.reshape(G, F),
        "offroad_frames": offroad.reshape(G, F),
        "clearance_frames": clearance_terms(fp, columns, bubble, config.clearance_classes).reshape(G, F),
        "stability_frames": stability_terms(fp, surface, grid, config.drivable).reshape(G, F),
        "ttc_frames": ttc_terms(inp.semantics, inp.trajectories, grid, body, config),
        "collision_hits": hits.reshape(G, F),
        "footprint_columns": fp.counts.reshape(G, F),
        "ego_fallback": fallback.reshape(G, F),
    }
    progress = progress_reward(inp.trajectories, inp.route, inp.speed_limit, config.horizon(F))
    velocity = velocity_reward(inp.trajectories, inp.speed_limit, config.frame_dt)
    return RewardBreakdown.assemble(frames, inp.comfort, progress, velocity, config)
