"""The world a trajectory is scored in: objects at every 10 Hz step, the map and the route.

A :class:`PDMScene` is built either from a :class:`~adr1.data.Scenario`'s true,
non-reactive future (``agent_futures`` at 10 Hz, steps 0..40, plus ``static_objects``) —
what ``adr1 evaluate`` scores against — or from a :class:`PlannerInput` with every
current agent moved at constant velocity — what the rule-based planner ranks its
proposals with. Everything is in the anchor frame (metres, radians, m/s); object boxes
are 2D footprints (heights are ignored, as in NAVSIM).

The TTC check looks up to 0.9 s past the last ego state, so a scene holds 50 steps
(0..4.9 s). Beyond the scenario's 4 s of truth each agent present at step 40 continues at
its step-40 velocity.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely

from adr1.data.clip import SIM_DT, AgentTable, Scenario
from adr1.motion.paths import Path
from adr1.occupancy.boxes import rectangle_corners
from adr1.occupancy.classes import DYNAMIC
from adr1.planning.interface import PlannerInput
from adr1.planning.trajectory import NUM_STATES

TTC_LOOKAHEAD_STEPS = (0, 3, 6, 9)
"""10 Hz steps (0, 0.3, 0.6, 0.9 s) the ego box is projected ahead for TTC."""
SCENE_STEPS = NUM_STATES + TTC_LOOKAHEAD_STEPS[-1]
"""50: 10 Hz object steps a scene holds (0 .. 4.9 s)."""
STOPPED_SPEED = 5e-2
"""m/s: an object or the ego at or below this speed counts as stopped in collision typing (nuPlan)."""


@dataclass(frozen=True)
class SceneObjects:
    """Every object of a scene at every step: S = :data:`SCENE_STEPS` steps, M objects.

    ``tokens`` int64[M] (agent id; static objects have negative ids); ``agent`` bool[M] (a
    vehicle, pedestrian or bicycle class: an at-fault hit scores NC 0, else 0.5);
    ``radius`` float[M] (half the box diagonal, m); ``present`` bool[S, M];
    ``centers`` float[S, M, 2] (m); ``speed`` float[S, M] (m/s); ``stopped`` bool[M],
    whether the object is stopped (speed at most :data:`STOPPED_SPEED`) at the first step
    it is present — NAVSIM types a collision by the track as first seen, not by its state
    at contact; ``polygons`` shapely Polygon[S, M] (footprints; meaningless where not present).
    """

    tokens: np.ndarray
    agent: np.ndarray
    radius: np.ndarray
    present: np.ndarray
    centers: np.ndarray
    speed: np.ndarray
    stopped: np.ndarray
    polygons: np.ndarray

    @classmethod
    def from_tracks(
        cls,
        tokens: np.ndarray,
        cls_ids: np.ndarray,
        size: np.ndarray,
        present: np.ndarray,
        centers: np.ndarray,
        yaw: np.ndarray,
        speed: np.ndarray,
    ) -> SceneObjects:
        """Build from per-object ``tokens``, class ids, sizes float[M, 3] and per-step arrays [S, M] (centres [S, M, 2])."""
        corners = rectangle_corners(centers[..., 0], centers[..., 1], yaw, size[None, :, 0], size[None, :, 1])
        first_seen = np.argmax(present, axis=0)
        return cls(
            tokens=tokens.astype(np.int64),
            agent=np.isin(cls_ids, list(DYNAMIC)),
            radius=0.5 * np.hypot(size[:, 0], size[:, 1]),
            present=present,
            centers=centers,
            speed=speed,
            stopped=speed[first_seen, np.arange(speed.shape[1])] <= STOPPED_SPEED,
            polygons=shapely.polygons(corners),
        )


class PDMScene:
    """The objects (:class:`SceneObjects`), the map and the ego's route.

    ``drivable`` and ``lanes`` are prepared shapely geometries; ``route`` a
    :class:`~adr1.motion.paths.Path` along the route centreline; ``ego_speed`` (m/s) and
    ``ego_accel`` (m/s²) the speed and acceleration along the heading at t that the tracked
    trajectories start from; ``where`` names the scene in errors.
    """

    def __init__(
        self, objects: SceneObjects, drivable: object, lanes: list, route: np.ndarray, ego_speed: float, ego_accel: float, where: str
    ) -> None:
        if objects.present.shape[0] != SCENE_STEPS:
            raise ValueError(f"{where}: a scene needs {SCENE_STEPS} object steps, got {objects.present.shape[0]}")
        route = np.asarray(route, dtype=np.float64)
        if route.ndim != 2 or route.shape[1] != 2 or route.shape[0] < 2 or not np.isfinite(route).all():
            raise ValueError(f"{where}: field 'route' must be a finite float[N >= 2, 2] polyline, got shape {route.shape}")
        if not isinstance(drivable, shapely.Geometry):
            raise ValueError(f"{where}: field 'drivable' must be a shapely geometry, got {type(drivable).__name__}")
        for name, value in (("ego_speed", ego_speed), ("ego_accel", ego_accel)):
            if not np.isfinite(value):
                raise ValueError(f"{where}: field '{name}' is NaN or infinite")
        self.where = where
        self.objects = objects
        self.drivable = drivable
        self.lanes = [lane for lane in lanes if not lane.is_empty]
        for geom in [self.drivable, *self.lanes]:
            shapely.prepare(geom)
        self.route = Path(route)
        self.ego_speed = float(ego_speed)
        self.ego_accel = float(ego_accel)

    @classmethod
    def from_scenario(cls, scenario: Scenario) -> PDMScene:
        """The scenario's true future: ``agent_futures`` at steps 0..40, then constant velocity; statics throughout."""
        futures, statics = scenario.agent_futures, scenario.static_objects
        ids, column = np.unique(futures.id, return_inverse=True)
        m = ids.size
        last = NUM_STATES - 1
        present = np.zeros((SCENE_STEPS, m), bool)
        centers = np.zeros((SCENE_STEPS, m, 2))
        yaw = np.zeros((SCENE_STEPS, m))
        velocity = np.zeros((SCENE_STEPS, m, 2))
        size, cls_ids = np.zeros((m, 3)), np.zeros(m, np.uint8)
        present[futures.frame, column] = True
        centers[futures.frame, column] = futures.center[:, :2]
        yaw[futures.frame, column] = futures.yaw
        velocity[futures.frame, column] = futures.velocity
        size[column], cls_ids[column] = futures.size, futures.cls
        later = np.arange(1, SCENE_STEPS - last)[:, None, None] * SIM_DT
        present[last + 1 :] = present[last]
        centers[last + 1 :] = centers[last] + later * velocity[last]
        yaw[last + 1 :], velocity[last + 1 :] = yaw[last], velocity[last]
        clip = scenario.clip
        return cls(
            _with_statics(ids, cls_ids, size, present, centers, yaw, velocity, statics),
            scenario.drivable,
            list(scenario.lanes),
            clip.route,
            float(clip.ego_speed[clip.history - 1]),
            float(clip.ego_accel[clip.history - 1]),
            f"scenario {clip.id}",
        )

    @classmethod
    def from_planner_input(cls, inp: PlannerInput) -> PDMScene:
        """The planner's forecast: every current agent at constant velocity; statics throughout."""
        a = inp.agents
        steps = np.arange(SCENE_STEPS)[:, None, None] * SIM_DT
        m = len(a)
        objects = _with_statics(
            a.id,
            a.cls,
            a.size.astype(np.float64),
            np.ones((SCENE_STEPS, m), bool),
            a.center[None, :, :2] + steps * a.velocity[None],
            np.broadcast_to(a.yaw, (SCENE_STEPS, m)),
            np.broadcast_to(a.velocity, (SCENE_STEPS, m, 2)),
            inp.static_objects,
        )
        return cls(objects, inp.drivable, list(inp.lanes), inp.route, inp.ego_speed, inp.ego_accel, f"planner input {inp.id}")


def _with_statics(
    ids: np.ndarray,
    cls_ids: np.ndarray,
    size: np.ndarray,
    present: np.ndarray,
    centers: np.ndarray,
    yaw: np.ndarray,
    velocity: np.ndarray,
    statics: AgentTable,
) -> SceneObjects:
    n = len(statics)
    return SceneObjects.from_tracks(
        np.concatenate([ids, statics.id]),
        np.concatenate([cls_ids, statics.cls]),
        np.concatenate([size, statics.size]).astype(np.float64),
        np.concatenate([present, np.ones((SCENE_STEPS, n), bool)], axis=1),
        np.concatenate([centers, np.broadcast_to(statics.center[None, :, :2], (SCENE_STEPS, n, 2))], axis=1),
        np.concatenate([yaw, np.broadcast_to(statics.yaw, (SCENE_STEPS, n))], axis=1),
        np.concatenate([np.hypot(velocity[..., 0], velocity[..., 1]), np.zeros((SCENE_STEPS, n))], axis=1),
    )
