"""Hand-built clips on a small road for the benchmark and world-model tests.

``ROAD_GRID`` is 24 x 12 x 4 voxels of 1 m from (-8, -6, -1.6) m: x in [-8, 16), y in
[-6, 6), and z levels [-1.6, -0.6) (the road, one voxel thick, top at -0.6 m as in Occ3D),
[-0.6, 0.4), [0.4, 1.4), [1.4, 2.4). A standing car of height 1.5 m fills levels 1 and 2;
so does the NAVSIM ego. Clips have H = 4 history and F = 6 future frames.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from adr1.data import FRAME_DT, HISTORY, AgentTable, Clip, Failure, validate_clip
from adr1.occupancy import FREE, GridSpec, box_voxels, stamp_ego

ROAD_GRID = GridSpec(shape=(24, 12, 4), voxel=(1.0, 1.0, 1.0), range_min=(-8.0, -6.0, -1.6), name="road24")
T = 10
CAR_SIZE = (4.0, 2.0, 1.5)
CAR_Z = -0.6 + 0.5 * CAR_SIZE[2]
"""Centre height (m) of a car standing on the road."""


@dataclass
class Actor:
    """A box agent: id, class, box centres float[T, 3] (m), size (l, w, h) and yaw (rad)."""

    id: int
    cls: int
    centers: np.ndarray
    size: tuple[float, float, float] = CAR_SIZE
    yaw: float = 0.0


def car_track(x0: float, y: float, speed: float) -> np.ndarray:
    """Centres float[T, 3] of a car driving along +x at ``speed`` m/s, at ``x0`` at frame 0."""
    x = x0 + speed * FRAME_DT * np.arange(T)
    return np.stack([x, np.full(T, y), np.full(T, CAR_Z)], axis=1)


def straight_poses(xs: list[float]) -> np.ndarray:
    """Ego rear-axle poses float32[T, 3] at the given x (m), on y = 0, heading +x."""
    poses = np.zeros((len(xs), 3), np.float32)
    poses[:, 0] = xs
    return poses


def make_road_clip(
    clip_id: str, ego_x: list[float], actors: list[Actor], failure: Failure | None = None, grid: GridSpec = ROAD_GRID
) -> Clip:
    """A clip on an all-drivable road: the ego at ``ego_x`` (T positions), the actors' boxes in every frame."""
    semantics = np.full((T, *grid.shape), FREE, np.uint8)
    semantics[..., 0] = 11
    instances = np.zeros((T, *grid.shape), np.int32)
    rows: dict[str, list] = {f: [] for f in AgentTable.FIELDS}
    for actor in actors:
        velocity = np.gradient(actor.centers[:, :2], FRAME_DT, axis=0)
        for t in range(T):
            ix, iy, iz = box_voxels(grid, actor.centers[t], np.array(actor.size), actor.yaw)
            semantics[t, ix, iy, iz] = actor.cls
            instances[t, ix, iy, iz] = actor.id
            for name, value in zip(AgentTable.FIELDS, (t, actor.id, actor.cls, actor.centers[t], actor.size, actor.yaw, velocity[t])):
                rows[name].append(value)
    dtypes = {
        "frame": np.int32,
        "id": np.int32,
        "cls": np.uint8,
        "center": np.float32,
        "size": np.float32,
        "yaw": np.float32,
        "velocity": np.float32,
    }
    agents = AgentTable(**{name: np.array(rows[name], dtype=dtypes[name]) for name in AgentTable.FIELDS}) if actors else AgentTable.empty()
    poses = straight_poses(ego_x)
    speed = np.gradient(poses[:, 0], FRAME_DT).astype(np.float32)
    clip = Clip(
        id=clip_id,
        grid=grid,
        semantics=semantics,
        ego=stamp_ego(grid, poses),
        valid=np.ones((T, *grid.shape), bool),
        instances=instances,
        ego_poses=poses,
        ego_speed=speed,
        ego_accel=np.gradient(speed, FRAME_DT).astype(np.float32),
        command="straight",
        agents=agents,
        speed_limit=8.0,
        route=np.array([[-8.0, 0.0], [16.0, 0.0]], np.float32),
        source="test",
        history=HISTORY,
        failure=failure,
    )
    validate_clip(clip, f"hand-built clip {clip_id}")
    return clip


def crash_clip() -> Clip:
    """The ego drives at 4 m/s into a car parked ahead of it (x 9..13 m): a dynamic failure from frame 6."""
    parked = Actor(1, 4, car_track(11.0, 0.0, 0.0))
    return make_road_clip(
        "crash", [-6.0, -4.0, -2.0, 0.0, 2.0, 4.0, 6.0, 8.0, 10.0, 12.0], [parked], failure=Failure("dynamic", HISTORY + 2, (11.0, 0.0))
    )


def stop_clip() -> Clip:
    """The ego slows and stops 2 m short of the same parked car: a safe clip."""
    parked = Actor(1, 4, car_track(11.0, 0.0, 0.0))
    return make_road_clip("stop", [-4.5, -3.0, -1.5, 0.0, 1.0, 2.0, 2.5, 3.0, 3.0, 3.0], [parked])


def passing_clip() -> Clip:
    """A car passes the standing ego at 2 m/s (1 m per frame) in the lane to its left (y = 3.5 m)."""
    mover = Actor(7, 4, car_track(-6.0, 3.5, 2.0))
    return make_road_clip("passing", [0.0] * T, [mover])
