"""Populating a road map with traffic: lane-following vehicles, parked vehicles, cyclists,
trucks with trailers, pedestrians on sidewalks, crossing and jaywalking.

All positions are world-frame metres; every actor gets a stable positive id (the ego is 0).
"""

from __future__ import annotations

from itertools import count

import numpy as np
import shapely
from shapely.geometry import Polygon

from adr1.motion.paths import Path
from adr1.occupancy.boxes import rectangle_corners
from adr1.occupancy.classes import CLASS_ID
from adr1.world.agents import Actor, random_size
from adr1.world.roads import Carriageway, RoadMap, Route, lane_route

CROSS_ROAD_REACH = 110.0
"""Traffic on a crossing road is placed within this distance (m) of the junction."""
VEHICLE_MIX = (("car", 0.72), ("truck", 0.08), ("bus", 0.06), ("motorcycle", 0.06), ("bicycle", 0.05), ("truck+trailer", 0.03))


def _pick(rng: np.random.Generator, mix: tuple[tuple[str, float], ...]) -> str:
    names, p = zip(*mix)
    return str(rng.choice(names, p=np.asarray(p) / sum(p)))


def vehicle_on_route(ids: count, cls_name: str, route: Route, s: float, rng: np.random.Generator, lane: int | None = None) -> Actor:
    """A lane-following vehicle of ``cls_name`` at arc length ``s`` on ``route``."""
    size = random_size(cls_name, rng)
    cw = route.carriageway
    lane = route.lane if lane is None else lane
    limit = route.speed_limit
    v_des = limit * float(rng.uniform(0.8, 1.05))
    d = 0.0
    if cls_name == "bicycle":
        v_des = float(rng.uniform(3.5, 6.0))
        d = -(0.5 * cw.lane_width - 0.6) if lane == cw.lanes - 1 else 0.0
    elif cls_name in ("bus", "truck"):
        v_des = limit * float(rng.uniform(0.75, 0.95))
    return Actor(
        id=next(ids),
        cls=CLASS_ID[cls_name],
        size=size,
        route=route.path,
        s=s,
        v=v_des * float(rng.uniform(0.8, 1.0)),
        d=d,
        v_desired=v_des,
        a_max=float(rng.uniform(1.2, 2.0)),
        b_comfort=float(rng.uniform(2.0, 3.0)),
        headway=float(rng.uniform(1.2, 1.8)),
        s0=float(rng.uniform(2.5, 4.0)),
        lanes_left=lane,
        lanes_right=cw.lanes - 1 - lane,
        lane_width=cw.lane_width,
        lane_change_zone=route.lane_change_zone,
        speed_limit=limit,
    )


def parked_vehicle(ids: count, cw: Carriageway, s: float, rng: np.random.Generator, cls_name: str = "car", extra_d: float = 0.0) -> Actor:
    """A vehicle parked in ``cw``'s parking strip at arc length ``s`` (optionally pushed ``extra_d`` into the lane)."""
    size = random_size(cls_name, rng)
    xy = cw.path.point_at(s, cw.parking_offset + extra_d)
    yaw = float(cw.path.heading_at(s)) + float(rng.normal(0.0, 0.02))
    return Actor(id=next(ids), cls=CLASS_ID[cls_name], size=size, route=None, fixed_pose=(float(xy[0]), float(xy[1]), yaw))


def footprint(actor: Actor) -> Polygon:
    """The actor's box footprint (world frame) at its current pose."""
    x, y, h = actor.pose()
    return Polygon(rectangle_corners(x, y, h, actor.size[0], actor.size[1]))


def populate(
    rmap: RoadMap,
    ego: Actor,
    ego_route: Route,
    rng: np.random.Generator,
    ids: count,
    density: float,
    s_window: tuple[float, float],
    taken: list[Polygon],
) -> list[Actor]:
    """Vehicles, parked cars and pedestrians around the ego's drive.

    ``density`` is moving vehicles per 100 m of lane; ``taken`` holds footprints already
    placed (the ego, long-tail props), which new actors keep clear of.
    """
    actors: list[Actor] = []
    ego_xy = np.array(ego.pose()[:2])

    def free(poly: Polygon, clearance: float) -> bool:
        return not any(poly.distance(t) < clearance for t in taken)

    for cw in rmap.carriageways():
        s_e, _ = cw.path.project(ego_xy[None])
        on_ego_road = cw.road == ego_route.carriageway.road
        if on_ego_road:
            lo, hi = s_e[0] + s_window[0], s_e[0] + s_window[1]
        else:
            s_j = float(cw.path.project(rmap.junction[None])[0][0]) if rmap.junction is not None else 0.5 * cw.path.length
            lo, hi = s_j - CROSS_ROAD_REACH, s_j + CROSS_ROAD_REACH
        lo, hi = max(lo, 5.0), min(hi, cw.path.length - 5.0)
        for lane in range(cw.lanes):
            route = lane_route(cw, lane)
            s = lo + float(rng.exponential(100.0 / max(density, 1e-3)))
            while s < hi:
                kind = _pick(rng, VEHICLE_MIX)
                if kind == "bicycle" and lane != cw.lanes - 1:
                    kind = "car"
                if kind == "truck+trailer":
                    tractor = vehicle_on_route(ids, "truck", route, s, rng, lane)
                    tractor.size = (6.0, tractor.size[1], tractor.size[2])
                    trailer = vehicle_on_route(ids, "trailer", route, s, rng, lane)
                    trailer.follow, trailer.follow_gap = tractor.id, 0.5 * tractor.size[0] + 1.0 + 0.5 * trailer.size[0]
                    trailer.s = s - trailer.follow_gap
                    group = [tractor, trailer]
                else:
                    group = [vehicle_on_route(ids, kind, route, s, rng, lane)]
                polys = [footprint(a) for a in group]
                if all(free(p, 6.0) for p in polys):
                    actors.extend(group)
                    taken.extend(polys)
                s += float(rng.exponential(100.0 / max(density, 1e-3))) + 12.0
        if cw.parking:
            s = lo + float(rng.uniform(0.0, 10.0))
            fill = float(rng.uniform(0.2, 0.8))
            while s < hi:
                if rng.random() < fill:
                    kind = _pick(rng, (("car", 0.85), ("truck", 0.07), ("trailer", 0.03), ("construction_vehicle", 0.05)))
                    car = parked_vehicle(ids, cw, s, rng, kind)
                    poly = footprint(car)
                    if free(poly, 0.8) and rmap.drivable.buffer(-0.1).contains(poly):
                        actors.append(car)
                        taken.append(poly)
                s += float(rng.uniform(6.0, 9.0))
    actors.extend(_pedestrians(rmap, ego_xy, rng, ids, s_window))
    return actors


def _pedestrians(rmap: RoadMap, ego_xy: np.ndarray, rng: np.random.Generator, ids: count, s_window: tuple[float, float]) -> list[Actor]:
    """Sidewalk walkers on both sides, crosswalk users and the odd jaywalker."""
    peds: list[Actor] = []
    for road in rmap.roads:
        for side in (-1, 1):
            curb = road.half_width_left if side > 0 else road.half_width_right
            d = side * (curb + 0.5 * road.sidewalk_width)
            s_e, _ = road.centerline.project(ego_xy[None])
            if road.id == 0:
                lo, hi = s_e[0] + s_window[0], s_e[0] + s_window[1]
            else:
                assert rmap.junction is not None  # roads beyond road 0 meet it at the junction
                s_j = float(road.centerline.project(rmap.junction[None])[0][0])
                lo, hi = s_j - CROSS_ROAD_REACH, s_j + CROSS_ROAD_REACH
            pts = road.centerline.polyline(max(lo, 0.0), min(hi, road.centerline.length), d)
            if len(pts) < 2:
                continue
            walk = Path(pts)
            walk_back = Path(pts[::-1])
            for _ in range(int(rng.integers(1, 7))):
                forward = rng.random() < 0.5
                path = walk if forward else walk_back
                s = float(rng.uniform(0.0, path.length))
                offset = float(rng.uniform(-0.4, 0.4)) * road.sidewalk_width
                if not rmap.sidewalk.buffer(-0.2).contains(shapely.Point(path.point_at(s, offset))):
                    continue
                peds.append(_pedestrian(ids, path, s, offset, rng))
    for start, end in rmap.crosswalks:
        if rng.random() < 0.5:
            a, b = (start, end) if rng.random() < 0.5 else (end, start)
            ped = _pedestrian(ids, Path(np.stack([a, b])), 0.0, 0.0, rng)
            ped.script["gap_acceptance"] = 4.0
            peds.append(ped)
    if rng.random() < 0.25:
        road = rmap.roads[0]
        s_e, _ = road.centerline.project(ego_xy[None])
        s = float(s_e[0] + rng.uniform(40.0, 120.0))
        a = road.centerline.point_at(s, -(road.half_width_right + 1.0))
        b = road.centerline.point_at(s, road.half_width_left + 1.0)
        if rng.random() < 0.5:
            a, b = b, a
        ped = _pedestrian(ids, Path(np.stack([a, b])), 0.0, 0.0, rng)
        ped.script["gap_acceptance"] = 3.0
        peds.append(ped)
    return peds


def _pedestrian(ids: count, path: Path, s: float, d: float, rng: np.random.Generator) -> Actor:
    speed = float(rng.uniform(0.9, 1.6))
    return Actor(
        id=next(ids),
        cls=CLASS_ID["pedestrian"],
        size=random_size("pedestrian", rng),
        route=path,
        s=s,
        d=d,
        v=speed,
        v_desired=speed,
        is_pedestrian=True,
    )
