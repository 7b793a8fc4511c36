"""Pictures comparing planner trajectories on one scenario's true future (PNG and GIF).

One map panel (x forward up, y left left, metres, the scenario's anchor frame; see
:mod:`adr1.viz.bev`) shows the clip's occupancy at one frame of the true future, the true
boxes at that time (:func:`true_boxes`: ``Scenario.agent_futures`` and the
``static_objects``), the route (dashed), the expert trajectory (grey, with its footprints)
and each plan as a coloured polyline from the current pose (the origin) through its 8
poses. Every pose carries a thin ego footprint (:data:`~adr1.occupancy.NAVSIM_EGO`) in
its trajectory's colour; the footprint at the shown frame's time is bold and tinted. A
plan's first failure (:func:`plan_failure`: an at-fault collision of the PDM scorer, or
a footprint corner leaving the drivable area) is its footprint at that 10 Hz state,
dashed, with a black cross at its centre, and is named in the legend.

Frames are clip frames at 2 Hz: frame ``history - 1`` is t, frame ``history - 1 + j`` is
t + 0.5·j s (the last, ``num_frames - 1``, is t + 3 s). Plans reach t + 4 s, beyond the
clip's occupancy, so their last two poses are drawn but never shown as "current".
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from adr1.data.clip import FRAME_DT, PLAN_POSES, SIM_DT, AgentTable, Scenario
from adr1.occupancy.ego import NAVSIM_EGO
from adr1.planning.interface import check_trajectories
from adr1.planning.pdm import score_scene
from adr1.planning.scene import PDMScene
from adr1.planning.tracking import track_trajectories
from adr1.viz.bev import classes_in_view, draw_frame, zoom_to_points
from adr1.viz.clip_views import DPI, figure_to_array, save_figure_png, write_gif

PLAN_COLORS: tuple[tuple[float, float, float], ...] = (
    (0.85, 0.10, 0.10),  # red
    (0.05, 0.15, 0.75),  # dark blue
    (1.00, 0.55, 0.0),  # orange
    (0.10, 0.10, 0.10),  # black
    (0.55, 0.15, 0.70),  # purple
    (1.00, 0.90, 0.10),  # yellow
    (0.0, 0.45, 0.20),  # dark green
    (0.55, 0.30, 0.05),  # brown
)
"""Plan colours in order of the ``plans`` mapping, chosen to stand out on the nuScenes palette
(turquoise road, purple sidewalk, greens); a picture holds at most this many plans."""
EXPERT_COLOR = (0.5, 0.5, 0.5)
FIGURE_INCHES = (7.6, 9.6)
"""(width, height) of a plan-comparison figure: a square map, title above, legend below."""
_MAP_RECT_IN = (0.9, 2.35, 6.4)  # left, bottom, edge of the square map axis, inches
STEPS_PER_FRAME = round(FRAME_DT / SIM_DT)
"""10 Hz states per 2 Hz clip frame (5)."""


@dataclass(frozen=True)
class PlanFailure:
    """A plan's first failure against the true future.

    ``kind`` is ``"collision"`` (the PDM scorer's first at-fault contact) or ``"off-road"``
    (the first 10 Hz state with a footprint corner outside the drivable area); ``step`` is
    that state (0..40 at 10 Hz, 0 = t), ``pose`` its rear-axle ``(x, y, yaw)`` (m, rad).
    """

    kind: str
    step: int
    pose: np.ndarray

    @property
    def time(self) -> float:
        """Seconds after t."""
        return self.step * SIM_DT

    def describe(self) -> str:
        """``collision t+1.3 s``."""
        return f"{self.kind} t+{self.time:.1f} s"


def check_plans(plans: Mapping[str, Any]) -> dict[str, np.ndarray]:
    """``plans`` as ``{label: float64[8, 3]}``; raises ``ValueError`` naming the bad plan."""
    if not isinstance(plans, Mapping) or not plans:
        raise ValueError("plan comparison: give at least one plan as {label: float[8, 3] poses}")
    if len(plans) > len(PLAN_COLORS):
        raise ValueError(f"plan comparison: {len(plans)} plans, at most {len(PLAN_COLORS)} can be told apart in one picture")
    out: dict[str, np.ndarray] = {}
    for label, plan in plans.items():
        if not isinstance(label, str) or not label:
            raise ValueError(f"plan comparison: plan labels must be non-empty strings, got {label!r}")
        shape = np.shape(plan)
        if len(shape) != 2:
            raise ValueError(f"plan {label!r}: must be float[{PLAN_POSES}, 3] poses (x, y, yaw) in the anchor frame, got shape {shape}")
        out[label] = check_trajectories(plan, f"plan {label!r}")[0]
    return out


def plan_failure(scenario: Scenario, plans: Mapping[str, Any]) -> dict[str, PlanFailure | None]:
    """Each plan's first failure against ``scenario``'s true future (``None`` = none in 4 s)."""
    import shapely

    checked = check_plans(plans)
    batch = np.stack(list(checked.values()))
    scene = PDMScene.from_scenario(scenario)
    # EP is not used here, so any reference progress will do.
    collision_step = score_scene(scene, batch, reference_progress=0.0).collision_step
    states = track_trajectories(batch, scene.ego_speed, scene.ego_accel)
    corners = NAVSIM_EGO.footprint_corners(states.poses)
    off = ~shapely.contains_xy(scene.drivable, corners[..., 0], corners[..., 1]).all(axis=-1)
    out: dict[str, PlanFailure | None] = {}
    for b, label in enumerate(checked):
        events = []
        if collision_step[b] >= 0:
            events.append((int(collision_step[b]), "collision"))
        if off[b].any():
            events.append((int(np.argmax(off[b])), "off-road"))
        if events:
            step, kind = min(events)
            out[label] = PlanFailure(kind=kind, step=step, pose=states.poses[b, step].copy())
        else:
            out[label] = None
    return out


def true_boxes(scenario: Scenario, step: int) -> AgentTable:
    """The true boxes at 10 Hz ``step`` (0 = t): the agents' futures at that step and every static object."""
    moving, statics = scenario.agent_futures.at_frame(step), scenario.static_objects
    return AgentTable(**{f: np.concatenate([getattr(moving, f), getattr(statics, f)]) for f in AgentTable.FIELDS})


def _frame_for(scenario: Scenario, failure: PlanFailure | None) -> int:
    """The default frame: the first clip frame at or after the failure, else the last frame."""
    clip = scenario.clip
    last = clip.num_frames - 1
    if failure is None:
        return last
    return min(clip.history - 1 + math.ceil(failure.step / STEPS_PER_FRAME), last)


def _check_frame(scenario: Scenario, frame: int) -> int:
    clip = scenario.clip
    lo, hi = clip.history - 1, clip.num_frames - 1
    if isinstance(frame, bool) or not isinstance(frame, (int, np.integer)) or not lo <= int(frame) <= hi:
        raise ValueError(
            f"scenario {clip.id}: frame must be a clip frame index {lo} (t) .. {hi} (t+{(hi - lo) * FRAME_DT:.1f} s), got {frame!r}"
        )
    return int(frame)


def _with_origin(poses: np.ndarray) -> np.ndarray:
    """float[9, 3]: the current pose (the origin) followed by the 8 plan poses."""
    return np.concatenate([np.zeros((1, 3)), poses], axis=0)


def _outline(
    ax: Any, pose: np.ndarray, colour: Any, lw: float, alpha: float = 1.0, ls: str = "-", fill: float = 0.0, zorder: float = 5
) -> None:
    """The ego footprint at rear-axle ``pose`` (x, y, yaw); bold outlines get a white halo and a ``fill`` tint."""
    from matplotlib import patheffects

    corners = NAVSIM_EGO.footprint_corners(pose)
    loop = np.vstack([corners, corners[:1]])
    halo = [patheffects.Stroke(linewidth=lw + 1.4, foreground="white"), patheffects.Normal()] if lw >= 1.5 else None
    ax.plot(loop[:, 1], loop[:, 0], color=colour, lw=lw, alpha=alpha, ls=ls, zorder=zorder, path_effects=halo)
    if fill:
        ax.fill(loop[:, 1], loop[:, 0], color=colour, alpha=fill, lw=0, zorder=zorder - 0.5)


def _draw(
    ax: Any,
    scenario: Scenario,
    plans: dict[str, np.ndarray],
    failures: Mapping[str, PlanFailure | None],
    frame: int,
    title: str,
    legend_classes: list[int] | None,
) -> None:
    """Draw the comparison at clip ``frame`` on a map axis (legend: ``legend_classes``, default those in view)."""
    from matplotlib.collections import LineCollection
    from matplotlib.lines import Line2D

    clip = scenario.clip
    j = frame - (clip.history - 1)  # 0.5 s steps after t; pose j - 1 of a plan is at that time
    expert = np.asarray(scenario.expert_trajectory, dtype=np.float64)
    labels = {
        label: label if failures[label] is None else f"{label} — {failures[label].describe()}"  # type: ignore[union-attr]
        for label in plans
    }
    trajectories = [(_with_origin(expert), EXPERT_COLOR, "expert (logged)")]
    trajectories += [(_with_origin(p), PLAN_COLORS[n], labels[label]) for n, (label, p) in enumerate(plans.items())]
    legend = draw_frame(
        ax,
        clip.semantics[frame],
        clip.grid,
        valid=clip.valid[frame],
        agents=true_boxes(scenario, j * STEPS_PER_FRAME),
        trajectories=trajectories,
        route=clip.route,
        mark_ends=False,
        legend_classes=legend_classes,
        legend_ncol=3,
    )
    drawn = [(EXPERT_COLOR, expert, None)] + [(PLAN_COLORS[n], p, failures[label]) for n, (label, p) in enumerate(plans.items())]
    thin = [np.vstack([c, c[:1]])[:, ::-1] for _, poses, _ in drawn for c in NAVSIM_EGO.footprint_corners(poses)]
    ax.add_collection(
        LineCollection(thin, colors=[colour for colour, poses, _ in drawn for _ in poses], linewidths=0.6, alpha=0.4, zorder=4)
    )
    for colour, poses, failure in drawn:
        _outline(ax, _with_origin(poses)[j], colour, lw=2.2, fill=0.18, zorder=7)
        if failure is not None:
            _outline(ax, failure.pose, colour, lw=2.0, ls="--", zorder=8)
            centre = NAVSIM_EGO.box_centers(failure.pose)
            ax.plot(centre[1], centre[0], marker="x", color="k", ms=9, mew=2.4, zorder=9)
    extra = [Line2D([], [], color="0.2", lw=2.2, label=f"ego at t+{j * FRAME_DT:.1f} s (thin: every plan pose)")]
    if any(f is not None for f in failures.values()):
        extra.append(Line2D([], [], color="0.2", lw=2.0, ls="--", marker="x", mec="k", ms=7, label="first failure"))
    if legend is not None:
        handles = list(legend.legend_handles) + extra
        texts = [t.get_text() for t in legend.get_texts()] + [h.get_label() for h in extra]
        legend.remove()
        ax.legend(
            handles=handles,
            labels=texts,
            loc="upper center",
            bbox_to_anchor=(0.5, -0.08),
            ncol=3,
            fontsize=8,
            frameon=False,
            handlelength=1.8,
            columnspacing=1.2,
        )
    points = np.concatenate([expert[:, :2], *(p[:, :2] for p in plans.values()), np.zeros((1, 2))])
    zoom_to_points(ax, points, clip.grid)
    head = f"{title}\n" if title else ""
    ax.set_title(f"{head}{clip.id} · frame {frame} · t+{j * FRAME_DT:.1f} s (ground truth)", fontsize=10)


def _figure(
    scenario: Scenario,
    plans: dict[str, np.ndarray],
    failures: Mapping[str, PlanFailure | None],
    frame: int,
    title: str,
    legend_classes: list[int] | None = None,
) -> Any:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    w, h = FIGURE_INCHES
    fig = Figure(figsize=FIGURE_INCHES, dpi=DPI, facecolor="white")
    FigureCanvasAgg(fig)
    left, bottom, edge = _MAP_RECT_IN
    ax = fig.add_axes((left / w, bottom / h, edge / w, edge / h))
    _draw(ax, scenario, plans, failures, frame, title, legend_classes)
    return fig


def plan_comparison_figure(scenario: Scenario, plans: Mapping[str, Any], frame: int | None = None, title: str = "") -> Any:
    """The matplotlib figure of :func:`plan_comparison_png`."""
    checked = check_plans(plans)
    failures = plan_failure(scenario, checked)
    k = _frame_for(scenario, failures[next(iter(checked))]) if frame is None else _check_frame(scenario, frame)
    return _figure(scenario, checked, failures, k, title)


def plan_comparison_png(
    scenario: Scenario, plans: Mapping[str, Any], path: str | os.PathLike[str], frame: int | None = None, title: str = ""
) -> Path:
    """Write a PNG comparing ``plans`` (``{label: float[8, 3]}`` anchor-frame poses) on ``scenario``; returns ``path``.

    ``frame`` is a clip frame index, ``history - 1`` (t) .. ``num_frames - 1`` (t + 3 s);
    by default the first frame at or after the first plan's first failure, or the last
    frame when that plan does not fail.
    """
    return save_figure_png(plan_comparison_figure(scenario, plans, frame, title), path)


def plan_comparison_gif(
    scenario: Scenario, plans: Mapping[str, Any], path: str | os.PathLike[str], fps: float = 2.0, title: str = ""
) -> Path:
    """Write a GIF of the comparison at every clip frame from t to t + 3 s; returns ``path``.

    Frames are 0.5 s apart, so the default ``fps=2`` plays in real time; the zoom and the
    legend stay the same in every frame.
    """
    checked = check_plans(plans)
    failures = plan_failure(scenario, checked)
    clip = scenario.clip
    frames = range(clip.history - 1, clip.num_frames)
    classes = sorted(set().union(*(classes_in_view(clip.semantics[k], clip.grid, clip.valid[k]) for k in frames)))
    pictures = [figure_to_array(_figure(scenario, checked, failures, k, title, classes)) for k in frames]
    return write_gif(pictures, path, fps=fps)
