"""Small hand-made clips and scenarios shared by the ``test_data_*`` tests.

The grid is 8x8x4 voxels of 1 m from (-4, -4, -1) m; clips have T = 10 frames (H = 4).
"""

from __future__ import annotations

import numpy as np
import shapely

from adr1.data import AgentTable, Clip, Failure, Scenario
from adr1.occupancy import GridSpec

GRID = GridSpec(shape=(8, 8, 4), voxel=(1.0, 1.0, 1.0), range_min=(-4.0, -4.0, -1.0), name="test8")
T = 10


def make_agents(num_frames: int = T) -> AgentTable:
    """Two agents (ids 1 and 2, a car and a pedestrian) in every frame, car moving 1 m per frame."""
    frames = np.repeat(np.arange(num_frames, dtype=np.int32), 2)
    n = frames.size
    center = np.zeros((n, 3), np.float32)
    center[0::2, 0] = np.arange(num_frames) - 3.0
    center[1::2] = (2.0, 2.5, 0.0)
    return AgentTable(
        frame=frames,
        id=np.tile(np.array([1, 2], np.int32), num_frames),
        cls=np.tile(np.array([4, 7], np.uint8), num_frames),
        center=center,
        size=np.tile(np.array([[4.0, 1.8, 1.5], [0.6, 0.6, 1.7]], np.float32), (num_frames, 1)),
        yaw=np.zeros(n, np.float32),
        velocity=np.tile(np.array([[2.0, 0.0], [0.0, 0.0]], np.float32), (num_frames, 1)),
    )


def make_clip(clip_id: str = "clip-000", failure: Failure | None = None, grid: GridSpec = GRID, source: str = "test") -> Clip:
    """A fully specified clip: road at z 0, a car voxel per frame, an ego voxel, one invalid voxel."""
    semantics = np.full((T, *grid.shape), 17, np.uint8)
    semantics[..., 0] = 11
    instances = np.zeros((T, *grid.shape), np.int32)
    ego = np.zeros((T, *grid.shape), bool)
    valid = np.ones((T, *grid.shape), bool)
    for t in range(T):
        semantics[t, min(t, grid.shape[0] - 1), 6, 1] = 4
        instances[t, min(t, grid.shape[0] - 1), 6, 1] = 1
        ego[t, 4, 4, 1] = True
    valid[-1, 0, 0, :] = False
    poses = np.zeros((T, 3), np.float32)
    poses[:, 0] = np.arange(T, dtype=np.float32) * 0.5 - 1.5
    poses[:, 2] = np.linspace(0.0, 0.1, T, dtype=np.float32)
    return Clip(
        id=clip_id,
        grid=grid,
        semantics=semantics,
        ego=ego,
        valid=valid,
        instances=instances,
        ego_poses=poses,
        ego_speed=np.full(T, 1.0, np.float32),
        ego_accel=np.linspace(-0.5, 0.5, T, dtype=np.float32),
        command="left",
        agents=make_agents(),
        speed_limit=8.33,
        route=np.array([[-4.0, 0.0], [0.0, 0.0], [3.5, 2.5]], np.float32),
        source=source,
        failure=failure,
        tags=("town", "night"),
    )


def make_scenario(clip_id: str = "scn-000") -> Scenario:
    """A scenario on :func:`make_clip` with a square drivable area, two lane strips and futures."""
    futures = AgentTable(
        frame=np.arange(41, dtype=np.int32),
        id=np.ones(41, np.int32),
        cls=np.full(41, 4, np.uint8),
        center=np.stack([np.linspace(-3, 5, 41), np.zeros(41), np.zeros(41)], axis=1).astype(np.float32),
        size=np.tile(np.array([[4.0, 1.8, 1.5]], np.float32), (41, 1)),
        yaw=np.zeros(41, np.float32),
        velocity=np.tile(np.array([[2.0, 0.0]], np.float32), (41, 1)),
    )
    static = AgentTable(
        frame=np.zeros(1, np.int32),
        id=np.array([7], np.int32),
        cls=np.array([8], np.uint8),
        center=np.array([[3.0, -3.0, -0.3]], np.float32),
        size=np.array([[0.4, 0.4, 0.7]], np.float32),
        yaw=np.zeros(1, np.float32),
        velocity=np.zeros((1, 2), np.float32),
    )
    expert = np.zeros((8, 3), np.float32)
    expert[:, 0] = np.arange(1, 9) * 0.5
    return Scenario(
        clip=make_clip(clip_id),
        drivable=shapely.box(-4.0, -2.0, 4.0, 2.0).union(shapely.box(2.0, 2.0, 4.0, 4.0)),
        lanes=[shapely.box(-4.0, -2.0, 4.0, 0.0), shapely.box(-4.0, 0.0, 4.0, 2.0)],
        lane_centerlines=[np.array([[-4.0, -1.0], [4.0, -1.0]]), np.array([[-4.0, 1.0], [0.0, 1.0], [4.0, 1.25]])],
        agent_futures=futures,
        static_objects=static,
        expert_trajectory=expert,
    )
