"""Long-tail scenario families, injected into a log at a controllable rate.

Each family places props and scripted actors relative to the ego's route (world frame,
metres). ``d`` offsets below are relative to the ego's lane centre, positive to the left.

Scripted onsets (a leader's braking, a cut-in) are drawn 0.2–1.5 s after an anchor of the
test-window grid (anchors at 1.5 s + 6 s·k: keyframe 3 and every 12 keyframes, ``adr1
generate``'s default ``--test-stride``), so that an event begins inside a held-out window's 4 s
future, early enough for its consequence to land there too, while its history cannot announce
it; train windows, every 1 s, hold every phase of the event anyway.
"""

from __future__ import annotations

from itertools import count

import numpy as np
from shapely.geometry import Polygon

from adr1.data.clip import FRAME_DT, HISTORY, PLAN_POSES
from adr1.motion.paths import Path
from adr1.occupancy.boxes import rectangle_corners
from adr1.occupancy.classes import CLASS_ID
from adr1.occupancy.ego import NAVSIM_EGO
from adr1.world.agents import Actor, random_size
from adr1.world.roads import RoadMap, Route, lane_route
from adr1.world.scenery import Prism, Scenery, StaticBox
from adr1.world.traffic import footprint, parked_vehicle, vehicle_on_route

FAMILIES = ("cut_in", "lead_brake", "stop_and_go", "ped_step_out", "construction", "narrow_gap", "low_clearance")
FIRST_ANCHOR = (HISTORY - 1) * FRAME_DT
"""s: the first window anchor of a log."""
WINDOW_PERIOD = (HISTORY + PLAN_POSES) * FRAME_DT
"""s between anchors of non-overlapping windows (6 s)."""


def onset_times(rng: np.random.Generator, lo: float, hi: float) -> list[float]:
    """One event onset 0.2–1.5 s after each window anchor (``FIRST_ANCHOR + k·WINDOW_PERIOD``), those in [lo, hi] s."""
    anchors = FIRST_ANCHOR + WINDOW_PERIOD * np.arange(int(hi // WINDOW_PERIOD) + 1)
    onsets = anchors + rng.uniform(0.2, 1.5, anchors.size)
    return [float(t) for t in onsets if lo <= t <= hi]


def _ahead(route: Route, ego: Actor, rng: np.random.Generator, lo_s: float, hi_s: float, length: float) -> float | None:
    """An arc length on the ego route that the ego reaches ``lo_s``..``hi_s`` seconds from now, inside the lane-change zone."""
    v = max(ego.v, 3.0)
    s = ego.s + v * float(rng.uniform(lo_s, hi_s))
    zone = route.lane_change_zone
    if s < zone[0] + 5.0 or s + length > zone[1] - 5.0:
        return None
    return s


def _box(
    scn: Scenery,
    route: Route,
    cls_name: str,
    s: float,
    d: float,
    size: tuple[float, float, float],
    taken: list[Polygon],
    blocks: bool = True,
    yaw_offset: float = 0.0,
) -> None:
    xy = route.path.point_at(s, d)
    yaw = float(route.path.heading_at(s)) + yaw_offset
    box = StaticBox(CLASS_ID[cls_name], (float(xy[0]), float(xy[1])), size, yaw)
    scn.add_box(box, blocks_traffic=blocks)
    taken.append(Polygon(rectangle_corners(xy[0], xy[1], yaw, size[0], size[1])))


def _lane_blockers(scn: Scenery, route: Route, s0: float, s1: float, d: float, width: float, taken: list[Polygon]) -> None:
    """Invisible blockers along a closed stretch, so traffic treats the lane as shut."""
    for s in np.arange(s0, s1 + 1e-6, 3.0):
        xy = route.path.point_at(s, d)
        yaw = float(route.path.heading_at(s))
        scn.blockers.append(StaticBox(CLASS_ID["barrier"], (float(xy[0]), float(xy[1])), (3.0, width, 2.0), yaw))
    poly = Polygon(
        np.concatenate(
            [route.path.polyline(s0 - 15.0, s1 + 5.0, d - width / 2), route.path.polyline(s0 - 15.0, s1 + 5.0, d + width / 2)[::-1]]
        )
    )
    taken.append(poly)


def add_family(
    family: str, rmap: RoadMap, scn: Scenery, ego: Actor, route: Route, rng: np.random.Generator, ids: count, taken: list[Polygon]
) -> list[Actor] | None:
    """Set up ``family`` ahead of the ego; returns its actors, or ``None`` if this road cannot host it."""
    cw = route.carriageway
    lw = cw.lane_width
    has_left, has_right = route.lane > 0, route.lane < cw.lanes - 1
    if family == "cut_in":
        if not (has_left or has_right):
            return None
        side = +1 if has_left and (not has_right or rng.random() < 0.5) else -1
        lane = route.lane - 1 if side > 0 else route.lane + 1
        other = lane_route(cw, lane)
        s_other = float(other.path.project(np.array([ego.pose()[:2]]))[0][0]) + float(rng.uniform(7.0, 14.0))
        car = vehicle_on_route(ids, "car", other, s_other, rng, lane)
        car.v = ego.v
        car.v_desired = min(ego.v_desired, route.speed_limit) * float(rng.uniform(0.9, 1.0))
        car.script["cut_in"] = {
            "t_min": float(rng.choice(onset_times(rng, 2.0, 10.0))),
            "to_d": -side * lw,
            "duration": float(rng.uniform(1.8, 2.6)),
            "brake_after": bool(rng.random() < 0.5),
        }
        car.lane_change_zone = (0.0, 0.0)
        taken.append(footprint(car))
        return [car]
    if family == "lead_brake":
        gap = ego.v * 1.6 + 10.0
        car = vehicle_on_route(ids, "car", route, ego.s + 0.5 * NAVSIM_EGO.length + gap, rng)
        car.v, car.v_desired = ego.v, min(ego.v_desired, route.speed_limit)
        car.lane_change_zone = (0.0, 0.0)
        car.script["hard_brake"] = {
            "t": float(rng.choice(onset_times(rng, 3.0, 12.0))),
            "decel": float(rng.uniform(5.0, 7.0)),
            "hold": float(rng.uniform(1.5, 3.0)),
        }
        taken.append(footprint(car))
        return [car]
    if family == "stop_and_go":
        # brake to a stop just after every other anchor; pull away 1.0-2.5 s before the next one
        gap = ego.v * ego.headway + ego.s0  # the ego's IDM equilibrium gap, bumper to bumper: no transient before the first stop
        car = vehicle_on_route(ids, str(rng.choice(["car", "car", "truck"])), route, ego.s, rng)
        car.s += 0.5 * NAVSIM_EGO.length + gap + 0.5 * car.size[0]
        car.moved()
        car.v = car.v_desired = ego.v
        car.a_max = float(rng.uniform(2.0, 2.5))
        car.lane_change_zone = (0.0, 0.0)
        car.script["brake_schedule"] = [
            {"t": t, "decel": float(rng.uniform(3.5, 5.0)), "release": t + WINDOW_PERIOD - float(rng.uniform(1.0, 2.5))}
            for t in onset_times(rng, 1.0, 60.0)[::2]
        ]
        taken.append(footprint(car))
        return [car]
    if family == "ped_step_out":
        if not cw.parking or has_right:
            return None
        s = _ahead(route, ego, rng, 6.0, 12.0, 10.0)
        if s is None:
            return None
        s_cw = float(cw.path.project(route.path.point_at(s)[None])[0][0])
        car = parked_vehicle(ids, cw, s_cw, rng, str(rng.choice(["car", "truck"])))
        taken.append(footprint(car))
        front = s + 0.5 * car.size[0] + 0.7
        d_park = cw.parking_offset - cw.lane_offset(route.lane)
        road = rmap.roads[cw.road]
        far = (road.half_width_left + road.half_width_right) + 1.0
        a = route.path.point_at(front, d_park)
        b = route.path.point_at(front, d_park + far)
        ped = Actor(
            id=next(ids),
            cls=CLASS_ID["pedestrian"],
            size=random_size("pedestrian", rng),
            route=Path(np.stack([a, b])),
            v=0.0,
            v_desired=float(rng.uniform(1.4, 2.0)),
            is_pedestrian=True,
        )
        ped.script["wait_for_ego"] = {"s_cross": front}
        return [car, ped]
    if family == "construction":
        if not (has_left or has_right):
            return None
        length = float(rng.uniform(25.0, 45.0))
        s = _ahead(route, ego, rng, 5.0, 10.0, length + 10.0)
        if s is None:
            return None
        inner = +0.5 * lw if has_left else -0.5 * lw
        outer = -inner
        for k, f in enumerate(np.linspace(0.0, 1.0, 5)):
            _box(scn, route, "traffic_cone", s + 3.0 * k, outer + f * (inner - outer) * 0.85, (0.4, 0.4, 0.7), taken)
        for x in np.arange(s + 15.0, s + length, 4.0):
            _box(scn, route, "traffic_cone", float(x), 0.85 * inner, (0.4, 0.4, 0.7), taken)
        for x in np.arange(s + 14.0, s + length - 2.0, 2.2):
            _box(scn, route, "barrier", float(x), 0.5 * inner, (2.0, 0.6, 0.9), taken)
        xy = route.path.point_at(s + 0.5 * length + 6.0, -0.1 * inner)
        yaw = float(route.path.heading_at(s + 0.5 * length + 6.0))
        size = random_size("construction_vehicle", rng)
        cv = Actor(id=next(ids), cls=CLASS_ID["construction_vehicle"], size=size, route=None, fixed_pose=(float(xy[0]), float(xy[1]), yaw))
        wxy = route.path.point_at(s + 0.5 * length, -0.3 * inner)
        worker = Actor(
            id=next(ids),
            cls=CLASS_ID["pedestrian"],
            size=random_size("pedestrian", rng),
            route=None,
            fixed_pose=(float(wxy[0]), float(wxy[1]), yaw + float(rng.uniform(-3, 3))),
            is_pedestrian=True,
        )
        _lane_blockers(scn, route, s, s + length, 0.0, 0.8 * lw, taken)
        return [cv, worker]
    if family == "narrow_gap":
        length = float(rng.uniform(15.0, 30.0))
        s = _ahead(route, ego, rng, 5.0, 10.0, length)
        if s is None:
            return None
        half = 0.5 * NAVSIM_EGO.width + float(rng.uniform(0.4, 0.6))
        for x in np.arange(s, s + length, 2.2):
            _box(scn, route, "barrier", float(x), half + 0.25, (2.0, 0.5, 0.9), taken)
        actors = []
        if cw.parking and not has_right:
            x = s + 2.5
            while x < s + length:
                size = random_size("car", rng)
                d = -(half + 0.5 * size[1])
                xy = route.path.point_at(x, d)
                car = Actor(
                    id=next(ids),
                    cls=CLASS_ID["car"],
                    size=size,
                    route=None,
                    fixed_pose=(float(xy[0]), float(xy[1]), float(route.path.heading_at(x))),
                )
                actors.append(car)
                taken.append(footprint(car))
                x += size[0] + float(rng.uniform(1.0, 2.5))
        else:
            for x in np.arange(s, s + length, 2.2):
                _box(scn, route, "barrier", float(x), -(half + 0.25), (2.0, 0.5, 0.9), taken)
        ego.slow_zones.append((s - 15.0, s + length + 5.0, float(rng.uniform(2.5, 4.0))))
        return actors
    if family == "low_clearance":
        if not has_left:
            return None
        s = _ahead(route, ego, rng, 5.0, 10.0, 10.0)
        if s is None:
            return None
        clearance = float(rng.uniform(1.0, 1.4))
        along = float(rng.uniform(2.0, 4.0))
        d_in = 0.5 * lw
        d_out = cw.edge_offset - cw.lane_offset(route.lane)
        slab = Polygon(np.concatenate([route.path.polyline(s, s + along, d_out), route.path.polyline(s, s + along, d_in)[::-1]]))
        scn.prisms.append(Prism(slab, CLASS_ID["manmade"], clearance, clearance + 0.8))
        pxy = route.path.point_at(s + 0.5 * along, d_out - 0.8)
        scn.prisms.append(
            Prism(
                Polygon(rectangle_corners(pxy[0], pxy[1], float(route.path.heading_at(s)), 0.6, 0.6)),
                CLASS_ID["manmade"],
                0.0,
                clearance + 0.8,
            )
        )
        _lane_blockers(scn, route, s, s + along, 0.5 * (d_in + d_out), d_in - d_out, taken)
        return []
    raise ValueError(f"unknown long-tail family {family!r}; choose one of {FAMILIES}")
