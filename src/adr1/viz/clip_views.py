"""Figures, PNGs and GIFs of clips and of frame sequences (truth, imagined, ...).

Everything is drawn with :func:`adr1.viz.bev.draw_frame`: x (forward) up, y (left) left,
metres, in the clip's anchor frame. Figures are built on matplotlib's Agg canvas (never
a screen). Panels are about 6 inches wide at 100 dpi; every file is written atomically
(a temporary file in the same folder, then ``os.replace``).
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from adr1.data.clip import FRAME_DT, HISTORY, AgentTable, Clip, Scenario
from adr1.occupancy.grid import GRID_PRESETS, GridSpec
from adr1.viz.bev import Trajectory, classes_in_view, draw_frame

PANEL_INCHES = (6.0, 7.0)
"""(width, height) of one panel in inches: a square map plus title and legend."""
DPI = 100
EGO_HISTORY_COLOR = (0.35, 0.35, 0.35)
EGO_FUTURE_COLOR = (0.05, 0.2, 0.85)

# The square map axis inside one panel, in inches: left and bottom offsets and edge length.
_AX_LEFT, _AX_BOTTOM, _AX_SIZE_IN = 0.95, 1.75, 4.75


@dataclass
class FrameView:
    """Everything :func:`~adr1.viz.bev.draw_frame` needs for one panel of one frame.

    Arrays are in the grid's frame: ``semantics`` uint8[X, Y, Z], ``ego`` / ``valid``
    bool[X, Y, Z], ``ego_pose`` ``(x, y, yaw)`` (m, rad), ``agents`` the rows of this frame,
    ``trajectories`` polylines in metres, ``route`` float[N, 2] m.
    """

    semantics: np.ndarray
    grid: GridSpec
    ego: np.ndarray | None = None
    valid: np.ndarray | None = None
    agents: AgentTable | None = None
    trajectories: list[Trajectory] = field(default_factory=list)
    ego_pose: np.ndarray | None = None
    route: np.ndarray | None = None
    title: str | None = None
    legend_classes: list[int] | None = None

    @classmethod
    def from_clip(cls, clip: Clip, frame: int | None = None) -> FrameView:
        """Frame ``frame`` (default: the current frame, ``history - 1``) of a clip."""
        return FrameSequence.from_clip(clip).view(clip.history - 1 if frame is None else frame)


@dataclass
class FrameSequence:
    """A run of frames on one grid: a clip, or an imagined future, or any prediction.

    ``semantics`` uint8[T, X, Y, Z]; ``ego`` / ``valid`` bool[T, X, Y, Z] or ``None``;
    ``ego_poses`` float[T, 3] (m, rad); ``agents`` rows with ``frame`` = clip frame index;
    ``start`` is the clip frame index of the first frame (for example ``history`` for an
    imagined future), so sequences of different lengths line up in side-by-side views;
    ``history`` is the clip's H (frames ``< history`` are history, ``history - 1`` is t).
    ``trajectories`` are drawn on every frame; ``ego_track`` adds the ego's own path
    (history grey, future blue) from ``ego_poses``.
    """

    semantics: np.ndarray
    grid: GridSpec
    ego: np.ndarray | None = None
    valid: np.ndarray | None = None
    ego_poses: np.ndarray | None = None
    agents: AgentTable | None = None
    route: np.ndarray | None = None
    trajectories: list[Trajectory] = field(default_factory=list)
    start: int = 0
    history: int = HISTORY
    name: str = ""
    failure: str = ""
    ego_track: bool = True

    def __post_init__(self) -> None:
        self.semantics = np.asarray(self.semantics)
        if self.semantics.ndim == 3:
            self.semantics = self.semantics[None]
            for attr in ("ego", "valid"):
                if getattr(self, attr) is not None and np.asarray(getattr(self, attr)).ndim == 3:
                    setattr(self, attr, np.asarray(getattr(self, attr))[None])
        self.grid.check_array(self.semantics, f"FrameSequence {self.name!r} semantics", leading=1)
        for attr in ("ego", "valid"):
            a = getattr(self, attr)
            if a is not None:
                self.grid.check_array(np.asarray(a), f"FrameSequence {self.name!r} {attr}", leading=1)
                if np.asarray(a).shape[0] != self.semantics.shape[0]:
                    raise ValueError(
                        f"FrameSequence {self.name!r}: {attr} has {np.asarray(a).shape[0]} frames, semantics {self.semantics.shape[0]}"
                    )

    @property
    def num_frames(self) -> int:
        """Frames held."""
        return int(self.semantics.shape[0])

    @property
    def stop(self) -> int:
        """Clip frame index one past the last frame held."""
        return self.start + self.num_frames

    @classmethod
    def from_clip(cls, clip: Clip) -> FrameSequence:
        """All T frames of a clip, with its ego poses, agents and route."""
        failure = ""
        if clip.failure is not None:
            failure = f"failure: {clip.failure.type} at frame {clip.failure.frame}"
        return cls(
            semantics=clip.semantics,
            grid=clip.grid,
            ego=clip.ego,
            valid=clip.valid,
            ego_poses=np.asarray(clip.ego_poses),
            agents=clip.agents,
            route=clip.route,
            start=0,
            history=clip.history,
            name=clip.id,
            failure=failure,
        )

    def phase(self, frame: int) -> str:
        """``history``, ``current t`` or ``future`` for a clip frame index."""
        if frame < self.history - 1:
            return "history"
        return "current t" if frame == self.history - 1 else "future"

    def frame_title(self, frame: int, label: str | None = None) -> str:
        """Two-line panel title: name, frame number, time from t and phase."""
        head = label if label is not None else self.name
        dt = (frame - (self.history - 1)) * FRAME_DT
        line = f"frame {frame} · t{dt:+.1f} s · {self.phase(frame)}"
        if self.failure:
            line += f" · {self.failure}"
        return f"{head}\n{line}" if head else line

    def legend_classes(self) -> list[int]:
        """Class ids in view in any frame (so a GIF's legend stays put)."""
        ids: set[int] = set()
        for k in range(self.num_frames):
            ids.update(classes_in_view(self.semantics[k], self.grid, None if self.valid is None else self.valid[k]))
        return sorted(ids)

    def view(self, frame: int, label: str | None = None, legend_classes: list[int] | None = None) -> FrameView:
        """The :class:`FrameView` of clip frame index ``frame`` (``start <= frame < stop``)."""
        if not self.start <= frame < self.stop:
            raise ValueError(f"frame {frame} is outside {self.name or 'the sequence'}'s frames {self.start}..{self.stop - 1}")
        k = frame - self.start
        trajectories = list(self.trajectories)
        pose = None
        if self.ego_poses is not None and len(self.ego_poses):
            poses = np.asarray(self.ego_poses, dtype=np.float64)
            if k < poses.shape[0]:
                pose = poses[k]
            if self.ego_track:
                # The ego's path: history frames (up to and including t) and future frames.
                cut = max(self.history - self.start, 0)
                track: list[Trajectory] = []
                if cut > 0:
                    ends = "start" if cut < len(poses) else "both"
                    track.append((poses[: min(cut, len(poses))], EGO_HISTORY_COLOR, "ego history", ends))
                if cut < len(poses):
                    fut = poses[max(cut - 1, 0) :]
                    track.append((fut, EGO_FUTURE_COLOR, "ego future", "end" if cut > 0 else "both"))
                trajectories = track + trajectories
        agents = self.agents.at_frame(frame) if self.agents is not None else None
        return FrameView(
            semantics=self.semantics[k],
            grid=self.grid,
            ego=None if self.ego is None else self.ego[k],
            valid=None if self.valid is None else self.valid[k],
            agents=agents,
            trajectories=trajectories,
            ego_pose=pose,
            route=self.route,
            title=self.frame_title(frame, label),
            legend_classes=legend_classes,
        )


SequenceLike = Clip | Scenario | FrameSequence | np.ndarray
FrameLike = FrameView | Clip | tuple | np.ndarray


def _grid_for_shape(shape: tuple[int, ...], grid: GridSpec | None) -> GridSpec:
    if grid is not None:
        return grid
    for preset in GRID_PRESETS.values():
        if tuple(shape[-3:]) == preset.shape:
            return preset
    raise ValueError(f"no grid given for an array of shape {tuple(shape)} and no preset grid has that shape")


def as_sequence(item: SequenceLike, grid: GridSpec | None = None) -> FrameSequence:
    """A :class:`FrameSequence` from a clip, a sequence, or a raw uint8[T, X, Y, Z] array.

    A raw array uses ``grid`` or else the preset grid of its shape.
    """
    if isinstance(item, FrameSequence):
        return item
    if isinstance(item, Clip):
        return FrameSequence.from_clip(item)
    if isinstance(item, Scenario):
        return FrameSequence.from_clip(item.clip)
    arr = np.asarray(item)
    if arr.ndim not in (3, 4):
        raise ValueError(f"cannot show an array of shape {arr.shape}: expected uint8[T, X, Y, Z] or [X, Y, Z]")
    return FrameSequence(semantics=arr, grid=_grid_for_shape(arr.shape, grid), ego_poses=None)


def as_view(item: FrameLike, grid: GridSpec | None = None) -> FrameView:
    """A :class:`FrameView` from a view, a clip (its current frame), ``(clip or sequence, frame)``, or uint8[X, Y, Z]."""
    if isinstance(item, FrameView):
        return item
    if isinstance(item, tuple) and len(item) == 2 and not isinstance(item[0], (int, np.integer)):
        seq = as_sequence(item[0], grid)
        return seq.view(int(item[1]))
    if isinstance(item, (Clip, FrameSequence)) or hasattr(item, "clip"):
        seq = as_sequence(item, grid)  # type: ignore[arg-type]
        frame = seq.history - 1 if seq.start <= seq.history - 1 < seq.stop else seq.start
        return seq.view(frame)
    arr = np.asarray(item)
    if arr.ndim != 3:
        raise ValueError(f"cannot show an array of shape {arr.shape} as one frame: expected uint8[X, Y, Z]")
    return FrameView(semantics=arr, grid=_grid_for_shape(arr.shape, grid))


# --------------------------------------------------------------------------- figures


def _new_figure(panels: int, suptitle: str | None = None) -> tuple[Any, list[Any]]:
    """A Figure on an Agg canvas with ``panels`` equal map axes side by side, fixed layout."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    w, h = PANEL_INCHES
    top_extra = 0.35 if suptitle else 0.0
    fig = Figure(figsize=(w * panels, h + top_extra), dpi=DPI, facecolor="white")
    FigureCanvasAgg(fig)
    fig_w, fig_h = w * panels, h + top_extra
    axes = []
    for p in range(panels):
        rect = ((p * w + _AX_LEFT) / fig_w, _AX_BOTTOM / fig_h, _AX_SIZE_IN / fig_w, _AX_SIZE_IN / fig_h)
        axes.append(fig.add_axes(rect))
    if suptitle:
        fig.suptitle(suptitle, fontsize=11, y=1.0 - 0.08 / fig_h, va="top")
    return fig, axes


def _draw_view(ax: Any, view: FrameView | None, missing_title: str = "") -> None:
    if view is None:
        ax.set_facecolor((0.9, 0.9, 0.9))
        ax.set_xticks([])
        ax.set_yticks([])
        ax.text(0.5, 0.5, "no frame", ha="center", va="center", transform=ax.transAxes, fontsize=12, color="0.4")
        if missing_title:
            ax.set_title(missing_title, fontsize=10)
        return
    draw_frame(
        ax,
        view.semantics,
        view.grid,
        ego=view.ego,
        agents=view.agents,
        trajectories=view.trajectories,
        ego_pose=view.ego_pose,
        title=view.title,
        valid=view.valid,
        route=view.route,
        legend_classes=view.legend_classes,
    )


def views_figure(views: Sequence[FrameView | None], suptitle: str | None = None) -> Any:
    """A figure with one panel per view (``None`` = an empty "no frame" panel)."""
    fig, axes = _new_figure(len(views), suptitle)
    for ax, view in zip(axes, views):
        _draw_view(ax, view)
    return fig


def figure_to_array(fig: Any) -> np.ndarray:
    """Render a figure: uint8[H, W, 3] RGB."""
    fig.canvas.draw()
    return np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()


def clip_frame_figure(clip: Clip, frame: int | None = None) -> Any:
    """A one-panel figure of a clip's frame (default: the current frame, ``history - 1``).

    Shows the BEV, the ego channel, the ego footprint at that frame's pose, the clip's ego
    trajectory (history grey, future blue, start green, end red), that frame's agents and
    the route.
    """
    return views_figure([FrameView.from_clip(clip, frame)])


def _atomic_write(path: str | os.PathLike[str], write: Callable[[Path], None]) -> Path:
    """Call ``write(tmp)`` for a temporary file beside ``path``, then move it into place."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=f".tmp{path.suffix}", dir=path.parent)
    os.close(fd)
    os.chmod(tmp_name, 0o644)
    tmp = Path(tmp_name)
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def save_figure_png(fig: Any, path: str | os.PathLike[str]) -> Path:
    """Save a figure as PNG at :data:`DPI`, atomically."""
    return _atomic_write(path, lambda tmp: fig.savefig(tmp, format="png", dpi=DPI, facecolor="white"))


def write_gif(frames: Sequence[np.ndarray], path: str | os.PathLike[str], fps: float = 2.0) -> Path:
    """Write uint8[H, W, 3] pictures as a looping GIF at ``fps`` frames per second, atomically."""
    import imageio.v3 as iio

    if not frames:
        raise ValueError("a GIF needs at least one frame")
    if fps <= 0:
        raise ValueError(f"fps must be positive, got {fps}")
    stack = np.stack([np.asarray(f, dtype=np.uint8) for f in frames])
    duration = 1000.0 / fps
    return _atomic_write(path, lambda tmp: iio.imwrite(tmp, stack, extension=".gif", duration=duration, loop=0))


def clip_gif(clip: Clip, path: Path | str, fps: float = 2.0) -> Path:
    """A GIF of every frame of a clip (titles say history / current / future)."""
    seq = FrameSequence.from_clip(clip)
    classes = seq.legend_classes()
    pictures = []
    for k in range(seq.start, seq.stop):
        fig = views_figure([seq.view(k, legend_classes=classes)])
        pictures.append(figure_to_array(fig))
    return write_gif(pictures, path, fps=fps)


def side_by_side_gif(
    clips_or_sequences: Sequence[SequenceLike],
    titles: Sequence[str] | None,
    path: Path | str,
    fps: float = 2.0,
    grid: GridSpec | None = None,
) -> Path:
    """A GIF with one panel per clip / sequence, frame by frame (for example truth vs imagined).

    Sequences are aligned on their clip frame index (``FrameSequence.start``). The frames before the
    first sequence's ``history`` (the history, up to and including t) are the input every panel shares:
    a panel without such a frame shows that of the first sequence holding it, and these panels are
    titled "history" rather than by their label (which names a future). A panel without a future
    frame shows "no frame".
    ``titles`` name the panels (default: their names).
    """
    seqs = [as_sequence(s, grid) for s in clips_or_sequences]
    if not seqs:
        raise ValueError("side_by_side_gif needs at least one clip or sequence")
    if titles is not None and len(titles) != len(seqs):
        raise ValueError(f"{len(titles)} titles for {len(seqs)} panels")
    labels = list(titles) if titles is not None else [s.name for s in seqs]
    legend_sets = [s.legend_classes() for s in seqs]
    union = sorted(set().union(*legend_sets))
    lo, hi = min(s.start for s in seqs), max(s.stop for s in seqs)
    present = seqs[0].history
    pictures = []
    for k in range(lo, hi):
        views: list[FrameView | None] = []
        holder = next((s for s in seqs if s.start <= k < s.stop), None)
        for s, label in zip(seqs, labels):
            shown = s if s.start <= k < s.stop else holder
            if k < present and shown is not None:
                views.append(shown.view(k, label="history", legend_classes=union))
            else:
                views.append(s.view(k, label=label, legend_classes=union) if s.start <= k < s.stop else None)
        fig, axes = _new_figure(len(views))
        for ax, view, label in zip(axes, views, labels):
            _draw_view(ax, view, missing_title=f"{label}\nframe {k}")
        pictures.append(figure_to_array(fig))
    return write_gif(pictures, path, fps=fps)


def side_by_side_png(
    frames: Sequence[FrameLike],
    titles: Sequence[str] | None,
    path: Path | str,
    grid: GridSpec | None = None,
) -> Path:
    """A PNG with one panel per frame.

    Each item is a :class:`FrameView`, a clip (its current frame), a ``(clip or sequence,
    frame index)`` pair, or a uint8[X, Y, Z] array (on ``grid`` or its preset). ``titles``
    replace the panels' first title line when given.
    """
    views = [as_view(f, grid) for f in frames]
    if not views:
        raise ValueError("side_by_side_png needs at least one frame")
    if titles is not None:
        if len(titles) != len(views):
            raise ValueError(f"{len(titles)} titles for {len(views)} panels")
        renamed = []
        for v, t in zip(views, titles):
            # Replace the name line of a two-line title; otherwise put the title first.
            lines = (v.title or "").split("\n")
            tail = "\n".join(lines[1:]) if len(lines) > 1 else lines[0]
            renamed.append(replace(v, title=f"{t}\n{tail}" if tail else t))
        views = renamed
    return save_figure_png(views_figure(views), path)
