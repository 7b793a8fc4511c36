"""Road networks of the procedural world: topologies, carriageways, lanes and surfaces.

All geometry is in the world frame (metres). A :class:`Road` has a centreline; its
*forward* carriageway drives along the centreline on its right-hand side, the *backward*
carriageway along the reversed centreline. Lane ``i`` of a carriageway (0 = next to the
centre / median) has its centre at lateral offset ``-(median/2 + (i + 0.5) * lane_width)``
of the carriageway's path; an optional parking strip lies outside the outermost lane.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import shapely
from shapely.geometry import Polygon
from shapely.geometry.base import BaseGeometry

from adr1.motion.paths import Path, bezier_connector, concatenate

TURN_APPROACH = 4.0
"""Metres outside the junction box where a turning route leaves / rejoins its lanes."""
TOPOLOGIES = ("straight", "curve", "t_junction", "intersection")
"""Road topologies the world can build; a median with greenbelt is an option of each."""


@dataclass
class Carriageway:
    """One driving direction of a road: a path and its lanes (offsets on that path)."""

    road: int
    direction: int  # +1 along the road centreline, -1 against it
    path: Path
    lanes: int
    lane_width: float
    median_width: float
    parking: bool
    parking_width: float
    speed_limit: float

    def lane_offset(self, lane: int) -> float:
        """Lateral offset (m) of lane ``lane``'s centre on :attr:`path`."""
        return -(0.5 * self.median_width + (lane + 0.5) * self.lane_width)

    @property
    def parking_offset(self) -> float:
        """Lateral offset (m) of the parking strip's centre."""
        return -(0.5 * self.median_width + self.lanes * self.lane_width + 0.5 * self.parking_width)

    @property
    def edge_offset(self) -> float:
        """Lateral offset (m) of the curb: the outer edge of the drivable surface."""
        return -(0.5 * self.median_width + self.lanes * self.lane_width + (self.parking_width if self.parking else 0.0))


@dataclass
class Road:
    """A road: a centreline and its two carriageways."""

    id: int
    centerline: Path
    forward: Carriageway
    backward: Carriageway
    sidewalk_width: float

    @property
    def half_width_left(self) -> float:
        """Distance (m) from the centreline to the left curb (the backward carriageway's edge)."""
        return -self.backward.edge_offset

    @property
    def half_width_right(self) -> float:
        """Distance (m) from the centreline to the right curb."""
        return -self.forward.edge_offset


@dataclass
class Route:
    """A path a vehicle follows, with the stretch where parallel lanes allow lane changes.

    ``lane_change_zone`` is ``(s_lo, s_hi)`` on :attr:`path`; ``carriageway`` and ``lane``
    name the lane the route starts in; ``turn`` is ``straight``, ``left`` or ``right``.
    """

    path: Path
    carriageway: Carriageway
    lane: int
    lane_change_zone: tuple[float, float]
    turn: str = "straight"
    speed_limit: float = 10.0


@dataclass
class RoadMap:
    """A road network with its surface polygons (world frame)."""

    topology: str
    roads: list[Road]
    junction: np.ndarray | None
    drivable: BaseGeometry
    sidewalk: BaseGeometry
    median: BaseGeometry
    corridor: BaseGeometry
    crosswalks: list[tuple[np.ndarray, np.ndarray]] = field(default_factory=list)

    def carriageways(self) -> list[Carriageway]:
        """Every carriageway of every road."""
        return [c for r in self.roads for c in (r.forward, r.backward)]


def band(path: Path, d_right: float, d_left: float, s_lo: float = 0.0, s_hi: float | None = None) -> Polygon:
    """The polygon between lateral offsets ``d_right < d_left`` along ``path``."""
    left = path.polyline(s_lo, s_hi, d_left)
    right = path.polyline(s_lo, s_hi, d_right)
    return shapely.make_valid(Polygon(np.concatenate([right, left[::-1]], axis=0)))


def _curve_centerline(rng: np.random.Generator) -> np.ndarray:
    radius = rng.uniform(45.0, 110.0)
    angle = np.deg2rad(rng.uniform(35.0, 80.0)) * rng.choice([-1.0, 1.0])
    x0 = rng.uniform(20.0, 60.0)
    pre = np.stack([np.linspace(-220.0, x0, 60), np.zeros(60)], axis=1)
    phi = np.linspace(0.0, angle, 80)
    sign = np.sign(angle)
    arc = np.stack([x0 + radius * np.sin(np.abs(phi)), sign * radius * (1 - np.cos(phi))], axis=1)
    h = angle
    post = arc[-1] + np.linspace(0.0, 240.0, 60)[:, None] * np.array([np.cos(h), np.sin(h)])
    return np.concatenate([pre, arc[1:], post[1:]], axis=0)


def _make_road(
    rid: int, centerline: np.ndarray, rng: np.random.Generator, lanes: tuple[int, int], median: float, speed_limit: float
) -> Road:
    path = Path(centerline)
    back = Path(centerline[::-1])
    lane_width = float(rng.uniform(3.3, 3.7))
    parking_fwd, parking_bwd = bool(rng.random() < 0.6), bool(rng.random() < 0.6)
    fwd = Carriageway(rid, +1, path, lanes[0], lane_width, median, parking_fwd, 2.4, speed_limit)
    bwd = Carriageway(rid, -1, back, lanes[1], lane_width, median, parking_bwd, 2.4, speed_limit)
    return Road(rid, path, fwd, bwd, sidewalk_width=float(rng.uniform(2.5, 4.0)))


def build_road_map(topology: str, rng: np.random.Generator) -> RoadMap:
    """A road network of the given topology, randomised by ``rng``.

    The ego's road is road 0 and runs roughly along +x through the origin; junctions sit
    ahead of the origin so that a 20 s drive reaches them.
    """
    if topology not in TOPOLOGIES:
        raise ValueError(f"unknown topology {topology!r}; choose one of {TOPOLOGIES}")
    speed = float(rng.choice([8.0, 10.0, 11.0, 12.0]))
    lanes_main = int(rng.choice([1, 2, 2, 3]))
    median = float(rng.uniform(2.0, 5.0)) if (lanes_main >= 2 and rng.random() < 0.5) else 0.0
    junction = None
    if topology == "curve":
        roads = [_make_road(0, _curve_centerline(rng), rng, (lanes_main, lanes_main), median, speed)]
    else:
        main = np.stack([np.linspace(-220.0, 320.0, 200), np.zeros(200)], axis=1)
        roads = [_make_road(0, main, rng, (lanes_main, lanes_main), median, speed)]
        if topology in ("t_junction", "intersection"):
            jx = float(rng.uniform(45.0, 110.0))
            junction = np.array([jx, 0.0])
            side_lanes = int(rng.choice([1, 1, 2]))
            side_speed = float(min(speed, rng.choice([8.0, 10.0])))
            if topology == "t_junction":
                side = float(rng.choice([-1.0, 1.0]))
                ys = np.linspace(0.0, side * 220.0, 100)
            else:
                ys = np.linspace(-220.0, 220.0, 200)
            cross = np.stack([np.full_like(ys, jx), ys], axis=1)
            roads.append(_make_road(1, cross, rng, (side_lanes, side_lanes), 0.0, side_speed))
    return _surfaces(topology, roads, junction)


def _surfaces(topology: str, roads: list[Road], junction: np.ndarray | None) -> RoadMap:
    bands, outer, medians = [], [], []
    for road in roads:
        right, left = road.half_width_right, road.half_width_left
        bands.append(band(road.centerline, -right, left))
        outer.append(band(road.centerline, -right - road.sidewalk_width, left + road.sidewalk_width))
        if road.forward.median_width > 0:
            m = road.forward.median_width / 2
            medians.append(band(road.centerline, -m, m))
    drivable = shapely.union_all(bands)
    if junction is not None:
        drivable = drivable.buffer(6.0, quad_segs=8).buffer(-6.0, quad_segs=8)
        box = shapely.box(*(junction - _junction_half(roads)), *(junction + _junction_half(roads)))
        median = shapely.union_all(medians).difference(box) if medians else shapely.Polygon()
    else:
        median = shapely.union_all(medians) if medians else shapely.Polygon()
    drivable = shapely.make_valid(drivable.difference(median))
    corridor = shapely.make_valid(shapely.union_all([*outer, drivable]))
    sidewalk = corridor.difference(drivable).difference(median)
    crosswalks = _crosswalks(roads, junction) if junction is not None else []
    return RoadMap(topology, roads, junction, drivable, sidewalk, median, corridor, crosswalks)


def _junction_half(roads: list[Road]) -> np.ndarray:
    """Half extent (x, y) of the junction box: the other road's half width plus a margin."""
    main, cross = roads[0], roads[1]
    return np.array([max(cross.half_width_left, cross.half_width_right) + 2.0, max(main.half_width_left, main.half_width_right) + 2.0])


def _crosswalks(roads: list[Road], junction: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """Pedestrian crossings (start, end) across each arm of the junction, just outside it."""
    half = _junction_half(roads)
    walks = []
    main, cross = roads[0], roads[1]
    ends_y = [-(main.half_width_right + 1.0), main.half_width_left + 1.0]
    for sx in (-1.0, 1.0):
        x = junction[0] + sx * (half[0] + 2.0)
        walks.append((np.array([x, ends_y[0]]), np.array([x, ends_y[1]])))
    y_lo, y_hi = cross.centerline.points[:, 1].min(), cross.centerline.points[:, 1].max()
    ends_x = [junction[0] - (cross.half_width_left + 1.0), junction[0] + cross.half_width_right + 1.0]
    for sy in (-1.0, 1.0):
        y = junction[1] + sy * (half[1] + 2.0)
        if y_lo - 1 <= y <= y_hi + 1:
            walks.append((np.array([ends_x[0], y]), np.array([ends_x[1], y])))
    return walks


def lane_route(cw: Carriageway, lane: int) -> Route:
    """Follow one lane of a carriageway to its end."""
    d = cw.lane_offset(lane)
    path = Path(cw.path.polyline(0.0, None, d))
    return Route(path, cw, lane, (0.0, path.length), "straight", cw.speed_limit)


def turning_route(rmap: RoadMap, cw: Carriageway, lane: int, turn: str) -> Route:
    """Enter the junction in ``lane`` of ``cw`` and leave it turning ``left`` or ``right``.

    The exit is the corresponding lane (innermost for left turns, outermost for right
    turns) of the crossing road's carriageway heading away from the junction.
    """
    if rmap.junction is None or turn == "straight":
        return lane_route(cw, lane)
    other = rmap.roads[1] if cw.road == 0 else rmap.roads[0]
    heading_in = float(cw.path.heading_at(cw.path.project(rmap.junction[None])[0][0]))
    target_heading = heading_in + (np.pi / 2 if turn == "left" else -np.pi / 2)
    exits = [
        c
        for c in (other.forward, other.backward)
        if abs(_wrap(float(c.path.heading_at(c.path.project(rmap.junction[None])[0][0])) - target_heading)) < 0.5
    ]
    if not exits:
        return lane_route(cw, lane)
    out = exits[0]
    out_lane = 0 if turn == "left" else out.lanes - 1
    half = _junction_half(rmap.roads)
    s_j_in = float(cw.path.project(rmap.junction[None])[0][0])
    reach_in = half[0] if cw.road == 0 else half[1]
    reach_out = half[1] if cw.road == 0 else half[0]
    s_in = s_j_in - reach_in - TURN_APPROACH
    s_j_out = float(out.path.project(rmap.junction[None])[0][0])
    s_out = s_j_out + reach_out + TURN_APPROACH
    if s_in <= 5.0 or s_out >= out.path.length - 5.0:
        return lane_route(cw, lane)
    d_in, d_out = cw.lane_offset(lane), out.lane_offset(out_lane)
    p0 = cw.path.point_at(s_in, d_in)
    p1 = out.path.point_at(s_out, d_out)
    conn = bezier_connector(p0, float(cw.path.heading_at(s_in)), p1, float(out.path.heading_at(s_out)))
    path = concatenate([cw.path.polyline(0.0, s_in, d_in), conn[1:-1], out.path.polyline(s_out, None, d_out)])
    return Route(path, cw, lane, (0.0, s_in - 10.0), turn, min(cw.speed_limit, out.speed_limit))


def _wrap(a: float) -> float:
    return float((a + np.pi) % (2 * np.pi) - np.pi)
