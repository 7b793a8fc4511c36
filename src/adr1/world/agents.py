"""Road users of the procedural world: their classes, sizes and driving / walking models.

Every moving actor follows a :class:`~adr1.motion.paths.Path` at arc length ``s`` (m) with
speed ``v`` (m/s) and a lateral offset ``d`` (m) that changes smoothly during lane changes.
Longitudinal control is the Intelligent Driver Model (:mod:`adr1.motion.idm`) against the most constraining
obstacle found by :func:`constraints` (current and constant-velocity-predicted positions
of every other actor and static blocker inside the actor's corridor).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from adr1.motion.paths import Path
from adr1.occupancy.classes import CLASS_ID

# class name -> (length range, width range, height range) in metres
SIZES: dict[str, tuple[tuple[float, float], tuple[float, float], tuple[float, float]]] = {
    "car": ((4.2, 5.0), (1.8, 2.0), (1.5, 1.8)),
    "truck": ((6.5, 9.0), (2.3, 2.6), (2.8, 3.6)),
    "bus": ((10.5, 12.5), (2.5, 2.8), (3.1, 3.5)),
    "trailer": ((6.0, 9.0), (2.4, 2.6), (3.0, 3.8)),
    "construction_vehicle": ((5.5, 7.5), (2.5, 2.9), (2.8, 3.4)),
    "motorcycle": ((2.0, 2.3), (0.7, 0.9), (1.4, 1.6)),
    "bicycle": ((1.7, 1.9), (0.5, 0.7), (1.6, 1.8)),
    "pedestrian": ((0.5, 0.7), (0.5, 0.7), (1.6, 1.9)),
}


def random_size(cls_name: str, rng: np.random.Generator) -> tuple[float, float, float]:
    """A plausible (length, width, height) in metres for a class."""
    return tuple(float(rng.uniform(*r)) for r in SIZES[cls_name])  # type: ignore[return-value]


@dataclass
class Actor:
    """A road user. ``route`` is ``None`` for parked actors, which keep ``fixed_pose``."""

    id: int
    cls: int
    size: tuple[float, float, float]
    route: Path | None
    s: float = 0.0
    v: float = 0.0
    d: float = 0.0
    accel: float = 0.0
    v_desired: float = 10.0
    a_max: float = 1.5
    b_comfort: float = 2.0
    headway: float = 1.5
    s0: float = 3.0
    fixed_pose: tuple[float, float, float] | None = None
    lane_change: tuple[float, float, float, float] | None = None  # (t0, duration, d_from, d_to)
    lanes_left: int = 0
    lanes_right: int = 0
    lane_width: float = 3.5
    lane_change_zone: tuple[float, float] = (0.0, 1e9)
    speed_limit: float = 12.0
    slow_zones: list[tuple[float, float, float]] = field(default_factory=list)
    script: dict = field(default_factory=dict)
    active: bool = True
    is_pedestrian: bool = False
    follow: int | None = None  # a trailer: id of its tractor
    follow_gap: float = 0.0
    d_dot: float = 0.0
    _pose: tuple[float, float, float] | None = field(default=None, init=False, repr=False)
    _velocity: np.ndarray | None = field(default=None, init=False, repr=False)

    @property
    def moving(self) -> bool:
        """Whether the actor is simulated (not parked, not a trailer)."""
        return self.route is not None and self.follow is None

    def pose(self) -> tuple[float, float, float]:
        """Box centre ``(x, y)`` and heading (rad), world frame."""
        if self.fixed_pose is not None:
            return self.fixed_pose
        if self._pose is None:
            assert self.route is not None
            x, y = self.route.point_at(self.s, self.d)
            heading = float(self.route.heading_at(self.s)) + np.arctan2(self.d_dot, max(self.v, 1.0))
            self._pose = (float(x), float(y), float(heading))
        return self._pose

    def moved(self) -> None:
        """Forget the cached pose and velocity after ``s``, ``d`` or ``v`` changed."""
        self._pose = None
        self._velocity = None

    def velocity(self) -> np.ndarray:
        """Velocity float[2] (m/s), world frame."""
        if self.fixed_pose is not None or self.route is None:
            return np.zeros(2)
        if self._velocity is None:
            h = float(self.route.heading_at(self.s))
            self._velocity = np.array([self.v * np.cos(h) - self.d_dot * np.sin(h), self.v * np.sin(h) + self.d_dot * np.cos(h)])
        return self._velocity


@dataclass
class Obstacles:
    """Snapshot of every obstacle at one instant: float arrays of length M (world frame)."""

    xy: np.ndarray
    heading: np.ndarray
    velocity: np.ndarray
    length: np.ndarray
    width: np.ndarray
    height: np.ndarray
    ids: np.ndarray
    static: np.ndarray
    pedestrian: np.ndarray


def gipps_safe_speed(gap: np.ndarray, v_lead: np.ndarray, reaction: float, b: float, b_lead: float) -> float:
    """Largest speed (m/s) from which the follower can stop behind leaders braking at ``b_lead``."""
    if gap.size == 0:
        return np.inf
    term = b * b * reaction * reaction + b * (2.0 * np.maximum(gap, 0.0) + v_lead**2 / b_lead)
    return float(np.min(-b * reaction + np.sqrt(np.maximum(term, 0.0))))


def constraints(
    path: Path,
    s: float,
    d: float,
    v: float,
    length: float,
    width: float,
    obstacles: Obstacles,
    exclude: int,
    horizon: float,
    margin_moving: float,
    margin_static: float,
    height: float,
    lookahead: float = 70.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Obstacles ahead in an actor's corridor, now and as predicted at constant velocity.

    Returns ``(gap, lead_speed, is_static)``: bumper-to-bumper distance along the path (m),
    the obstacle's speed along the path (m/s, >= 0; oncoming or crossing obstacles count as
    stopped) and whether the obstacle is static. A predicted position counts only if this
    actor, keeping its speed, would be there by then.
    """
    here = path.point_at(s, d)
    near = np.nonzero((np.linalg.norm(obstacles.xy - here, axis=1) < lookahead) & (obstacles.ids != exclude) & (obstacles.height > 0))[0]
    empty = np.zeros(0)
    if near.size == 0:
        return empty, empty, np.zeros(0, dtype=bool)
    taus = np.arange(0.0, horizon + 1e-9, 0.5) if horizon > 0 else np.zeros(1)
    xy = obstacles.xy[near][None] + taus[:, None, None] * obstacles.velocity[near][None]
    se, de = path.project(xy.reshape(-1, 2), s - 10.0, s + lookahead)
    se, de = se.reshape(len(taus), -1), de.reshape(len(taus), -1)
    dh = obstacles.heading[near][None] - path.heading_at(se)
    c, sn = np.abs(np.cos(dh)), np.abs(np.sin(dh))
    w_eff = obstacles.width[near] * c + obstacles.length[near] * sn
    l_eff = obstacles.length[near] * c + obstacles.width[near] * sn
    margin = np.where(obstacles.static[near], margin_static, margin_moving)
    inside = np.abs(de - d) < 0.5 * width + 0.5 * w_eff + margin
    gap = se - s - 0.5 * length - 0.5 * l_eff
    ahead = (se > s) & (se < s + lookahead - 1.0) & (gap > -0.5 * length)
    reach = gap <= v * taus[:, None] + 8.0
    hit = inside & ahead & ((taus[:, None] == 0) | reach)
    if not hit.any():
        return empty, empty, np.zeros(0, dtype=bool)
    speed_along = np.linalg.norm(obstacles.velocity[near], axis=1)[None] * np.cos(dh)
    crossing = sn > 0.5
    lead = np.where(crossing | (speed_along < 0), 0.0, speed_along)
    ti, mi = np.nonzero(hit)
    return gap[ti, mi], lead[ti, mi], obstacles.static[near][mi]


def snapshot(
    actors: list[Actor],
    extra: list[tuple[int, tuple[float, float, float], tuple[float, float, float], np.ndarray]],
    blockers: list[tuple[tuple[float, float], tuple[float, float, float], float]],
) -> Obstacles:
    """Collect the obstacles seen by traffic: active actors, ``extra`` (id, pose, size, velocity) and static blockers."""
    rows = []
    for a in actors:
        if a.active:
            x, y, h = a.pose()
            rows.append((x, y, h, *a.velocity(), *a.size, a.id, a.route is None, a.is_pedestrian))
    for eid, (x, y, h), size, vel in extra:
        rows.append((x, y, h, vel[0], vel[1], *size, eid, False, False))
    for k, ((x, y), size, yaw) in enumerate(blockers):
        rows.append((x, y, yaw, 0.0, 0.0, *size, -1000 - k, True, False))
    if not rows:
        z = np.zeros(0)
        return Obstacles(np.zeros((0, 2)), z, np.zeros((0, 2)), z, z, z, np.zeros(0, int), np.zeros(0, bool), np.zeros(0, bool))
    t = np.array(rows, dtype=np.float64)
    return Obstacles(t[:, 0:2], t[:, 2], t[:, 3:5], t[:, 5], t[:, 6], t[:, 7], t[:, 8].astype(int), t[:, 9] > 0, t[:, 10] > 0)


PEDESTRIAN = CLASS_ID["pedestrian"]
BICYCLE = CLASS_ID["bicycle"]
