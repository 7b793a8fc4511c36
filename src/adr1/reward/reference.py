"""A plain full-grid implementation of the 4D reward, to check :func:`compute_rewards` against.

One rollout and one frame at a time: the ego is stamped into the whole grid with
:func:`adr1.occupancy.stamp_ego`, every frame's obstacle voxels are labelled over the
whole grid, and the footprint columns come from :func:`adr1.occupancy.ego_columns`; an
imagined ego replaces the stamp in the collision and off-road terms where it is neither empty
nor the commanded stamp (:mod:`adr1.reward.imagined`). Slow and straightforward on purpose;
the tests and ``benchmarks/reward_speed.py`` use it as the baseline.
"""

from __future__ import annotations

import numpy as np

from adr1.occupancy.classes import class_mask
from adr1.occupancy.components import component_sizes, connected_components
from adr1.occupancy.contact import offroad_fraction, surface_class, surface_index
from adr1.occupancy.ego import ego_columns, stamp_ego
from adr1.occupancy.grid import GridSpec
from adr1.reward.breakdown import RewardBreakdown
from adr1.reward.collision import collision_penalty
from adr1.reward.config import TTC_STOPPED_SPEED, RewardConfig
from adr1.reward.imagined import check_ego
from adr1.reward.inputs import check_inputs
from adr1.reward.levels import ego_levels
from adr1.reward.task import pose_speeds, progress_reward, velocity_reward
from adr1.reward.ttc import lookahead_frames, projected_poses


def reference_rewards(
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
) -> RewardBreakdown:
    """The same reward as :func:`adr1.reward.compute_rewards` (same arguments), computed on full grids."""
    inp = check_inputs("reference_rewards", future_semantics, trajectories, grid, route, speed_limit, ego_base_z, comfort)
    imagined = np.zeros((inp.rollouts, 0, *grid.shape), dtype=bool) if ego is None else check_ego("reference_rewards", ego, inp.semantics)
    G, F = inp.rollouts, inp.frames
    spec = config.footprint(grid)
    obstacle_of = class_mask(config.collision_classes)
    drivable_of = class_mask(config.drivable)
    clear_of = class_mask(config.clearance_classes)
    _, bubble_levels = ego_levels(grid, inp.base_z, spec, config.clearance_margin)
    bubble_levels = bubble_levels.reshape(G, F, -1)
    out = {name: np.zeros((G, F)) for name in ("collision_frames", "offroad_frames", "clearance_frames", "stability_frames", "ttc_frames")}
    projected = projected_poses(inp.trajectories, config.frame_dt, config.ttc_lookahead_s)
    ahead = lookahead_frames(F, config.frame_dt, config.ttc_lookahead_s)
    moving = pose_speeds(inp.trajectories, config.frame_dt) > TTC_STOPPED_SPEED
    out["collision_hits"] = np.zeros((G, F), dtype=np.int64)
    out["footprint_columns"] = np.zeros((G, F), dtype=np.int64)
    out["ego_fallback"] = np.zeros((G, F), dtype=bool)
    for g in range(G):
        poses = inp.trajectories[g]
        box = stamp_ego(grid, poses, spec, inp.base_z[g])
        out["offroad_frames"][g] = offroad_fraction(inp.semantics[g], grid, poses, spec, config.non_drivable)
        for k in range(F):
            world = inp.semantics[g, k]
            body = box[k]
            if k < imagined.shape[1] and not np.array_equal(
                imagined[g, k], stamp_ego(grid, poses[k : k + 1], config.ego, inp.base_z[g, k : k + 1])[0]
            ):
                out["ego_fallback"][g, k] = not imagined[g, k].any()
                if imagined[g, k].any():
                    body = imagined[g, k]
                    under = body.any(axis=2)
                    out["offroad_frames"][g, k] = float(class_mask(config.non_drivable)[surface_class(world)[under]].mean())
            labels, count = connected_components(obstacle_of[world])
            inter = np.bincount(labels[body], minlength=count + 1)[1:]
            touching = inter > 0
            out["collision_frames"][g, k] = collision_penalty(
                inter[touching], component_sizes(labels, count)[touching], int(body.sum()), config.c_base, config.c_iou
            )
            out["collision_hits"][g, k] = int(touching.sum())

            ix, iy = ego_columns(grid, poses[k], spec)
            out["footprint_columns"][g, k] = ix.size
            bubble = np.zeros(grid.shape, dtype=bool)
            bubble[ix[:, None], iy[:, None], np.nonzero(bubble_levels[g, k])[0][None, :]] = True
            if bubble.any():
                out["clearance_frames"][g, k] = float(clear_of[world][bubble].mean())

            top = surface_index(world)[ix, iy]
            levels = top[drivable_of[surface_class(world)[ix, iy]] & (top >= 0)]
            out["stability_frames"][g, k] = float(np.var(levels) * grid.voxel[2] ** 2) if levels.size >= 2 else 0.0

            boxes = stamp_ego(grid, projected[g, k], spec, np.full(len(config.ttc_lookahead_s), inp.base_z[g, k]))
            met = any(bool((obstacle_of[inp.semantics[g, ahead[k, n]]] & box).any()) for n, box in enumerate(boxes))
            out["ttc_frames"][g, k] = float(met and moving[g, k])
    progress = progress_reward(inp.trajectories, inp.route, inp.speed_limit, config.horizon(F))
    velocity = velocity_reward(inp.trajectories, inp.speed_limit, config.frame_dt)
    return RewardBreakdown.assemble(out, inp.comfort, progress, velocity, config)
