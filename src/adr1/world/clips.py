"""Cutting a simulated log into Clips and Scenarios in their anchor frames.

Keyframes are every 0.5 s (every 5th 10 Hz step). A window anchored at keyframe ``a``
holds keyframes ``a-H+1 .. a+F`` and its scenario the 10 Hz truth from ``a`` for 4 s, so
anchors run from ``H-1`` to the last keyframe minus 8.
"""

from __future__ import annotations

import numpy as np
import shapely
from shapely import affinity

from adr1.data.clip import FUTURE, HISTORY, PLAN_POSES, AgentTable, Clip, Scenario, driving_command
from adr1.occupancy.classes import DYNAMIC
from adr1.occupancy.ego import stamp_ego
from adr1.occupancy.grid import GridSpec
from adr1.world.render import render_agents, render_static, world_to_anchor
from adr1.world.roads import band
from adr1.world.simulate import Log

KEYFRAME_STEPS = 5
"""10 Hz steps per keyframe (0.5 s)."""
SCENARIO_STEPS = 40
"""10 Hz steps of scenario truth after the anchor (4 s)."""
MAP_MARGIN = 20.0
"""Metres beyond the grid kept of the map, routes and agents."""


def anchors_for(n_states: int, stride: int) -> list[int]:
    """Keyframe indices usable as anchors in a log of ``n_states`` 10 Hz states, every ``stride`` keyframes."""
    last = (n_states - 1) // KEYFRAME_STEPS
    return list(range(HISTORY - 1, last - PLAN_POSES + 1, stride))


def anchor_keyframes(log: Log, stride: int) -> list[int]:
    """Keyframe indices of ``log`` usable as anchors, every ``stride`` keyframes."""
    return anchors_for(log.times.size, stride)


def clip_id(log_name: str, anchor: int) -> str:
    """The stored id of the window anchored at keyframe ``anchor`` of a log."""
    return f"{log_name}-k{anchor:03d}"


def expert_trajectory(log: Log, anchor_kf: int) -> np.ndarray:
    """float[8, 3]: the expert's rear-axle poses ``(x, y, yaw)`` at t + 0.5 .. t + 4 s in the anchor frame of keyframe ``anchor_kf``."""
    n_a = anchor_kf * KEYFRAME_STEPS
    anchor = log.ego_poses[n_a]
    future_steps = n_a + np.arange(1, PLAN_POSES + 1) * KEYFRAME_STEPS
    return np.concatenate(
        [world_to_anchor(anchor, log.ego_poses[future_steps, :2]), _wrap(log.ego_poses[future_steps, 2:3] - anchor[2])], axis=1
    )


def _to_anchor_table(log: Log, steps: np.ndarray, frame_of: np.ndarray, anchor: np.ndarray, reach: np.ndarray) -> AgentTable:
    rows = []
    for step, frame in zip(steps, frame_of):
        st = log.actor_states[step]
        ok = np.isfinite(st[:, 0])
        if not ok.any():
            continue
        xy = world_to_anchor(anchor, st[ok, 0:2])
        keep = (np.abs(xy[:, 0]) < reach[0]) & (np.abs(xy[:, 1]) < reach[1])
        if not keep.any():
            continue
        idx = np.nonzero(ok)[0][keep]
        c, s = np.cos(anchor[2]), np.sin(anchor[2])
        vel = np.stack([c * st[idx, 4] + s * st[idx, 5], -s * st[idx, 4] + c * st[idx, 5]], axis=1)
        rows.append(
            (
                np.full(idx.size, frame),
                log.actor_ids[idx],
                log.actor_cls[idx],
                np.concatenate([xy[keep], st[idx, 2:3]], axis=1),
                log.actor_size[idx],
                _wrap(st[idx, 3] - anchor[2]),
                vel,
            )
        )
    if not rows:
        return AgentTable.empty()
    cols = [np.concatenate(parts) for parts in zip(*rows)]
    return AgentTable(
        frame=cols[0].astype(np.int32),
        id=cols[1].astype(np.int32),
        cls=cols[2].astype(np.uint8),
        center=cols[3].astype(np.float32),
        size=cols[4].astype(np.float32),
        yaw=cols[5].astype(np.float32),
        velocity=cols[6].astype(np.float32),
    )


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi


def _anchor_geometry(geom: shapely.Geometry, anchor: np.ndarray, box: shapely.Polygon) -> shapely.Geometry:
    c, s = np.cos(anchor[2]), np.sin(anchor[2])
    moved = affinity.affine_transform(geom, [c, s, -s, c, -(c * anchor[0] + s * anchor[1]), -(-s * anchor[0] + c * anchor[1])])
    return shapely.make_valid(shapely.make_valid(moved).intersection(box))


def lane_polygons(log: Log) -> list[tuple[shapely.Polygon, np.ndarray]]:
    """Every lane of the map as (polygon, centreline float[N, 2]), world frame."""
    out = []
    for cw in log.road_map.carriageways():
        for lane in range(cw.lanes):
            d = cw.lane_offset(lane)
            out.append((band(cw.path, d - 0.5 * cw.lane_width, d + 0.5 * cw.lane_width), cw.path.polyline(0.0, None, d)))
    return out


def cut_scenario(
    log: Log,
    log_name: str,
    anchor_kf: int,
    grid: GridSpec,
    lanes: list[tuple[shapely.Polygon, np.ndarray]],
    prism_tree: shapely.STRtree | None = None,
) -> Scenario:
    """The Scenario (with its Clip) anchored at keyframe ``anchor_kf`` of ``log``."""
    T = HISTORY + FUTURE
    kf = np.arange(anchor_kf - HISTORY + 1, anchor_kf + FUTURE + 1)
    steps = kf * KEYFRAME_STEPS
    n_a = anchor_kf * KEYFRAME_STEPS
    anchor = log.ego_poses[n_a]
    static = render_static(log.scenery, grid, anchor, prism_tree)
    semantics = np.broadcast_to(static, (T, *grid.shape)).copy()
    instances = np.zeros((T, *grid.shape), dtype=np.int32)
    reach = np.array([grid.range_max[0] + MAP_MARGIN, grid.range_max[1] + MAP_MARGIN])
    agents = _to_anchor_table(log, steps, np.arange(T), anchor, reach)
    dynamic = np.isin(agents.cls, list(DYNAMIC))
    for t in range(T):
        rows = (agents.frame == t) & dynamic
        render_agents(
            semantics[t], instances[t], grid, agents.center[rows], agents.size[rows], agents.yaw[rows], agents.cls[rows], agents.id[rows]
        )
    poses = np.concatenate([world_to_anchor(anchor, log.ego_poses[steps, :2]), _wrap(log.ego_poses[steps, 2:3] - anchor[2])], axis=1)
    ego = stamp_ego(grid, poses, base_z=log.ego_base_z[steps])
    expert = expert_trajectory(log, anchor_kf)
    route_pts = world_to_anchor(anchor, log.ego_route.path.points)
    route_pts = route_pts[(np.abs(route_pts[:, 0]) < reach[0]) & (np.abs(route_pts[:, 1]) < reach[1])]
    tags = [log.topology, *log.families]
    if not grid.contains_xy(poses[HISTORY:, :2]).all():
        tags.append("future_leaves_grid")
    clip = Clip(
        id=clip_id(log_name, anchor_kf),
        grid=grid,
        semantics=semantics,
        ego=ego,
        valid=np.ones((T, *grid.shape), dtype=bool),
        instances=instances,
        ego_poses=poses.astype(np.float32),
        ego_speed=log.ego_speed[steps].astype(np.float32),
        ego_accel=log.ego_accel[steps].astype(np.float32),
        command=driving_command(float(expert[-1, 1])),
        agents=agents,
        speed_limit=float(log.speed_limit),
        route=route_pts.astype(np.float32),
        source="procedural",
        history=HISTORY,
        tags=tuple(tags),
    )
    box = shapely.box(-reach[0], -reach[1], reach[0], reach[1])
    scoring_steps = n_a + np.arange(SCENARIO_STEPS + 1)
    futures = _to_anchor_table(log, scoring_steps, np.arange(SCENARIO_STEPS + 1), anchor, reach)
    statics = list(log.scenery.static_boxes)
    if statics:
        xy = world_to_anchor(anchor, np.array([b.center for b in statics]))
        keep = (np.abs(xy[:, 0]) < reach[0]) & (np.abs(xy[:, 1]) < reach[1])
        idx = np.nonzero(keep)[0]
        static_table = AgentTable(
            frame=np.zeros(idx.size, np.int32),
            id=-(idx.astype(np.int32) + 1),
            cls=np.array([statics[i].cls for i in idx], np.uint8),
            center=np.array([[*xy[i], -0.6 + 0.5 * statics[i].size[2]] for i in idx], np.float32).reshape(-1, 3),
            size=np.array([statics[i].size for i in idx], np.float32).reshape(-1, 3),
            yaw=np.array([_wrap(statics[i].yaw - anchor[2]) for i in idx], np.float32),
            velocity=np.zeros((idx.size, 2), np.float32),
        )
    else:
        static_table = AgentTable.empty()
    lane_polys, centerlines = [], []
    for poly, line in lanes:
        local = _anchor_geometry(poly, anchor, box)
        if local.is_empty:
            continue
        pts = world_to_anchor(anchor, line)
        pts = pts[(np.abs(pts[:, 0]) < reach[0]) & (np.abs(pts[:, 1]) < reach[1])]
        if pts.shape[0] < 2:
            continue
        lane_polys.append(local)
        centerlines.append(pts)
    return Scenario(
        clip=clip,
        drivable=_anchor_geometry(log.road_map.drivable, anchor, box),
        lanes=lane_polys,
        lane_centerlines=centerlines,
        agent_futures=futures,
        static_objects=static_table,
        expert_trajectory=expert.astype(np.float32),
    )
