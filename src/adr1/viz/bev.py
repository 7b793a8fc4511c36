"""Bird's-eye-view pictures of an occupancy grid.

Orientation (every picture in this package): the grid's **x axis (forward) points up** and
its **y axis (left) points left**, so the picture looks the way the ego sees the road from
above with its nose up. For a grid of shape ``(X, Y, Z)`` the raster :func:`bev_image`
returns has ``H = X`` rows and ``W = Y`` columns, one pixel per column of voxels, and::

    image row    r = X - 1 - ix      (row 0 = the largest x, the far front)
    image column c = Y - 1 - iy      (column 0 = the largest y, the far left)

On a matplotlib axis (:func:`draw_frame`) the picture is placed at its metric extent: the
horizontal axis is y in metres *increasing to the left* (the axis is inverted) and the
vertical axis is x in metres increasing upwards; a world point ``(x, y)`` is plotted at
``(y, x)``. All coordinates are in the frame of the grid (for a clip: its anchor frame).

Colours: each column shows its top-most non-free (valid) voxel in the nuScenes-lidarseg
:data:`~adr1.occupancy.classes.PALETTE` colour, **darkened with height**: a voxel at z index
``k`` of ``Z`` levels is drawn at ``1 - HEIGHT_SHADE * k / (Z - 1)`` of its palette colour,
so the ground layer (z index 0) shows the true palette colour and the tallest things (tree
crowns, building tops) the darkest. Columns that are free all the way up are
:data:`FREE_COLOR` (light grey), columns with no valid voxel are hatched dark grey
(:data:`INVALID_COLORS`). Ego voxels are drawn on top: :data:`EGO_COLOR` (magenta) on the
outline of the ego's footprint, a magenta tint inside it, and :data:`EGO_HIT_COLOR`
(yellow) where an ego voxel is also occupied by the world (a collision, a curb or a wall
reaching into the body).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from adr1.occupancy.boxes import rectangle_corners
from adr1.occupancy.classes import CLASS_NAMES, FREE, NUM_CLASSES, PALETTE
from adr1.occupancy.ego import NAVSIM_EGO, EgoSpec
from adr1.occupancy.grid import GridSpec

HEIGHT_SHADE = 0.45
"""Fraction of brightness lost from the lowest (z index 0) to the highest z level."""
FREE_COLOR = np.array([242, 242, 242], dtype=np.uint8)
"""RGB of a column that is free (and valid) all the way up."""
INVALID_COLORS = (np.array([96, 96, 96], dtype=np.uint8), np.array([122, 122, 122], dtype=np.uint8))
"""The two greys of the diagonal hatching of columns with no valid voxel."""
EGO_COLOR = np.array([255, 0, 255], dtype=np.uint8)
"""RGB of the ego footprint's outline (and, blended, of its interior)."""
EGO_HIT_COLOR = np.array([255, 255, 0], dtype=np.uint8)
"""RGB of a column where an ego voxel is also occupied by the world."""
EGO_TINT = 0.55
"""Weight of :data:`EGO_COLOR` inside the ego footprint (the rest is the world below)."""
INVALID_CLASS = 255
"""Value :func:`top_view` gives a column with no valid voxel."""

Trajectory = tuple  # (points, colour, label) or (points, colour, label, ends)
"""``(points float[N, 2 or 3] (x, y[, yaw]) in metres, matplotlib colour, legend label)``,
optionally with a fourth item ``ends``: which end markers to draw (``"both"``, ``"start"``,
``"end"`` or ``"none"``; default ``"both"`` when ``draw_frame(mark_ends=True)``)."""
EGO_POSE_COLOR = (0.55, 0.0, 0.55)
"""Matplotlib colour of the ego footprint outline drawn from a pose (dark magenta)."""


def _check_volume(semantics: np.ndarray, grid: GridSpec, name: str, extra: np.ndarray | None) -> None:
    grid.check_array(np.asarray(semantics), f"bev_image {name}")
    if extra is not None:
        grid.check_array(np.asarray(extra), f"bev_image {name} mask")


def top_view(semantics: np.ndarray, grid: GridSpec, valid: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The top-most non-free valid voxel of every column.

    ``semantics`` uint8[X, Y, Z] class ids, ``valid`` bool[X, Y, Z] (``None`` = all valid).
    Returns ``(cls, level)``, each int[X, Y] in grid index order (not picture order):
    ``cls`` is the class id of the top voxel, :data:`~adr1.occupancy.classes.FREE` for a
    column whose valid voxels are all free, :data:`INVALID_CLASS` for a column with no valid
    voxel; ``level`` is that voxel's z index (-1 for free and invalid columns).
    """
    sem = np.asarray(semantics)
    grid.check_array(sem, "top_view semantics")
    occ = sem != FREE
    col_valid = np.ones(grid.bev_shape, dtype=bool)
    if valid is not None:
        v = np.asarray(valid).astype(bool, copy=False)
        grid.check_array(v, "top_view valid")
        occ &= v
        col_valid = np.any(v, axis=2)
    nz = sem.shape[2]
    has = occ.any(axis=2)
    level = np.where(has, nz - 1 - np.argmax(occ[:, :, ::-1], axis=2), -1)
    cls = np.take_along_axis(sem, np.clip(level, 0, None)[..., None], axis=2)[..., 0].astype(np.int16)
    cls = np.where(has, cls, np.where(col_valid, FREE, INVALID_CLASS))
    return cls, level


def shade_factor(level: np.ndarray | int, nz: int) -> np.ndarray:
    """Brightness factor (0..1] for z index ``level`` of a grid with ``nz`` levels."""
    frac = np.asarray(level, dtype=np.float64) / max(nz - 1, 1)
    return 1.0 - HEIGHT_SHADE * np.clip(frac, 0.0, 1.0)


def shaded_color(cls: int, level: int, nz: int) -> np.ndarray:
    """uint8[3]: the colour :func:`bev_image` gives class ``cls`` topping a column at z index ``level``."""
    return np.round(PALETTE[cls].astype(np.float64) * shade_factor(level, nz)).astype(np.uint8)


def _ego_hits(semantics: np.ndarray, ego: np.ndarray, valid: np.ndarray | None) -> np.ndarray:
    """bool[X, Y]: columns where an ego voxel is also a non-free (valid) world voxel."""
    world = np.asarray(semantics) != FREE
    if valid is not None:
        world &= np.asarray(valid).astype(bool, copy=False)
    return (np.asarray(ego).astype(bool, copy=False) & world).any(axis=2)


def bev_image(
    semantics: np.ndarray,
    grid: GridSpec,
    ego: np.ndarray | None = None,
    valid: np.ndarray | None = None,
) -> np.ndarray:
    """RGB bird's-eye view uint8[X, Y, 3] of one frame (x up, y left; see the module doc).

    ``semantics`` uint8[X, Y, Z] class ids, ``ego`` bool[X, Y, Z] the ego channel,
    ``valid`` bool[X, Y, Z] which voxels are known (``None`` = all). Pixel
    ``[X - 1 - ix, Y - 1 - iy]`` shows grid column ``(ix, iy)``.
    """
    cls, level = top_view(semantics, grid, valid)
    nz = grid.shape[2]
    rgb = np.empty((*cls.shape, 3), dtype=np.uint8)
    obj = (cls != FREE) & (cls != INVALID_CLASS)
    shade = shade_factor(level, nz)[..., None]
    safe_cls = np.where(obj, cls, 0)
    rgb[:] = np.round(PALETTE[safe_cls].astype(np.float32) * shade.astype(np.float32)).astype(np.uint8)
    rgb[cls == FREE] = FREE_COLOR
    inv = cls == INVALID_CLASS
    if inv.any():
        # Diagonal hatching in picture space (stripes 2 pixels wide, period 4).
        r = (cls.shape[0] - 1 - np.arange(cls.shape[0]))[:, None]
        c = (cls.shape[1] - 1 - np.arange(cls.shape[1]))[None, :]
        stripe = ((r + c) // 2) % 2 == 0
        rgb[inv & stripe] = INVALID_COLORS[0]
        rgb[inv & ~stripe] = INVALID_COLORS[1]
    if ego is not None:
        e = np.asarray(ego).astype(bool, copy=False)
        grid.check_array(e, "bev_image ego")
        ego_col = e.any(axis=2)
        if ego_col.any():
            hit = _ego_hits(semantics, e, valid)
            pad = np.pad(ego_col, 1, constant_values=False)
            interior = ego_col & pad[:-2, 1:-1] & pad[2:, 1:-1] & pad[1:-1, :-2] & pad[1:-1, 2:]
            edge = ego_col & ~interior
            tint = interior & ~hit
            rgb[tint] = np.round(EGO_TINT * EGO_COLOR + (1.0 - EGO_TINT) * rgb[tint]).astype(np.uint8)
            rgb[edge & ~hit] = EGO_COLOR
            rgb[hit] = EGO_HIT_COLOR
    return np.ascontiguousarray(rgb[::-1, ::-1])


def classes_in_view(semantics: np.ndarray, grid: GridSpec, valid: np.ndarray | None = None) -> list[int]:
    """Sorted class ids (excluding free) that top at least one column of the picture."""
    cls, _ = top_view(semantics, grid, valid)
    ids = np.unique(cls)
    return [int(i) for i in ids if i < NUM_CLASSES and i != FREE]


def bev_extent(grid: GridSpec) -> tuple[float, float, float, float]:
    """``imshow`` extent ``(left, right, bottom, top)`` = ``(y_max, y_min, x_min, x_max)`` in metres."""
    lo, hi = grid.range_min, grid.range_max
    return (hi[1], lo[1], lo[0], hi[0])


def zoom_to_points(ax: Any, points: np.ndarray, grid: GridSpec, margin: float = 6.0, min_half: float = 12.0) -> None:
    """Limit a :func:`draw_frame` axis (x up, y left) to the square around ``points``.

    ``points`` float[N, 2] ``(x, y)`` in metres of the grid's frame; the square is centred
    on their bounding box, its half side the larger of ``min_half`` and half the box's
    longer side plus ``margin`` (m), and it is clipped to the grid's range.
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if pts.shape[0] == 0 or not np.isfinite(pts).all():
        raise ValueError(f"zoom_to_points: need finite (x, y) points, got {pts.shape[0]} points")
    centre = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
    half = max(min_half, 0.5 * float(np.max(pts.max(axis=0) - pts.min(axis=0))) + margin)
    lo, hi = grid.range_min, grid.range_max
    ax.set_xlim(min(centre[1] + half, hi[1]), max(centre[1] - half, lo[1]))
    ax.set_ylim(max(centre[0] - half, lo[0]), min(centre[0] + half, hi[0]))


def _rgb01(c: np.ndarray, scale: float = 1.0) -> tuple[float, float, float]:
    return tuple(float(v) for v in np.clip(np.asarray(c, dtype=np.float64) * scale / 255.0, 0.0, 1.0))  # type: ignore[return-value]


def _outline(ax: Any, corners: np.ndarray, color: Any, lw: float, heading: bool = True, zorder: float = 4) -> None:
    """Closed footprint outline (corners float[4, 2] in x, y metres, front-left first) plus a nose tick."""
    closed = np.vstack([corners, corners[:1]])
    ax.plot(closed[:, 1], closed[:, 0], color=color, lw=lw, zorder=zorder, solid_joinstyle="miter")
    if heading:
        front_mid = 0.5 * (corners[0] + corners[3])
        centre = corners.mean(axis=0)
        ax.plot([centre[1], front_mid[1]], [centre[0], front_mid[0]], color=color, lw=lw, zorder=zorder)


def draw_frame(
    ax: Any,
    semantics: np.ndarray,
    grid: GridSpec,
    ego: np.ndarray | None = None,
    agents: Any = None,
    trajectories: Sequence[Trajectory] | None = None,
    ego_pose: np.ndarray | Sequence[float] | None = None,
    title: str | None = None,
    *,
    valid: np.ndarray | None = None,
    mark_ends: bool = True,
    legend: bool = True,
    legend_classes: Sequence[int] | None = None,
    route: np.ndarray | None = None,
    ego_spec: EgoSpec = NAVSIM_EGO,
    legend_ncol: int = 4,
) -> Any:
    """Draw one frame on a matplotlib axis, x up and y left, in metres of the grid's frame.

    * the :func:`bev_image` of ``semantics`` uint8[X, Y, Z] (with ``ego`` bool[X, Y, Z] and
      ``valid`` bool[X, Y, Z]) at its metric extent;
    * ``agents`` (an :class:`~adr1.data.clip.AgentTable` holding the rows of this frame):
      box outlines with a nose tick, in a darkened colour of their class;
    * ``ego_pose`` ``(x, y, yaw)`` of the rear-axle centre (m, rad): the ``ego_spec``
      footprint outlined in dark magenta, with a nose tick;
    * ``trajectories``: ``(points float[N, 2|3] (x, y[, yaw]) m, colour, label)`` polylines
      with a dot per pose; with ``mark_ends`` the first pose gets a green and the last a red
      marker (as in the paper's counterfactual figures; a fourth tuple item ``"start"``,
      ``"end"`` or ``"none"`` limits that for one polyline);
    * ``route`` float[N, 2]: the route centreline, thin and dashed;
    * a legend (below the axis) of the classes in view (or ``legend_classes``), the ego and
      the trajectories.

    Returns the legend (or ``None``).
    """
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    img = bev_image(semantics, grid, ego=ego, valid=valid)
    extent = bev_extent(grid)
    ax.imshow(img, extent=extent, origin="upper", interpolation="nearest", zorder=0)
    ax.set_xlim(extent[0], extent[1])  # y_max on the left: y points left
    ax.set_ylim(extent[2], extent[3])  # x up
    ax.set_aspect("equal")
    ax.set_xlabel("y [m] (left +)")
    ax.set_ylabel("x [m] (forward +)")
    ax.tick_params(labelsize=8)

    handles: list[Any] = []
    if route is not None and len(route) > 1:
        r = np.asarray(route, dtype=np.float64)
        ax.plot(r[:, 1], r[:, 0], color=(0.35, 0.35, 0.35), lw=0.9, ls="--", zorder=2)
        handles.append(Line2D([], [], color=(0.35, 0.35, 0.35), lw=0.9, ls="--", label="route"))

    if agents is not None and len(agents):
        corners = rectangle_corners(
            np.asarray(agents.center)[:, 0],
            np.asarray(agents.center)[:, 1],
            np.asarray(agents.yaw),
            np.asarray(agents.size)[:, 0],
            np.asarray(agents.size)[:, 1],
        )
        for n in range(corners.shape[0]):
            cid = int(agents.cls[n])
            colour = _rgb01(PALETTE[cid if 0 <= cid < NUM_CLASSES else 0], 0.55)
            _outline(ax, corners[n], colour, lw=1.1, zorder=3)
        handles.append(Line2D([], [], color=(0.2, 0.2, 0.2), lw=1.1, label="agent boxes"))

    if ego_pose is not None:
        pose = np.asarray(ego_pose, dtype=np.float64).reshape(3)
        _outline(ax, ego_spec.footprint_corners(pose), EGO_POSE_COLOR, lw=1.6, zorder=5)

    if ego is not None or ego_pose is not None:
        handles.append(Patch(facecolor=_rgb01(EGO_COLOR), edgecolor=EGO_POSE_COLOR, label="ego"))
    if ego is not None and _ego_hits(semantics, ego, valid).any():
        handles.append(Patch(facecolor=_rgb01(EGO_HIT_COLOR), edgecolor="0.3", label="ego ∩ world"))

    ends = False
    for item in trajectories or ():
        points, colour, label = item[:3]
        which = item[3] if len(item) > 3 else "both"
        if which not in ("both", "start", "end", "none"):
            raise ValueError(f"trajectory {label!r}: ends must be both, start, end or none, got {which!r}")
        p = np.asarray(points, dtype=np.float64)
        if p.ndim != 2 or p.shape[0] == 0 or p.shape[1] < 2:
            continue
        ax.plot(p[:, 1], p[:, 0], "-o", color=colour, lw=1.6, ms=3.0, zorder=6)
        handles.append(Line2D([], [], color=colour, lw=1.6, marker="o", ms=3.0, label=label))
        if mark_ends and which in ("both", "start"):
            ax.plot(p[0, 1], p[0, 0], "o", color="limegreen", mec="k", mew=0.6, ms=6, zorder=7)
            ends = True
        if mark_ends and which in ("both", "end"):
            ax.plot(p[-1, 1], p[-1, 0], "o", color="red", mec="k", mew=0.6, ms=6, zorder=7)
            ends = True
    if ends:
        handles.append(Line2D([], [], ls="", marker="o", color="limegreen", mec="k", ms=6, label="start"))
        handles.append(Line2D([], [], ls="", marker="o", color="red", mec="k", ms=6, label="end"))

    if title:
        ax.set_title(title, fontsize=10)

    if not legend:
        return None
    top, _ = top_view(semantics, grid, valid)
    present = np.unique(top)
    ids = list(legend_classes) if legend_classes is not None else [int(i) for i in present if i < NUM_CLASSES and i != FREE]
    class_handles = [Patch(facecolor=_rgb01(PALETTE[i]), edgecolor="0.4", label=CLASS_NAMES[i]) for i in ids if i != FREE]
    class_handles.append(Patch(facecolor=_rgb01(FREE_COLOR), edgecolor="0.4", label="free"))
    if INVALID_CLASS in present:
        class_handles.append(Patch(facecolor=_rgb01(INVALID_COLORS[0]), edgecolor="0.4", label="unknown"))
    return ax.legend(
        handles=class_handles + handles,
        loc="upper center",
        bbox_to_anchor=(0.5, -0.1),
        ncol=legend_ncol,
        fontsize=7,
        frameon=False,
        handlelength=1.4,
        columnspacing=1.0,
    )
