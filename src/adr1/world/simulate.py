"""One driving log of the procedural world, simulated at 10 Hz.

A log is a road map, its scenery, a rule-based expert ego and the traffic around it. The
expert follows its route with IDM, caps its speed with a Gipps safe-speed bound against
every obstacle in its corridor (current and constant-velocity predicted), changes lanes
around blocked stretches when the target lane is clear, and keeps to the speed limit, a
lateral-acceleration bound on curves and any slow zone. Every state is world frame.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from itertools import count

import numpy as np
import shapely
from shapely.geometry import Polygon

from adr1.config import Config, ConfigError, choices
from adr1.errors import Adr1Error
from adr1.motion.blend import smoothstep
from adr1.motion.idm import idm_accel
from adr1.occupancy.boxes import rectangle_corners
from adr1.occupancy.ego import FLAT_GROUND_TOP_Z, NAVSIM_EGO
from adr1.world.agents import Actor, Obstacles, constraints, gipps_safe_speed, snapshot
from adr1.world.long_tail import FAMILIES, add_family
from adr1.world.roads import TOPOLOGIES, RoadMap, Route, build_road_map, lane_route, turning_route
from adr1.world.scenery import Scenery, build_scenery
from adr1.world.traffic import footprint, populate

SIM_DT = 0.1
EGO_ID = 0
LATERAL_ACCEL_LIMIT = 2.0
"""m/s^2: the expert's bound on curves (v <= sqrt(a_lat / curvature))."""


class ExpertFailure(Adr1Error, RuntimeError):
    """The expert's drive broke a safety rule; the generator discards the log and draws another."""


@dataclass(frozen=True)
class WorldConfig(Config):
    """Knobs of the procedural world."""

    duration: float = 20.0
    """s per log (at least 6: history and a 4 s future)."""
    long_tail_rate: float = 0.7
    """Share of logs with a long-tail event."""
    density: tuple[float, float] = (0.5, 1.8)
    """(low, high): the range a log's traffic density (moving vehicles per 100 m of lane) is drawn from."""
    topology_weights: tuple[float, ...] = (0.1, 0.3, 0.3, 0.3)
    """Relative frequencies of the road topologies, in the order of adr1.world.roads.TOPOLOGIES."""
    families: tuple[str, ...] = field(default=FAMILIES, metadata=choices(FAMILIES))
    """Long-tail families to draw from."""

    def __post_init__(self) -> None:
        if not 0.0 <= self.long_tail_rate <= 1.0:
            raise ConfigError(f"long_tail_rate must be in [0, 1], got {self.long_tail_rate}")
        if not (np.isfinite(self.duration) and self.duration >= 6.0):
            raise ConfigError(f"duration must be at least 6 s (history + a 4 s future), got {self.duration}")
        unknown = set(self.families) - set(FAMILIES)
        if unknown:
            raise ConfigError(f"unknown long-tail families {sorted(unknown)}; choose from {FAMILIES}")


@dataclass
class Log:
    """A simulated drive. Arrays are indexed by 10 Hz step ``n`` (``times[n] = n * 0.1`` s).

    ``ego_poses`` float[N, 3]: rear-axle ``(x, y, yaw)``; ``ego_base_z`` float[N]: the
    height the ego stands on (m); ``actor_states`` float[N, A, 6]: box centre ``x, y, z``,
    ``yaw``, ``vx, vy`` (NaN while inactive). World frame throughout.
    """

    seed: int
    topology: str
    road_map: RoadMap
    scenery: Scenery
    ego_route: Route
    families: list[str]
    times: np.ndarray
    ego_poses: np.ndarray
    ego_speed: np.ndarray
    ego_accel: np.ndarray
    ego_base_z: np.ndarray
    actor_ids: np.ndarray
    actor_cls: np.ndarray
    actor_size: np.ndarray
    actor_states: np.ndarray
    speed_limit: float
    stats: dict = field(default_factory=dict)


def log_duration_steps(duration_s: float) -> int:
    """Number of 10 Hz states in a log of ``duration_s`` seconds."""
    return round(duration_s / SIM_DT) + 1


def _ego_actor(route: Route, s: float, rng: np.random.Generator) -> Actor:
    spec = NAVSIM_EGO
    lane = route.lane
    return Actor(
        id=EGO_ID,
        cls=-1,
        size=(spec.length, spec.width, spec.height),
        route=route.path,
        s=s,
        v=route.speed_limit * float(rng.uniform(0.5, 0.95)),
        v_desired=route.speed_limit,
        a_max=1.5,
        b_comfort=2.5,
        headway=1.6,
        s0=4.0,
        lanes_left=lane,
        lanes_right=route.carriageway.lanes - 1 - lane,
        lane_width=route.carriageway.lane_width,
        lane_change_zone=route.lane_change_zone,
        speed_limit=route.speed_limit,
    )


def build_log(seed: int, config: WorldConfig) -> tuple[RoadMap, Scenery, Route, Actor, list[Actor], list[str]]:
    """Draw a map, scenery, the ego's route, long-tail events and traffic for ``seed``."""
    rng = np.random.default_rng(seed)
    w = np.asarray(config.topology_weights, dtype=float)
    topology = str(rng.choice(TOPOLOGIES, p=w / w.sum()))
    rmap = build_road_map(topology, rng)
    cw = rmap.roads[0].forward
    turn = "straight"
    if rmap.junction is not None:
        options = ["straight", "left", "right"]
        if topology == "t_junction":
            side_y = rmap.roads[1].centerline.points[-1, 1]
            options = ["straight", "left" if side_y > 0 else "right"]
        turn = str(rng.choice(options))
    lane = {"left": 0, "right": cw.lanes - 1}.get(turn, int(rng.integers(0, cw.lanes)))
    route = turning_route(rmap, cw, lane, turn) if turn != "straight" else lane_route(cw, lane)
    s_start = float(route.path.project(np.array([[0.0, 0.0]]))[0][0])
    ego = _ego_actor(route, s_start, rng)
    scenery = build_scenery(rmap, rng, (s_start - 80.0, s_start + 320.0))
    ids = count(1)
    taken: list[Polygon] = [footprint(ego).buffer(8.0)]
    families: list[str] = []
    actors: list[Actor] = []
    if config.families and rng.random() < config.long_tail_rate:
        for family in rng.permutation(list(config.families)):
            placed = add_family(str(family), rmap, scenery, ego, route, rng, ids, taken)
            if placed is not None:
                actors.extend(placed)
                families.append(str(family))
                break
    density = float(rng.uniform(*config.density))
    actors.extend(populate(rmap, ego, route, rng, ids, density, (-60.0, 220.0), taken))
    return rmap, scenery, route, ego, actors, families


def simulate_log(seed: int, config: WorldConfig = WorldConfig()) -> Log:
    """Simulate one log; raises :class:`ExpertFailure` if the expert's drive is unsafe."""
    rmap, scenery, route, ego, actors, families = build_log(seed, config)
    n_steps = log_duration_steps(config.duration)
    by_id = {a.id: a for a in actors}
    blockers = [(b.center, b.size, b.yaw) for b in scenery.blockers]
    junction_yielders = _junction_yielders(rmap, actors)
    ego_poses = np.zeros((n_steps, 3))
    ego_speed = np.zeros(n_steps)
    ego_accel = np.zeros(n_steps)
    states = np.full((n_steps, len(actors), 6), np.nan)
    for n in range(n_steps):
        t = n * SIM_DT
        _record(n, ego, actors, ego_poses, ego_speed, ego_accel, states, scenery)
        obs = snapshot(actors, [(EGO_ID, ego.pose(), ego.size, ego.velocity())], blockers)
        _expert_step(ego, obs, t)
        for a in actors:
            if a.active and a.moving:
                if a.is_pedestrian:
                    _pedestrian_step(a, ego, actors, t)
                else:
                    _vehicle_step(a, obs, t, junction_yielders.get(a.id), ego, actors)
        for a in [ego, *actors]:
            if a.active and a.moving:
                _integrate(a, t)
        for a in actors:
            if a.follow is not None:
                lead = by_id[a.follow]
                a.s, a.v, a.d, a.d_dot, a.active = lead.s - a.follow_gap, lead.v, lead.d, lead.d_dot, lead.active
                a.moved()
    ego_base = _ego_base_z(ego_poses, scenery)
    log = Log(
        seed,
        rmap.topology,
        rmap,
        scenery,
        route,
        families,
        np.arange(n_steps) * SIM_DT,
        ego_poses,
        ego_speed,
        ego_accel,
        ego_base,
        np.array([a.id for a in actors], dtype=np.int32),
        np.array([a.cls for a in actors], dtype=np.uint8),
        np.array([a.size for a in actors], dtype=np.float64).reshape(-1, 3),
        states,
        route.speed_limit,
    )
    verify_expert(log)
    return log


def _record(
    n: int,
    ego: Actor,
    actors: list[Actor],
    ego_poses: np.ndarray,
    ego_speed: np.ndarray,
    ego_accel: np.ndarray,
    states: np.ndarray,
    scenery: Scenery,
) -> None:
    x, y, h = ego.pose()
    back = NAVSIM_EGO.rear_axle_to_center
    ego_poses[n] = (x - back * np.cos(h), y - back * np.sin(h), h)
    ego_speed[n], ego_accel[n] = ego.v, ego.accel
    live = [k for k, a in enumerate(actors) if a.active]
    if not live:
        return
    pose = np.array([actors[k].pose() for k in live])
    vel = np.array([actors[k].velocity() for k in live])
    height = np.array([actors[k].size[2] for k in live])
    rise = scenery.ground_rise(pose[:, :2]) if scenery.ramps else 0.0
    states[n, live] = np.column_stack([pose[:, :2], FLAT_GROUND_TOP_Z + rise + 0.5 * height, pose[:, 2], vel])


def _desired_speed(a: Actor, lookahead: float) -> float:
    assert a.route is not None
    ss = a.s + np.linspace(0.0, lookahead, 12)
    kappa = float(a.route.curvature_at(ss).max())
    v = min(a.v_desired, a.speed_limit, np.sqrt(LATERAL_ACCEL_LIMIT / max(kappa, 1e-6)))
    for lo, hi, vmax in a.slow_zones:
        if a.s + lookahead >= lo and a.s <= hi:
            v = min(v, vmax)
    return v


def _expert_step(ego: Actor, obs: Obstacles, t: float) -> None:
    assert ego.route is not None
    length, width, height = ego.size
    gaps, leads, static = constraints(ego.route, ego.s, ego.d, ego.v, length, width, obs, EGO_ID, 3.0, 0.5, 0.2, height)
    if ego.lane_change is not None:
        g2, l2, s2 = constraints(ego.route, ego.s, ego.lane_change[3], ego.v, length, width, obs, EGO_ID, 3.0, 0.5, 0.2, height)
        gaps, leads, static = np.concatenate([gaps, g2]), np.concatenate([leads, l2]), np.concatenate([static, s2])
    v_des = _desired_speed(ego, max(ego.v * 4.0, 20.0))
    accel = idm_accel(ego.v, v_des, gaps, leads, ego.a_max, ego.b_comfort, ego.headway, ego.s0)
    v_safe = gipps_safe_speed(gaps - 1.5, leads, reaction=0.2, b=7.0, b_lead=8.0)
    accel = min(accel, (v_safe - ego.v) / SIM_DT)
    ego.accel = float(np.clip(accel, -8.0, 2.0))
    if ego.lane_change is None and static.any() and gaps[static].min() < 45.0:
        _try_lane_change(ego, obs, t, EGO_ID, duration=4.0, behind=25.0)


def _try_lane_change(a: Actor, obs: Obstacles, t: float, self_id: int, duration: float, behind: float) -> bool:
    """Start a lane change to a free neighbouring lane (left first); returns whether one started."""
    assert a.route is not None
    if not (a.lane_change_zone[0] <= a.s <= a.lane_change_zone[1] - 30.0) or t < a.script.get("next_lane_change_try", 0.0):
        return False
    a.script["next_lane_change_try"] = t + 1.0
    for side in (+1, -1):
        if (side > 0 and a.lanes_left == 0) or (side < 0 and a.lanes_right == 0):
            continue
        d_to = a.d + side * a.lane_width
        gaps, _, _ = constraints(a.route, a.s, d_to, a.v, a.size[0], a.size[1], obs, self_id, 3.0, 0.6, 0.3, a.size[2])
        if gaps.size and gaps.min() < max(2.0 * a.v, 15.0):
            continue
        if _occupied_behind(a, d_to, obs, self_id, behind):
            continue
        a.lane_change = (t, duration, a.d, d_to)
        a.lanes_left -= side
        a.lanes_right += side
        return True
    return False


def _occupied_behind(a: Actor, d_to: float, obs: Obstacles, self_id: int, behind: float) -> bool:
    assert a.route is not None
    near = np.nonzero((obs.ids != self_id) & (np.linalg.norm(obs.xy - a.route.point_at(a.s, a.d), axis=1) < behind + 10.0))[0]
    if near.size == 0:
        return False
    se, de = a.route.project(obs.xy[near], a.s - behind - 5.0, a.s + 12.0)
    return bool(np.any((se > a.s - behind) & (se < a.s + 12.0) & (np.abs(de - d_to) < 0.5 * a.size[1] + 0.5 * obs.width[near] + 0.6)))


def _vehicle_step(a: Actor, obs: Obstacles, t: float, yield_info: tuple[float, np.ndarray] | None, ego: Actor, actors: list[Actor]) -> None:
    assert a.route is not None
    length, width, height = a.size
    gaps, leads, static = constraints(a.route, a.s, a.d, a.v, length, width, obs, a.id, 1.5, 0.3, 0.15, height)
    if a.lane_change is not None:
        g2, l2, s2 = constraints(a.route, a.s, a.lane_change[3], a.v, length, width, obs, a.id, 1.5, 0.3, 0.15, height)
        gaps, leads, static = np.concatenate([gaps, g2]), np.concatenate([leads, l2]), np.concatenate([static, s2])
    if yield_info is not None and _must_yield(a, yield_info, ego, actors):
        gaps = np.append(gaps, yield_info[0] - a.s - 0.5 * length)
        leads = np.append(leads, 0.0)
        static = np.append(static, True)
    v_des = _desired_speed(a, max(a.v * 3.0, 15.0))
    schedule = a.script.get("brake_schedule")
    if schedule and schedule[0]["t"] <= t:
        stop = schedule.pop(0)
        a.script["hard_brake"] = {"t": t, "decel": stop["decel"], "hold": max(0.5, stop["release"] - t - a.v / stop["decel"])}
    brake = a.script.get("hard_brake")
    accel = idm_accel(a.v, v_des, gaps, leads, a.a_max, a.b_comfort, a.headway, a.s0)
    accel = min(accel, (gipps_safe_speed(gaps - 0.5, leads, 0.3, 6.0, 8.0) - a.v) / SIM_DT)
    if brake is not None and brake["t"] <= t < brake["t"] + a.v / brake["decel"] + brake["hold"] + 0.5 and "done" not in brake:
        accel = -brake["decel"]
        if a.v <= 0.05 and t > brake["t"] + 0.5:
            brake.setdefault("stopped_at", t)
            if t - brake["stopped_at"] >= brake["hold"]:
                brake["done"] = True
    a.accel = float(np.clip(accel, -8.0, a.a_max))
    cut = a.script.get("cut_in")
    if cut is not None and a.lane_change is None and "done" not in cut and t >= cut["t_min"]:
        assert ego.route is not None
        ego_front = ego.s + 0.5 * ego.size[0]
        rear = float(ego.route.project(np.array([a.pose()[:2]]), ego.s - 20, ego.s + 60)[0][0]) - 0.5 * length
        if 3.0 <= rear - ego_front <= 14.0:
            a.lane_change = (t, cut["duration"], a.d, a.d + cut["to_d"])
            cut["done"] = True
            if cut["brake_after"]:
                a.script["hard_brake"] = {"t": t + cut["duration"] + 0.5, "decel": 3.0, "hold": 0.0}
    elif a.lane_change is None and static.any() and gaps[static].min() < 35.0:
        _try_lane_change(a, obs, t, a.id, duration=3.0, behind=15.0)


def _junction_yielders(rmap: RoadMap, actors: list[Actor]) -> dict[int, tuple[float, np.ndarray]]:
    """Minor-road vehicles and the stop line (arc length on their route) where they wait for priority traffic."""
    if rmap.junction is None:
        return {}
    out = {}
    minor = rmap.roads[1]
    half = max(rmap.roads[0].half_width_left, rmap.roads[0].half_width_right) + 3.0
    for a in actors:
        if a.route is None or a.is_pedestrian or a.follow is not None:
            continue
        s_j, d_j = a.route.project(rmap.junction[None])
        if abs(d_j[0]) < minor.half_width_left + minor.half_width_right and _on_minor(a, rmap):
            out[a.id] = (float(s_j[0]) - half, rmap.junction)
    return out


def _on_minor(a: Actor, rmap: RoadMap) -> bool:
    assert a.route is not None and rmap.junction is not None
    h = float(a.route.heading_at(a.route.project(rmap.junction[None])[0][0]))
    return abs(np.sin(h)) > 0.7


def _must_yield(a: Actor, info: tuple[float, np.ndarray], ego: Actor, actors: list[Actor]) -> bool:
    s_stop, junction = info
    if a.s > s_stop - 0.5 * a.size[0] + 0.5:
        return False
    for other in [ego, *actors]:
        if other is a or not other.active or other.route is None or other.is_pedestrian:
            continue
        x, y, h = other.pose()
        dist = float(np.hypot(x - junction[0], y - junction[1]))
        if abs(np.cos(h)) > 0.7 and dist < 55.0:
            return True
    return False


def _pedestrian_step(p: Actor, ego: Actor, actors: list[Actor], t: float) -> None:
    assert p.route is not None
    wait = p.script.get("wait_for_ego")
    if wait is not None and "go" not in wait:
        front = ego.s + 0.5 * ego.size[0]
        trigger = ego.v * 0.8 + ego.v**2 / (2 * 5.0) + 6.0
        if 0.0 < wait["s_cross"] - front < trigger:
            wait["go"] = t
        else:
            p.v = 0.0
            return
    gap = p.script.get("gap_acceptance")
    if gap is not None and p.s < 0.3 and "go" not in p.script:
        start = p.route.point_at(0.0)
        for o in [ego, *actors]:
            if o is p or not o.active or o.is_pedestrian or o.route is None:
                continue
            x, y, _ = o.pose()
            dist = float(np.hypot(x - start[0], y - start[1]))
            if dist < 8.0 or (o.v > 0.5 and dist / o.v < gap + p.route.length / max(p.v_desired, 0.5)):
                p.v = 0.0
                return
        p.script["go"] = t
    p.v = p.v_desired
    p.accel = 0.0


def _integrate(a: Actor, t: float) -> None:
    assert a.route is not None
    a.v = max(0.0, a.v + a.accel * SIM_DT)
    a.s += a.v * SIM_DT
    a.moved()
    if a.lane_change is not None:
        t0, dur, d0, d1 = a.lane_change
        u, du = smoothstep((t + SIM_DT - t0) / dur)
        a.d, a.d_dot = float(d0 + (d1 - d0) * u), float((d1 - d0) * du / dur)
        if t + SIM_DT - t0 >= dur:
            a.lane_change, a.d_dot = None, 0.0
    if a.s >= a.route.length - 0.5:
        a.active = False
        if a.id == EGO_ID:
            raise ExpertFailure("the ego reached the end of its route")


def _ego_base_z(poses: np.ndarray, scenery: Scenery) -> np.ndarray:
    """Height (m) the ego stands on: the highest ramp rise under its footprint corners and centre."""
    if not scenery.ramps:
        return np.full(poses.shape[0], FLAT_GROUND_TOP_Z)
    corners = NAVSIM_EGO.footprint_corners(poses)
    centers = NAVSIM_EGO.box_centers(poses)[:, None]
    pts = np.concatenate([corners, centers], axis=1).reshape(-1, 2)
    return FLAT_GROUND_TOP_Z + scenery.ground_rise(pts).reshape(poses.shape[0], -1).max(axis=1)


def verify_expert(log: Log) -> None:
    """Check, with exact polygons, that the ego never touches an actor or a solid and stays on the road.

    Solids count when they reach into the ego's body height; raises :class:`ExpertFailure`.
    """
    drivable = log.road_map.drivable
    shapely.prepare(drivable)
    spec = NAVSIM_EGO
    solids = [p.polygon for p in log.scenery.prisms if p.z_bottom < spec.height]
    tree = shapely.STRtree(solids) if solids else None
    corners = spec.footprint_corners(log.ego_poses)
    for n in range(log.ego_poses.shape[0]):
        ego_poly = Polygon(corners[n])
        if not drivable.contains(ego_poly):
            raise ExpertFailure(f"step {n}: the ego footprint leaves the drivable area")
        if tree is not None and len(tree.query(ego_poly, predicate="intersects")):
            raise ExpertFailure(f"step {n}: the ego touches a static solid")
        for k in np.nonzero(np.isfinite(log.actor_states[n, :, 0]))[0]:
            x, y, _, h, _, _ = log.actor_states[n, k]
            if abs(x - log.ego_poses[n, 0]) > 20 or abs(y - log.ego_poses[n, 1]) > 20:
                continue
            size = log.actor_size[k]
            if ego_poly.intersects(Polygon(rectangle_corners(x, y, h, size[0], size[1]))):
                raise ExpertFailure(f"step {n}: the ego touches actor {int(log.actor_ids[k])} (class {int(log.actor_cls[k])})")
