"""Hand-built PDM scenarios: a straight two-lane road with agents moving at constant velocity, or cones.

Geometry (anchor frame, metres): the ego's lane is y in [-1.75, 1.75], a second lane
y in [1.75, 5.25]; the drivable area is exactly the two lanes, x in [-60, 120]; the route
runs along y = 0. The NAVSIM ego box is 5.176 x 2.297 m with the rear axle 1.127 m from the
rear bumper, so from the rear axle its front bumper is 4.049 m ahead and its box centre 1.461 m.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely

from adr1.data.clip import FRAME_DT, HISTORY, PLAN_POSES, SIM_DT, AgentTable, Clip, Scenario
from adr1.data.validation import validate_scenario
from adr1.occupancy.classes import CLASS_ID, FREE
from adr1.occupancy.ego import NAVSIM_EGO
from adr1.occupancy.grid import TINY
from adr1.planning.interface import PLAN_TIMES

FRONT = NAVSIM_EGO.length - NAVSIM_EGO.rear_axle_to_rear
"""4.049 m: rear axle to front bumper."""
CAR = (4.5, 1.9, 1.6)


@dataclass
class Track:
    """An agent moving at constant velocity from ``xy`` (box centre at t) with ``velocity``, or along ``path`` float[41, 2]."""

    id: int
    xy: tuple[float, float] = (0.0, 0.0)
    velocity: tuple[float, float] = (0.0, 0.0)
    cls: str = "car"
    size: tuple[float, float, float] = CAR
    path: np.ndarray | None = None

    def at(self, step: np.ndarray) -> np.ndarray:
        if self.path is not None:
            return self.path[np.clip(step, 0, 40)]
        return np.asarray(self.xy)[None] + np.asarray(step, dtype=float)[:, None] * SIM_DT * np.asarray(self.velocity)[None]

    def velocity_at(self, step: np.ndarray) -> np.ndarray:
        if self.path is not None:
            v = np.gradient(self.path, SIM_DT, axis=0)
            return v[np.clip(step, 0, 40)]
        return np.broadcast_to(np.asarray(self.velocity, dtype=float), (len(step), 2))


def _table(tracks: list[Track], steps: np.ndarray, frames: np.ndarray) -> AgentTable:
    if not tracks:
        return AgentTable.empty()
    n = len(steps)
    cols = {"frame": [], "id": [], "cls": [], "center": [], "size": [], "yaw": [], "velocity": []}
    for t in tracks:
        xy = t.at(steps)
        cols["frame"].append(frames)
        cols["id"].append(np.full(n, t.id))
        cols["cls"].append(np.full(n, CLASS_ID[t.cls]))
        cols["center"].append(np.concatenate([xy, np.full((n, 1), -0.6 + 0.5 * t.size[2])], axis=1))
        cols["size"].append(np.tile(t.size, (n, 1)))
        cols["yaw"].append(np.zeros(n))
        cols["velocity"].append(t.velocity_at(steps))
    dtypes = {
        "frame": np.int32,
        "id": np.int32,
        "cls": np.uint8,
        "center": np.float32,
        "size": np.float32,
        "yaw": np.float32,
        "velocity": np.float32,
    }
    return AgentTable(**{k: np.concatenate(v).astype(dtypes[k]) for k, v in cols.items()})


LANE_EGO = shapely.box(-60.0, -1.75, 120.0, 1.75)
LANE_LEFT = shapely.box(-60.0, 1.75, 120.0, 5.25)


def road_scenario(
    ego_speed: float, tracks: list[Track] = (), cones: list[tuple[float, float]] = (), lanes: list[shapely.Polygon] | None = None
) -> Scenario:
    """A two-lane straight road; the ego at the origin driving +x at ``ego_speed``; agents ``tracks``; cones at ``cones``.

    ``lanes`` replaces the two lane polygons (the drivable area stays the same).
    """
    grid = TINY
    t_frames = HISTORY + 6
    frames = np.arange(t_frames)
    steps = (frames - (HISTORY - 1)) * round(FRAME_DT / SIM_DT)
    ego_x = ego_speed * (frames - (HISTORY - 1)) * FRAME_DT
    poses = np.stack([ego_x, np.zeros(t_frames), np.zeros(t_frames)], axis=1).astype(np.float32)
    clip = Clip(
        id="hand-built",
        grid=grid,
        semantics=np.full((t_frames, *grid.shape), FREE, np.uint8),
        ego=np.zeros((t_frames, *grid.shape), bool),
        valid=np.ones((t_frames, *grid.shape), bool),
        instances=np.zeros((t_frames, *grid.shape), np.int32),
        ego_poses=poses,
        ego_speed=np.full(t_frames, ego_speed, np.float32),
        ego_accel=np.zeros(t_frames, np.float32),
        command="straight",
        agents=_table(list(tracks), steps, frames),
        speed_limit=10.0,
        route=np.stack([np.arange(-50.0, 111.0), np.zeros(161)], axis=1).astype(np.float32),
        source="test",
    )
    statics = AgentTable(
        frame=np.zeros(len(cones), np.int32),
        id=-np.arange(1, len(cones) + 1, dtype=np.int32),
        cls=np.full(len(cones), CLASS_ID["traffic_cone"], np.uint8),
        center=np.array([[x, y, -0.2] for x, y in cones], np.float32).reshape(-1, 3),
        size=np.tile(np.float32([0.5, 0.5, 0.8]), (len(cones), 1)),
        yaw=np.zeros(len(cones), np.float32),
        velocity=np.zeros((len(cones), 2), np.float32),
    )
    scoring = np.arange(41)
    scenario = Scenario(
        clip=clip,
        drivable=shapely.union(LANE_EGO, LANE_LEFT),
        lanes=[LANE_EGO, LANE_LEFT] if lanes is None else lanes,
        lane_centerlines=[np.array([[-60.0, 0.0], [120.0, 0.0]]), np.array([[-60.0, 3.5], [120.0, 3.5]])],
        agent_futures=_table(list(tracks), scoring, scoring),
        static_objects=statics,
        expert_trajectory=constant_velocity(ego_speed).astype(np.float32),
    )
    validate_scenario(scenario, "hand-built scenario")
    return scenario


def constant_velocity(speed: float, y: np.ndarray | float = 0.0) -> np.ndarray:
    traj = np.zeros((PLAN_POSES, 3))
    traj[:, 0] = speed * PLAN_TIMES
    traj[:, 1] = y
    return traj


def poses_from(x_of_t, y_of_t=lambda t: 0.0 * t) -> np.ndarray:
    """Poses at the plan times with yaw along the motion."""
    t = PLAN_TIMES
    x, y = x_of_t(t), y_of_t(t)
    dx, dy = x_of_t(t + 1e-4) - x, y_of_t(t + 1e-4) - y
    return np.stack([x, y, np.arctan2(dy, np.maximum(dx, 1e-9))], axis=1)
