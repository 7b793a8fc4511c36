"""Rendering the procedural world into a clip's anchor-frame voxel grid.

The static world (ground layers, ramps, prisms) is rendered once per clip, since every
frame of a clip shares the anchor frame; agents and the ego are added per frame. Heights:
the flat road top is ``FLAT_GROUND_TOP_Z`` (-0.6 m); a column's surface voxels run from the
level containing the road top (plus any ramp rise) up to the level containing its own top
(a raised sidewalk covers one more Occ3D level), one voxel thick like Occ3D.
"""

from __future__ import annotations

import numpy as np
import shapely

from adr1.occupancy.boxes import box_columns, box_z_range, level_mask, point_columns, surface_level, voxel_top
from adr1.occupancy.classes import FREE
from adr1.occupancy.ego import FLAT_GROUND_TOP_Z
from adr1.occupancy.grid import GridSpec
from adr1.world.scenery import Scenery


def anchor_to_world(pose: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Points float[..., 2] from the anchor frame of rear-axle ``pose`` (x, y, yaw) into the world."""
    c, s = np.cos(pose[2]), np.sin(pose[2])
    return np.stack([pose[0] + c * xy[..., 0] - s * xy[..., 1], pose[1] + s * xy[..., 0] + c * xy[..., 1]], axis=-1)


def world_to_anchor(pose: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Points float[..., 2] from the world into the anchor frame of ``pose``."""
    c, s = np.cos(pose[2]), np.sin(pose[2])
    dx, dy = xy[..., 0] - pose[0], xy[..., 1] - pose[1]
    return np.stack([c * dx + s * dy, -s * dx + c * dy], axis=-1)


def render_static(scenery: Scenery, grid: GridSpec, anchor: np.ndarray, tree: shapely.STRtree | None = None) -> np.ndarray:
    """The static world uint8[X, Y, Z] in the anchor frame of world pose ``anchor``."""
    cx, cy = grid.xy_centers()
    world = anchor_to_world(anchor, np.stack([cx, cy], axis=-1)).reshape(-1, 2)
    wx, wy = world[:, 0], world[:, 1]
    n_cols = wx.size
    ground_cls = np.full(n_cols, FREE, dtype=np.uint8)
    raise_m = np.zeros(n_cols)
    for layer in scenery.ground:
        inside = shapely.contains_xy(layer.polygon, wx, wy)
        ground_cls[inside] = layer.cls
        raise_m[inside] = layer.raise_m
    rise = scenery.ground_rise(world) if scenery.ramps else np.zeros(n_cols)
    road_top = FLAT_GROUND_TOP_Z + rise
    top = road_top + raise_m
    k_lo = surface_level(grid, road_top)
    k_hi = surface_level(grid, top)
    levels = np.arange(grid.shape[2])
    surface = (levels[None, :] >= k_lo[:, None]) & (levels[None, :] <= k_hi[:, None]) & (ground_cls[:, None] != FREE)
    sem = np.where(surface, ground_cls[:, None], FREE).astype(np.uint8)
    if scenery.prisms:
        tree = tree if tree is not None else shapely.STRtree([p.polygon for p in scenery.prisms])
        view = shapely.Polygon(
            anchor_to_world(
                anchor,
                np.array(
                    [
                        [grid.range_min[0], grid.range_min[1]],
                        [grid.range_max[0], grid.range_min[1]],
                        [grid.range_max[0], grid.range_max[1]],
                        [grid.range_min[0], grid.range_max[1]],
                    ]
                ),
            )
        )
        cols = np.arange(n_cols)
        for k in tree.query(view, predicate="intersects"):
            prism = scenery.prisms[int(k)]
            x0, y0, x1, y1 = prism.polygon.bounds
            near = cols[(wx >= x0) & (wx <= x1) & (wy >= y0) & (wy <= y1)]
            if near.size:
                near = near[shapely.contains_xy(prism.polygon, wx[near], wy[near])]
            if near.size == 0:
                near = _centroid_column(prism.polygon, grid, anchor)
                if near.size == 0:
                    continue
            base = top[near]
            bottom = np.maximum(voxel_top(grid, base), base + prism.z_bottom)
            fill = level_mask(grid, bottom, base + prism.z_top)
            block = sem[near]
            block[fill] = prism.cls
            sem[near] = block
    return sem.reshape(grid.shape)


def _centroid_column(polygon: shapely.Geometry, grid: GridSpec, anchor: np.ndarray) -> np.ndarray:
    """Flat index of the column holding a polygon's centroid (none outside the grid): small solids never vanish."""
    c = world_to_anchor(anchor, np.array(polygon.centroid.coords[:1]))
    inside, i, j = point_columns(grid, c[:, 0], c[:, 1])
    return (i * grid.shape[1] + j)[inside]


def render_agents(
    semantics: np.ndarray,
    instances: np.ndarray,
    grid: GridSpec,
    centers: np.ndarray,
    sizes: np.ndarray,
    yaws: np.ndarray,
    classes: np.ndarray,
    ids: np.ndarray,
) -> None:
    """Write agent boxes (anchor frame, metres) into one frame's semantics and instance ids, in place.

    Agents stand on the ground: a box fills the levels above the voxel holding its bottom.
    """
    for c, size, yaw, cls, aid in zip(centers, sizes, yaws, classes, ids):
        ix, iy = box_columns(grid, float(c[0]), float(c[1]), float(yaw), float(size[0]), float(size[1]))
        k0, k1 = box_z_range(grid, float(voxel_top(grid, c[2] - 0.5 * size[2])), float(c[2] + 0.5 * size[2]))
        if ix.size == 0 or k1 <= k0:
            continue
        semantics[ix[:, None], iy[:, None], np.arange(k0, k1)[None, :]] = cls
        instances[ix[:, None], iy[:, None], np.arange(k0, k1)[None, :]] = aid
