"""What turns an imported Occ3D window into a :class:`~adr1.data.clip.Scenario`: map, true futures, static objects, expert.

Windows. A window anchored at keyframe ``a`` (t) reads keyframes ``a - H + 1 .. a + F`` for
its clip (history t - 1.5 s .. t and the F = 6 future frames the world model forecasts, to
t + 3 s) and, to be a scenario, ``a + 1 .. a + 8`` for the scoring truth (NAVSIM's 8 poses at
0.5 s, to t + 4 s). So a scenario needs :data:`SCENARIO_KEYFRAMES` keyframes after its anchor;
a window whose scene ends sooner stays a clip. The clip of a scenario is exactly the clip the
window would give on its own: the extra keyframes feed only the scenario's fields.

Everything below is in the anchor frame (the ego frame at t: x forward, y left, metres;
yaw radians counter-clockwise from +x):

* ``expert_trajectory``: the scene's ego poses at keyframes ``a + 1 .. a + 8``
  (:func:`expert_trajectory`).
* ``drivable``: the union, over keyframes ``a - H + 1 .. a + 8``, of each frame's drivable
  columns (:func:`drivable_columns`: columns holding a ``driveable_surface`` voxel, plus
  enclosed holes made only of what stands on a road) polygonised cell by cell in that
  frame's own ego frame (:func:`columns_geometry`) and moved into the anchor frame by the
  planar part of its pose (:func:`window_drivable`), cut to the grid's x/y range plus
  :data:`MAP_MARGIN_M`. The map is static, so every frame of the window is an observation of
  it; it reaches further than the anchor frame's ±40 m ahead of a fast ego.
* ``lanes`` and ``lane_centerlines``: none. Occ3D holds no lanes (they are in nuScenes' map
  expansion, which the import does not read); a lane made from the ego's own path would hand
  the privileged planner the future and change no score (with one lane PDM's off-lane test
  reduces to its off-road test, which is what it does with none).
* ``agent_futures``: the window's agent tracks (DBSCAN or nuScenes boxes, as for the clip)
  at keyframes ``a .. a + 8``, brought to 10 Hz steps 0..40 (:func:`keyframe_futures`).
* ``static_objects``: boxes of the barrier and traffic-cone voxels of the anchor frame
  (:func:`static_objects`), the classes nuScenes annotates as boxes among the static ones.

The route (EP's progress line and the rule-based planner's path) stays the clip's: the past
path and straight ahead (:func:`adr1.occ3d.reader.past_route`), never the future.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import shapely
from scipy import ndimage
from shapely import affinity

from adr1.data.clip import FRAME_DT, PLAN_POSES, SIM_DT
from adr1.occupancy.agents import AgentRow, AgentTable
from adr1.occupancy.classes import CLASS_ID, DYNAMIC, FREE, class_mask
from adr1.occupancy.components import connected_components
from adr1.occupancy.grid import GridSpec
from adr1.occupancy.instances import oriented_box
from adr1.occupancy.warp import matrix_to_pose, wrap_angle

SCENARIO_KEYFRAMES = PLAN_POSES
"""Keyframes after the anchor a scenario needs: 8 at 0.5 s, the expert's 4 s."""
STEPS_PER_KEYFRAME = round(FRAME_DT / SIM_DT)
"""10 Hz scoring steps per keyframe (5)."""
MAP_MARGIN_M = 20.0
"""Metres beyond the grid's x/y range kept of the drivable area (as the procedural world keeps of its map)."""
STATIC_OBJECT_CLASSES: tuple[int, ...] = (CLASS_ID["barrier"], CLASS_ID["traffic_cone"])
"""Classes whose voxels become static-object boxes."""
ON_ROAD = class_mask(DYNAMIC | set(STATIC_OBJECT_CLASSES) | {FREE})
"""bool[18]: classes that may stand on a road: a hole in it made only of these columns is filled."""
_DRIVABLE_ID = CLASS_ID["driveable_surface"]


def drivable_columns(semantics: np.ndarray) -> np.ndarray:
    """bool[X, Y]: the drivable columns of one frame uint8[X, Y, Z] in its own grid.

    A column is drivable when it holds a ``driveable_surface`` voxel at any height, or when it
    lies in a hole of those columns — a 4-connected group of other columns that touches
    neither the grid's edge nor a column holding anything but free, agents, barriers and
    cones (:data:`ON_ROAD`). That fills the road under vehicles, under the ego (which Occ3D
    leaves unlabelled) and under cones and barriers, which the scorer sees as objects instead,
    while a traffic island, a curb or a pole stays a hole.
    """
    road = (semantics == _DRIVABLE_ID).any(axis=2)
    on_road = ON_ROAD[semantics].all(axis=2)
    labels, _ = ndimage.label(~road)
    edge = np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]])
    blocked = np.concatenate([edge, labels[~road & ~on_road]])
    return road | (~road & ~np.isin(labels, blocked))


def columns_geometry(mask: np.ndarray, grid: GridSpec) -> shapely.Geometry:
    """The union of the cells of ``mask`` bool[X, Y] as polygons in ``grid``'s x/y frame (m); empty for no cell.

    Exact: every cell is the square ``[edge_i, edge_i+1] x [edge_j, edge_j+1]``, merged by rows
    into runs before the union.
    """
    padded = np.pad(mask.astype(np.int8), ((0, 0), (1, 1)))
    step = np.diff(padded, axis=1)
    rows, starts = np.nonzero(step == 1)
    _, ends = np.nonzero(step == -1)
    if rows.size == 0:
        return shapely.Polygon()
    ex, ey = grid.edges(0), grid.edges(1)
    return shapely.union_all(shapely.box(ex[rows], ey[starts], ex[rows + 1], ey[ends]))


def frame_drivable(semantics: np.ndarray, grid: GridSpec) -> shapely.Geometry:
    """The drivable area of one frame uint8[X, Y, Z] as a shapely geometry in its own ego frame (m)."""
    return columns_geometry(drivable_columns(semantics), grid)


def window_drivable(frames: Sequence[shapely.Geometry], anchor_from_frames: np.ndarray, grid: GridSpec) -> shapely.Geometry:
    """The union of per-frame drivable areas moved into the anchor frame, cut to the grid's x/y range + :data:`MAP_MARGIN_M`.

    ``frames[k]`` is in the ego frame of pose ``anchor_from_frames[k]`` float[K, 4, 4]; each is
    moved by the pose's planar part (its ground plane projected onto the anchor's x/y plane).
    """
    moved = [
        affinity.affine_transform(geom, [m[0, 0], m[0, 1], m[1, 0], m[1, 1], m[0, 3], m[1, 3]])
        for geom, m in zip(frames, np.asarray(anchor_from_frames, dtype=np.float64))
    ]
    lo, hi = np.array(grid.range_min[:2]) - MAP_MARGIN_M, np.array(grid.range_max[:2]) + MAP_MARGIN_M
    return shapely.make_valid(shapely.union_all(moved).intersection(shapely.box(lo[0], lo[1], hi[0], hi[1])))


def expert_trajectory(anchor_from_scene: np.ndarray, anchor: int) -> np.ndarray:
    """float32[8, 3]: the scene's ego poses ``(x, y, yaw)`` at keyframes ``anchor + 1 .. anchor + 8`` in the anchor frame.

    ``anchor_from_scene`` float[N, 4, 4] holds every pose of the scene in the anchor frame;
    a scene that ends sooner raises ``ValueError``.
    """
    end = anchor + SCENARIO_KEYFRAMES + 1
    if end > len(anchor_from_scene):
        raise ValueError(f"expert_trajectory: the scene has {len(anchor_from_scene)} keyframes; an expert anchored at {anchor} needs {end}")
    return matrix_to_pose(anchor_from_scene[anchor + 1 : end]).astype(np.float32)


def keyframe_futures(agents: AgentTable, now: int) -> AgentTable:
    """The agents of keyframes ``now .. now + 8`` (clip frame indices) at 10 Hz steps 0..40 (``frame`` = step, 0 = t).

    Per track (``id``): a step between two consecutive keyframes where the track is seen is the
    linear interpolation of the two boxes (centre, size, yaw along the shorter arc, velocity);
    a step nearer to a keyframe where the track is seen than to the next or previous one
    (2 of the 4 steps on each side) where it is not is that box moved at its velocity; any
    other step has no row (the track is unseen there).
    """
    k = STEPS_PER_KEYFRAME
    rows: list[AgentRow] = []
    window = (agents.frame >= now) & (agents.frame <= now + SCENARIO_KEYFRAMES)
    for ident in np.unique(agents.id[window]):
        track = agents.select(window & (agents.id == ident))
        at = {int(f) - now: i for i, f in enumerate(track.frame)}
        for step in range(SCENARIO_KEYFRAMES * k + 1):
            j, r = divmod(step, k)
            if j in at and (r == 0 or j + 1 in at):
                a, b = at[j], at.get(j + 1, at[j])
                u = r / k
                rows.append(
                    (
                        step,
                        int(ident),
                        int(track.cls[a]),
                        (1 - u) * track.center[a] + u * track.center[b],
                        (1 - u) * track.size[a] + u * track.size[b],
                        float(wrap_angle(track.yaw[a] + u * wrap_angle(track.yaw[b] - track.yaw[a]))),
                        (1 - u) * track.velocity[a] + u * track.velocity[b],
                    )
                )
                continue
            near, dt = (j, r * SIM_DT) if 2 * r < k else (j + 1, (r - k) * SIM_DT)
            if near in at:
                i = at[near]
                center = track.center[i].astype(np.float64).copy()
                center[:2] += dt * track.velocity[i]
                rows.append((step, int(ident), int(track.cls[i]), center, track.size[i], float(track.yaw[i]), track.velocity[i]))
    return AgentTable.from_rows(rows)


def static_objects(semantics: np.ndarray, grid: GridSpec) -> AgentTable:
    """Boxes (``frame`` 0, ids -1, -2, ...) of the connected barrier and traffic-cone voxels of one frame uint8[X, Y, Z].

    One box per 26-connected component of one class, oriented by PCA of its columns and
    spanning its voxels (:func:`adr1.occupancy.instances.oriented_box`), velocity 0.
    """
    rows: list[AgentRow] = []
    for cls in STATIC_OBJECT_CLASSES:
        labels, count = connected_components(semantics == cls)
        if count == 0:
            continue
        ix, iy, iz = np.nonzero(labels)
        label = labels[ix, iy, iz]
        order = np.argsort(label, kind="stable")
        bounds = np.cumsum(np.bincount(label, minlength=count + 1)[1:])[:-1]
        for member in np.split(order, bounds):
            centre, size, yaw = oriented_box(grid, (ix[member], iy[member], iz[member]))
            rows.append((0, -(len(rows) + 1), cls, centre, size, yaw, np.zeros(2)))
    return AgentTable.from_rows(rows)
