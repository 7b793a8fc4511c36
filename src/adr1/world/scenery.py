"""Static scenery of the procedural world: ground layers, prisms, ramps.

Every solid is a :class:`Prism`: a world-frame polygon extruded between two heights given
in metres *above the local ground top* (so a tree on a ramp rises with the ramp). Ground
layers paint surface classes in priority order; a layer may be raised (a curb). Heights
are turned into voxels only when a clip is rendered (:mod:`adr1.world.render`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import shapely
from shapely.geometry import Point, Polygon
from shapely.geometry.base import BaseGeometry

from adr1.motion.paths import Path
from adr1.occupancy.boxes import rectangle_corners
from adr1.occupancy.classes import CLASS_ID
from adr1.world.roads import Road, RoadMap, band

CURB_HEIGHT = 0.4
"""Height (m) of sidewalks and curbed medians above the road: one Occ3D voxel."""


TERRAIN_VERGE = (1.0, 5.0)
"""Metres of terrain kept beyond the sidewalks; farther ground is left free, as Occ3D leaves unobserved ground."""
SHELL_THICKNESS = 1.0
"""Metres of a building's facade or a thicket's edge that occupancy ground truth observes."""


@dataclass
class Prism:
    """A vertical extrusion of ``polygon`` (world frame) of class ``cls`` from ``z_bottom`` to ``z_top`` above ground."""

    polygon: BaseGeometry
    cls: int
    z_bottom: float
    z_top: float


@dataclass
class GroundLayer:
    """A surface class painted over ``polygon``, raised ``raise_m`` metres above the road level."""

    polygon: BaseGeometry
    cls: int
    raise_m: float = 0.0


@dataclass
class Ramp:
    """A hump along a road: ground rises linearly to ``height`` over ``[s0, s1]``, stays to ``s2``, falls by ``s3``."""

    path: Path
    s: tuple[float, float, float, float]
    height: float
    area: BaseGeometry

    def height_at(self, xy: np.ndarray) -> np.ndarray:
        """Ground rise (m) at world points float[N, 2] (zero outside :attr:`area`)."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        inside = shapely.contains_xy(self.area, xy[:, 0], xy[:, 1])
        out = np.zeros(xy.shape[0])
        if inside.any():
            s, _ = self.path.project(xy[inside])
            out[inside] = np.interp(s, self.s, [0.0, self.height, self.height, 0.0])
        return out


@dataclass
class StaticBox:
    """An oriented static obstacle on or beside the road (for scoring and traffic): class, centre, size, yaw."""

    cls: int
    center: tuple[float, float]
    size: tuple[float, float, float]
    yaw: float


@dataclass
class Scenery:
    """Everything static in a log's world."""

    ground: list[GroundLayer] = field(default_factory=list)
    prisms: list[Prism] = field(default_factory=list)
    ramps: list[Ramp] = field(default_factory=list)
    static_boxes: list[StaticBox] = field(default_factory=list)
    blockers: list[StaticBox] = field(default_factory=list)

    def add_box(self, box: StaticBox, blocks_traffic: bool = False, z_bottom: float = 0.0) -> None:
        """Add an oriented obstacle as a prism, a scoring object and optionally a traffic blocker."""
        corners = rectangle_corners(box.center[0], box.center[1], box.yaw, box.size[0], box.size[1])
        self.prisms.append(Prism(Polygon(corners), box.cls, z_bottom, z_bottom + box.size[2]))
        self.static_boxes.append(box)
        if blocks_traffic:
            self.blockers.append(box)

    def ground_rise(self, xy: np.ndarray) -> np.ndarray:
        """Ground rise (m) from ramps at world points float[N, 2]."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        out = np.zeros(xy.shape[0])
        for ramp in self.ramps:
            out = np.maximum(out, ramp.height_at(xy))
        return out


def _tree(scn: Scenery, xy: np.ndarray, rng: np.random.Generator, canopy_scale: float = 1.0) -> None:
    trunk = float(rng.uniform(0.4, 0.7))
    base = float(rng.uniform(1.8, 3.0))
    radius = float(rng.uniform(1.8, 3.2)) * canopy_scale
    scn.prisms.append(
        Prism(
            shapely.box(xy[0] - trunk / 2, xy[1] - trunk / 2, xy[0] + trunk / 2, xy[1] + trunk / 2), CLASS_ID["vegetation"], 0.0, base + 0.5
        )
    )
    scn.prisms.append(Prism(Point(xy).buffer(radius, quad_segs=6), CLASS_ID["vegetation"], base, base + rng.uniform(1.5, 3.5)))


def build_scenery(rmap: RoadMap, rng: np.random.Generator, s_range: tuple[float, float]) -> Scenery:
    """Ground layers, roadside elements, medians, overpasses and ramps for ``rmap``.

    Only road stretches within ``s_range`` (arc length on road 0, plus all of road 1) are
    furnished, which is everything a log's clips can see.
    """
    scn = Scenery()
    scn.ground.append(GroundLayer(rmap.corridor.buffer(float(rng.uniform(*TERRAIN_VERGE))), CLASS_ID["terrain"]))
    scn.ground.append(GroundLayer(rmap.sidewalk, CLASS_ID["sidewalk"], CURB_HEIGHT))
    if not rmap.median.is_empty:
        scn.ground.append(GroundLayer(rmap.median, CLASS_ID["terrain"], CURB_HEIGHT))
    scn.ground.append(GroundLayer(rmap.drivable, CLASS_ID["driveable_surface"]))
    forbid_solid = rmap.corridor.buffer(0.3)
    forbid_road = rmap.drivable.buffer(0.3)
    shapely.prepare(forbid_solid)
    shapely.prepare(forbid_road)
    for road in rmap.roads:
        lo, hi = s_range if road.id == 0 else (0.0, road.centerline.length)
        lo, hi = max(lo, 0.0), min(hi, road.centerline.length)
        for side in (-1, +1):
            _furnish_side(scn, rmap, road, side, lo, hi, rng, forbid_solid, forbid_road)
        if road.forward.median_width > 0:
            _furnish_median(scn, road, lo, hi, rng, forbid_road, rmap)
    if rmap.topology in ("straight", "curve") and rng.random() < 0.35:
        _overpass(scn, rmap, rng, s_range, forbid_road)
    if rmap.topology == "straight" and rng.random() < 0.3:
        _ramp(scn, rmap, rng, s_range)
    return scn


def _furnish_side(
    scn: Scenery,
    rmap: RoadMap,
    road: Road,
    side: int,
    lo: float,
    hi: float,
    rng: np.random.Generator,
    forbid_solid: BaseGeometry,
    forbid_road: BaseGeometry,
) -> None:
    path = road.centerline
    curb = road.half_width_left if side > 0 else road.half_width_right
    walk_out = curb + road.sidewalk_width
    s = lo
    while s < hi:
        length = float(rng.uniform(15.0, 40.0))
        s1 = min(s + length, hi)
        kind = rng.choice(["trees", "building", "wall", "forest", "open", "hedge"], p=[0.25, 0.25, 0.1, 0.2, 0.1, 0.1])
        verge = float(rng.uniform(1.0, 5.0))
        d0 = walk_out + verge
        if kind == "building":
            depth = float(rng.uniform(8.0, 20.0))
            poly = _side_band(path, side, d0, d0 + depth, s + 1.0, s1 - 1.0)
            _add_if_clear(scn, Prism(_shell(poly), CLASS_ID["manmade"], 0.0, float(rng.uniform(6.0, 18.0))), forbid_solid)
            if rng.random() < 0.4:
                scn.ground.insert(1, GroundLayer(_side_band(path, side, walk_out, d0, s, s1), CLASS_ID["other_flat"]))
        elif kind == "wall":
            poly = _side_band(path, side, d0, d0 + 0.4, s, s1)
            _add_if_clear(scn, Prism(poly, CLASS_ID["manmade"], 0.0, float(rng.uniform(1.8, 3.5))), forbid_solid)
            for x in np.arange(s + 2.0, s1 - 1.0, rng.uniform(5.0, 9.0)):
                _tree_if_clear(scn, path.point_at(x, side * (d0 + rng.uniform(2.5, 4.0))), rng, forbid_solid)
        elif kind == "forest":
            poly = _side_band(path, side, d0, d0 + float(rng.uniform(6.0, 20.0)), s, s1)
            _add_if_clear(scn, Prism(_shell(poly), CLASS_ID["vegetation"], 0.0, float(rng.uniform(2.5, 7.0))), forbid_solid)
        elif kind == "hedge":
            poly = _side_band(path, side, d0, d0 + float(rng.uniform(0.8, 1.6)), s, s1)
            _add_if_clear(scn, Prism(poly, CLASS_ID["vegetation"], 0.0, float(rng.uniform(0.9, 1.8))), forbid_solid)
            for x in np.arange(s + 3.0, s1 - 1.0, rng.uniform(6.0, 12.0)):
                _tree_if_clear(scn, path.point_at(x, side * (d0 + rng.uniform(3.0, 6.0))), rng, forbid_solid)
        elif kind == "trees":
            for x in np.arange(s + 2.0, s1 - 1.0, rng.uniform(5.0, 9.0)):
                _tree_if_clear(scn, path.point_at(x, side * (d0 + rng.uniform(0.5, 3.0))), rng, forbid_solid)
        _sidewalk_furniture(scn, path, side, curb, road.sidewalk_width, s, s1, rng, forbid_road)
        s = s1


def _shell(poly: BaseGeometry, thickness: float = SHELL_THICKNESS) -> BaseGeometry:
    """The outer skin of a large solid: occupancy data sees facades and foliage, not insides."""
    return poly.difference(poly.buffer(-thickness))


def _side_band(path: Path, side: int, d_in: float, d_out: float, s0: float, s1: float) -> BaseGeometry:
    if side > 0:
        return band(path, d_in, d_out, s0, s1)
    return band(path, -d_out, -d_in, s0, s1)


def _add_if_clear(scn: Scenery, prism: Prism, forbid: BaseGeometry) -> None:
    poly = prism.polygon.difference(forbid)
    if not poly.is_empty and poly.area > 0.5:
        scn.prisms.append(Prism(poly, prism.cls, prism.z_bottom, prism.z_top))


def _tree_if_clear(scn: Scenery, xy: np.ndarray, rng: np.random.Generator, forbid: BaseGeometry) -> None:
    if not forbid.intersects(Point(xy).buffer(0.6)):
        _tree(scn, xy, rng)


def _sidewalk_furniture(
    scn: Scenery,
    path: Path,
    side: int,
    curb: float,
    width: float,
    s0: float,
    s1: float,
    rng: np.random.Generator,
    forbid_road: BaseGeometry,
) -> None:
    """Tree pits, poles and small objects on the outer part of the sidewalk."""
    d = side * (curb + width - 0.45)
    for x in np.arange(s0 + rng.uniform(1.0, 6.0), s1, rng.uniform(7.0, 14.0)):
        xy = path.point_at(x, d)
        if forbid_road.intersects(Point(xy).buffer(0.5)):
            continue
        r = rng.random()
        if r < 0.45:
            _tree(scn, xy, rng, canopy_scale=0.8)
        elif r < 0.75:
            scn.prisms.append(Prism(Point(xy).buffer(0.2, quad_segs=2), CLASS_ID["manmade"], 0.0, float(rng.uniform(3.0, 6.0))))
        else:
            scn.prisms.append(Prism(Point(xy).buffer(0.35, quad_segs=3), CLASS_ID["others"], 0.0, float(rng.uniform(0.6, 1.2))))


def _furnish_median(
    scn: Scenery, road: Road, lo: float, hi: float, rng: np.random.Generator, forbid_road: BaseGeometry, rmap: RoadMap
) -> None:
    """A greenbelt (hedges and trees) or a line of jersey barriers along the median."""
    half = 0.5 * road.forward.median_width
    path = road.centerline
    if rng.random() < 0.7:
        poly = band(path, -min(half - 0.4, 0.6), min(half - 0.4, 0.6), lo, hi).intersection(rmap.median)
        if not poly.is_empty:
            scn.prisms.append(Prism(poly, CLASS_ID["vegetation"], 0.0, float(rng.uniform(0.8, 1.5))))
        for x in np.arange(lo + 3.0, hi, rng.uniform(8.0, 15.0)):
            xy = path.point_at(x, 0.0)
            if rmap.median.contains(Point(xy).buffer(0.4)):
                trunk = shapely.box(xy[0] - 0.25, xy[1] - 0.25, xy[0] + 0.25, xy[1] + 0.25)
                scn.prisms.append(Prism(trunk, CLASS_ID["vegetation"], 0.0, 3.5))
                canopy = Point(xy).buffer(min(half + 0.5, 2.5), quad_segs=6)
                scn.prisms.append(Prism(canopy, CLASS_ID["vegetation"], 3.0, float(rng.uniform(5.0, 7.5))))
    else:
        poly = band(path, -0.3, 0.3, lo, hi).intersection(rmap.median)
        if not poly.is_empty:
            scn.prisms.append(Prism(poly, CLASS_ID["barrier"], 0.0, 0.9))


def _overpass(scn: Scenery, rmap: RoadMap, rng: np.random.Generator, s_range: tuple[float, float], forbid_road: BaseGeometry) -> None:
    """A bridge deck across the whole corridor, well above the ego, on pillars off the road."""
    road = rmap.roads[0]
    s = float(rng.uniform(s_range[0] + 40.0, s_range[1] - 20.0))
    reach = max(road.half_width_left, road.half_width_right) + road.sidewalk_width + 12.0
    width = float(rng.uniform(8.0, 14.0))
    deck = band(Path(road.centerline.polyline(max(s - width / 2, 0.0), s + width / 2)), -reach, reach)
    clearance = float(rng.uniform(4.3, 5.0))
    scn.prisms.append(Prism(deck, CLASS_ID["manmade"], clearance, clearance + 1.2))
    for d in (road.half_width_left + road.sidewalk_width + 1.5, -(road.half_width_right + road.sidewalk_width + 1.5), 0.0):
        if d == 0.0 and rmap.median.is_empty:
            continue
        xy = road.centerline.point_at(s, d)
        pillar = shapely.box(xy[0] - 0.6, xy[1] - 0.6, xy[0] + 0.6, xy[1] + 0.6)
        if not forbid_road.intersects(pillar):
            scn.prisms.append(Prism(pillar, CLASS_ID["manmade"], 0.0, clearance))


def _ramp(scn: Scenery, rmap: RoadMap, rng: np.random.Generator, s_range: tuple[float, float]) -> None:
    road = rmap.roads[0]
    s0 = float(rng.uniform(s_range[0] + 60.0, s_range[0] + 140.0))
    rise, flat = float(rng.uniform(15.0, 25.0)), float(rng.uniform(20.0, 40.0))
    s = (s0, s0 + rise, s0 + rise + flat, s0 + 2 * rise + flat)
    reach = max(road.half_width_left, road.half_width_right) + road.sidewalk_width + 8.0
    area = band(Path(road.centerline.polyline(s[0], s[3])), -reach, reach)
    scn.ramps.append(Ramp(road.centerline, s, float(rng.uniform(0.4, 0.9)), area))
