"""Pictures of a counterfactual pool: a gallery per failure mode and GIFs of the counterfactual future.

``<mode>.png``: a grid of examples, each drawn on its clip's current-frame BEV (x forward
up, y left left, metres, anchor frame; see :mod:`adr1.viz.bev`) with the counterfactual
trajectory from the current pose (start green, end red, as in the paper's supplementary
figures), the original logged trajectory (grey), the failure point (black cross), the ego
footprint at the failure frame (dark magenta) and, for collisions with an agent, that
agent's box at the failure frame (dashed).

``<mode>.gif``: for one example, the current and future frames of the original clip beside
the counterfactual one, frame by frame (the panels of :func:`adr1.viz.views_figure`,
zoomed on the manoeuvre); yellow marks ego voxels that the world also occupies.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from adr1.counterfactual.config import FAILURE_MODES
from adr1.data.clip import FRAME_DT, Clip
from adr1.data.store import DatasetStore
from adr1.occupancy.boxes import rectangle_corners
from adr1.occupancy.classes import CLASS_NAMES, FREE, NUM_CLASSES, PALETTE
from adr1.viz import FrameSequence, classes_in_view, draw_frame, figure_to_array, save_figure_png, views_figure, write_gif, zoom_to_points

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

CF_COLOR = (0.85, 0.1, 0.1)
ORIGINAL_COLOR = (0.3, 0.3, 0.3)
MODE_TITLES = {"dynamic": "Collision (dynamic agent)", "static": "Penetration (static obstacle)", "offroad": "Off-road"}
PANEL_INCHES = 4.2


def _zoom(ax: Axes, cf: Clip, original: Clip, margin: float = 6.0, min_half: float = 12.0) -> None:
    """Limit a map axis (x up, y left) to the square around both future paths and the failure point."""
    t = cf.history - 1
    pts = np.concatenate(
        [cf.ego_poses[t:, :2], original.ego_poses[t:, :2]] + ([np.asarray([cf.failure.target])] if cf.failure is not None else [])
    )
    zoom_to_points(ax, pts, cf.grid, margin, min_half)


def _panel(ax: Axes, cf: Clip, original: Clip) -> list[int]:
    """Draw one example; returns the class ids in view."""
    h = cf.history
    t = h - 1
    failure = cf.failure
    assert failure is not None
    agents = cf.agents.at_frame(t)
    trajectories = [
        (original.ego_poses[t:], ORIGINAL_COLOR, "original (logged)", "none"),
        (cf.ego_poses[t:], CF_COLOR, "counterfactual", "both"),
    ]
    draw_frame(
        ax,
        cf.semantics[t],
        cf.grid,
        ego=cf.ego[t],
        agents=agents,
        trajectories=trajectories,
        ego_pose=cf.ego_poses[failure.frame],
        legend=False,
    )
    hit = cf.agents.at_frame(failure.frame)
    if failure.type == "dynamic" and len(hit):
        ids = np.unique(cf.instances[failure.frame][cf.ego[failure.frame]])
        rows = hit.select(np.isin(hit.id, ids[ids > 0]))
        for c, size, yaw in zip(rows.center, rows.size, rows.yaw):
            corners = rectangle_corners(c[0], c[1], yaw, size[0], size[1])
            loop = np.vstack([corners, corners[:1]])
            ax.plot(loop[:, 1], loop[:, 0], ls="--", color="k", lw=1.2, zorder=6)
    ax.plot(failure.target[1], failure.target[0], marker="x", color="k", ms=7, mew=2, zorder=8)
    _zoom(ax, cf, original)
    speed = float(cf.ego_speed[t])
    ax.set_title(f"{cf.id}\n{failure.type} at t+{(failure.frame - t) * FRAME_DT:.1f} s · v0 {speed:.1f} m/s", fontsize=8)
    return classes_in_view(cf.semantics[t], cf.grid)


def gallery_figure(examples: Sequence[tuple[Clip, Clip]], mode: str, columns: int = 3) -> Figure:
    """A figure of ``(counterfactual, original)`` pairs of one failure mode, ``columns`` per row."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    if not examples:
        raise ValueError(f"gallery {mode}: no examples to draw")
    cols = min(columns, len(examples))
    rows = math.ceil(len(examples) / cols)
    fig = Figure(figsize=(PANEL_INCHES * cols, PANEL_INCHES * rows + 1.5), dpi=100, facecolor="white")
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, cols, squeeze=False)
    classes: set[int] = set()
    for ax, (cf, original) in zip(axes.ravel(), examples):
        classes.update(_panel(ax, cf, original))
    for ax in axes.ravel()[len(examples) :]:
        ax.set_axis_off()
    handles: list[Patch | Line2D] = [
        Patch(facecolor=PALETTE[c] / 255.0, edgecolor="0.4", label=CLASS_NAMES[c]) for c in sorted(classes) if c < NUM_CLASSES and c != FREE
    ]
    handles += [
        Line2D([], [], color=CF_COLOR, marker="o", ms=3, label="counterfactual"),
        Line2D([], [], color=ORIGINAL_COLOR, marker="o", ms=3, label="original (logged)"),
        Line2D([], [], ls="", marker="o", color="limegreen", mec="k", label="start"),
        Line2D([], [], ls="", marker="o", color="red", mec="k", label="end"),
        Line2D([], [], ls="", marker="x", color="k", mew=2, label="failure target"),
        Line2D([], [], color=(0.55, 0.0, 0.55), label="ego at failure frame"),
        Line2D([], [], color="k", ls="--", label="agent hit (failure frame)"),
    ]
    fig.legend(handles=handles, loc="lower center", ncol=min(len(handles), 7), fontsize=8, frameon=False)
    fig.suptitle(f"Counterfactual synthesis — {MODE_TITLES.get(mode, mode)}", fontsize=12)
    fig.subplots_adjust(
        left=0.06, right=0.98, top=1 - 0.7 / (PANEL_INCHES * rows + 1.5), bottom=1.3 / (PANEL_INCHES * rows + 1.5), hspace=0.35, wspace=0.3
    )
    return fig


def _future_sequence(clip: Clip, name: str) -> FrameSequence:
    """The current and future frames of a clip as a sequence starting at the current frame."""
    t = clip.history - 1
    failure = "" if clip.failure is None else f"{clip.failure.type} at frame {clip.failure.frame}"
    return FrameSequence(
        semantics=clip.semantics[t:],
        grid=clip.grid,
        ego=clip.ego[t:],
        valid=clip.valid[t:],
        ego_poses=np.asarray(clip.ego_poses[t:]),
        agents=clip.agents,
        route=clip.route,
        start=t,
        history=clip.history,
        name=name,
        failure=failure,
    )


def future_gif(cf: Clip, original: Clip, path: str | os.PathLike[str], fps: float = 2.0) -> Path:
    """GIF of the original clip's current and future frames beside the counterfactual's, zoomed on the manoeuvre."""
    seqs = [_future_sequence(original, "original (logged)"), _future_sequence(cf, "counterfactual")]
    classes = sorted(set(seqs[0].legend_classes()) | set(seqs[1].legend_classes()))
    pictures = []
    for k in range(seqs[0].start, seqs[0].stop):
        fig = views_figure([s.view(k, legend_classes=classes) for s in seqs])
        for ax in fig.axes[:2]:
            _zoom(ax, cf, original)
        pictures.append(figure_to_array(fig))
    return write_gif(pictures, path, fps=fps)


def pool_examples(pool: DatasetStore, sources: DatasetStore, mode: str, count: int) -> list[tuple[Clip, Clip]]:
    """Up to ``count`` ``(counterfactual, original)`` pairs of ``mode`` from a pool, spread over its manifest.

    ``sources`` is the store holding the originals (the source dataset, or the RFB pool itself).
    """
    entries = pool.entries(failure=mode)
    if not entries:
        return []
    picks = np.unique(np.linspace(0, len(entries) - 1, num=min(count, len(entries))).round().astype(int))
    out = []
    for n in picks:
        entry = entries[int(n)]
        out.append((pool.load_clip(entry["id"]), sources.load_clip(entry["source_id"])))
    return out


def render_gallery(
    pool: DatasetStore, sources: DatasetStore, out: str | os.PathLike[str], per_mode: int = 6, columns: int = 3, gif: bool = True
) -> list[Path]:
    """Write ``<mode>.png`` (and ``<mode>.gif``) for each failure mode present in ``pool``; returns the files."""
    out = Path(out)
    written = []
    for mode in FAILURE_MODES:
        examples = pool_examples(pool, sources, mode, per_mode)
        if not examples:
            continue
        written.append(save_figure_png(gallery_figure(examples, mode, columns), out / f"{mode}.png"))
        if gif:
            written.append(future_gif(*examples[0], out / f"{mode}.gif"))
    return written
