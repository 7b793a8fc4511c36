"""What every world model shares: the past it may read, what it returns, and how to find one.

A world model answers one question: given the past of a clip (:class:`History`) and G
candidate ego trajectories, what will the next F frames look like under each of them
(:class:`Imagination`)? Each model declares the frame it imagines in (``frame``, see
:mod:`adr1.occupancy.frames`): ``"anchor"``, the clip's storage frame (the ego frame at the
current time t, the last history frame; x forward, y left, z up, metres; yaw radians
counter-clockwise from +x), or ``"ego"``, each frame in the ego frame at its own pose (history:
the logged poses; future frame k: the commanded pose k). Its history is given in that frame
and its imagination is read in it. Trajectories are always float[G, F, 3] anchor-frame
rear-axle poses ``(x, y, yaw)`` of the ego at future frames 1..F (t + 0.5 s .. t + F * 0.5 s);
the anchor frame is the ego frame at t, so they are also the poses relative to the ego at t.

:class:`History` is built from a clip by copying its history frames only, so a model handed
one has no path to the future. Models are found by name (or, once learned models register a
loader, by checkpoint path) with :func:`world_model_by_name` / :func:`load_world_model`.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np

from adr1.data.clip import AgentTable, Clip
from adr1.data.frames import FrameWindow
from adr1.data.store import DatasetStore
from adr1.errors import did_you_mean
from adr1.occupancy.classes import NUM_CLASSES, check_class_ids
from adr1.occupancy.ego import NAVSIM_EGO, EgoSpec
from adr1.occupancy.frames import check_frame
from adr1.occupancy.grid import GridSpec


def _frozen_copy(array: np.ndarray) -> np.ndarray:
    """A fresh, read-only copy (a copy, not a view, so no ``.base`` leads back to the clip)."""
    out = np.array(array, copy=True)
    out.flags.writeable = False
    return out


@dataclass(frozen=True, eq=False)
class History:
    """The past of one clip: its frames ``0 .. H-1`` (frame ``H-1`` is t) and nothing later.

    Volumes are ``[H, X, Y, Z]`` on ``grid``: ``semantics`` uint8 (the world without the
    ego), ``ego`` / ``valid`` bool, ``instances`` int32 (0 = none). ``ego_poses``
    float32[H, 3] rear-axle ``(x, y, yaw)``, ``ego_speed`` float32[H] (m/s), ``ego_accel``
    float32[H] (m/s^2), ``agents`` the agent rows of frames ``0 .. H-1`` (``frame`` = clip frame
    index). ``command`` (left / straight / right), ``route`` float32[N, 2] (the centreline the
    ego follows, m) and ``speed_limit`` (m/s) are what a planner is told. ``clip_id`` names the
    clip (an oracle uses it to find its true future). ``frame`` is the convention of the
    volumes and agent rows (``"anchor"`` or ``"ego"``, :mod:`adr1.data.frames`); ``ego_poses``
    are anchor-frame poses in both. Every array is a read-only copy.
    """

    clip_id: str
    grid: GridSpec
    semantics: np.ndarray
    ego: np.ndarray
    valid: np.ndarray
    instances: np.ndarray
    ego_poses: np.ndarray
    ego_speed: np.ndarray
    ego_accel: np.ndarray
    agents: AgentTable
    command: str
    route: np.ndarray
    speed_limit: float
    source: str
    frame: str = "anchor"

    @classmethod
    def from_clip(cls, clip: Clip, frame: str = "anchor", spec: EgoSpec = NAVSIM_EGO) -> History:
        """The history frames ``0 .. clip.history - 1`` of ``clip`` in convention ``frame``, copied and made read-only.

        ``spec`` is the ego body re-stamped at the origin in the ego-centred convention.
        """
        h = int(clip.history)
        if not 1 <= h < clip.num_frames:
            raise ValueError(f"clip {clip.id!r}: history {h} must lie in 1..{clip.num_frames - 1} (T = {clip.num_frames})")
        window = FrameWindow.of_clip(clip, 0, h).in_frame(check_frame(frame, f"clip {clip.id!r}: history frame"), spec)
        return cls(
            clip_id=clip.id,
            grid=clip.grid,
            ego_poses=_frozen_copy(clip.ego_poses[:h]),
            ego_speed=_frozen_copy(clip.ego_speed[:h]),
            ego_accel=_frozen_copy(clip.ego_accel[:h]),
            command=clip.command,
            route=_frozen_copy(clip.route),
            speed_limit=float(clip.speed_limit),
            source=clip.source,
            **cls._window_fields(window),
        )

    @staticmethod
    def _window_fields(window: FrameWindow) -> dict[str, Any]:
        agents = AgentTable(**{f: _frozen_copy(getattr(window.agents, f)) for f in AgentTable.FIELDS})
        return {
            "semantics": _frozen_copy(window.semantics),
            "ego": _frozen_copy(window.ego),
            "valid": _frozen_copy(window.valid),
            "instances": _frozen_copy(window.instances),
            "agents": agents,
            "frame": window.frame,
        }

    def window(self) -> FrameWindow:
        """The history frames as a :class:`~adr1.data.frames.FrameWindow` (read-only views)."""
        return FrameWindow(
            self.grid, self.frame, 0, self.ego_poses.astype(np.float64), self.semantics, self.ego, self.valid, self.instances, self.agents
        )

    def in_frame(self, frame: str, spec: EgoSpec = NAVSIM_EGO) -> History:
        """This history in convention ``frame`` (itself if already in it); see :mod:`adr1.data.frames`.

        Anchor to ego re-stamps the ego at the origin; ego to anchor warps it. A round trip loses the
        voxels the warp does not cover (``valid`` False there).
        """
        if check_frame(frame, f"history of clip {self.clip_id!r}") == self.frame:
            return self
        return replace(self, **self._window_fields(self.window().in_frame(frame, spec)))

    @property
    def num_frames(self) -> int:
        """H, the number of history frames."""
        return int(self.semantics.shape[0])


@dataclass(frozen=True, eq=False)
class Imagination:
    """G imagined futures of F frames, one per candidate trajectory.

    ``semantics`` uint8[G, F, X, Y, Z]: class ids 0..17 of the world (ego excluded);
    ``ego`` bool[G, F, X, Y, Z]: where the model put the ego; ``probabilities``
    float[G, F, C, X, Y, Z] with C = 18 class probabilities per voxel (learned models, for
    AUROC-style use), or ``None``. Frame ``k`` of the F is future frame ``k + 1``.
    """

    semantics: np.ndarray
    ego: np.ndarray
    probabilities: np.ndarray | None = None

    def __post_init__(self) -> None:
        sem, ego, prob = self.semantics, self.ego, self.probabilities
        if not isinstance(sem, np.ndarray) or sem.dtype != np.uint8 or sem.ndim != 5:
            got = f"{sem.dtype}{list(sem.shape)}" if isinstance(sem, np.ndarray) else type(sem).__name__
            raise ValueError(f"Imagination.semantics must be uint8[G, F, X, Y, Z], got {got}")
        if not isinstance(ego, np.ndarray) or ego.dtype != np.bool_ or ego.shape != sem.shape:
            got = f"{ego.dtype}{list(ego.shape)}" if isinstance(ego, np.ndarray) else type(ego).__name__
            raise ValueError(f"Imagination.ego must be bool{list(sem.shape)} like the semantics, got {got}")
        check_class_ids(sem, "Imagination.semantics")
        if prob is not None:
            want = (*sem.shape[:2], NUM_CLASSES, *sem.shape[2:])
            if not isinstance(prob, np.ndarray) or prob.dtype.kind != "f" or prob.shape != want:
                got = f"{prob.dtype}{list(prob.shape)}" if isinstance(prob, np.ndarray) else type(prob).__name__
                raise ValueError(f"Imagination.probabilities must be float{list(want)} (G, F, C, X, Y, Z) or None, got {got}")

    @property
    def num_rollouts(self) -> int:
        """G."""
        return int(self.semantics.shape[0])

    @property
    def horizon(self) -> int:
        """F."""
        return int(self.semantics.shape[1])


@runtime_checkable
class WorldModel(Protocol):
    """Anything with a ``name``, a ``frame`` and an ``imagine(history, trajectories)`` that returns an :class:`Imagination`.

    ``frame`` (``"ego"`` or ``"anchor"``) is the convention the model reads its history in and
    imagines in: the caller hands it a :class:`History` in that frame and reads future frame k
    of the answer in it (ego-centred: the ego frame at the commanded pose k).
    ``trajectories`` is float[G, F, 3] (anchor-frame rear-axle poses at future frames 1..F);
    the result holds G futures of F frames on ``history.grid``.
    """

    name: str
    frame: str

    def imagine(self, history: History, trajectories: np.ndarray) -> Imagination:
        """The G imagined futures, one per trajectory."""
        ...


def check_trajectories(trajectories: np.ndarray, horizon: int | None = None, where: str = "trajectories") -> np.ndarray:
    """``trajectories`` as float64[G, F, 3], or a ``ValueError`` saying what is wrong.

    Refuses anything but a finite, non-empty ``[G, F, 3]`` array, and, when ``horizon`` is
    given, an F other than it.
    """
    array = np.asarray(trajectories)
    if array.dtype.kind not in "fiu":
        raise ValueError(f"{where}: must be a float array [G, F, 3] of (x, y, yaw) poses, got dtype {array.dtype}")
    array = array.astype(np.float64)
    if array.ndim != 3 or array.shape[2] != 3 or array.shape[0] < 1 or array.shape[1] < 1:
        raise ValueError(f"{where}: must have shape [G, F, 3] with G, F >= 1 (x, y, yaw per pose), got {list(array.shape)}")
    if horizon is not None and array.shape[1] != horizon:
        raise ValueError(f"{where}: holds F = {array.shape[1]} poses per trajectory, expected {horizon}")
    if not np.isfinite(array).all():
        g, k, c = (int(i) for i in np.argwhere(~np.isfinite(array))[0])
        raise ValueError(f"{where}: NaN or infinite value at trajectory {g}, pose {k}, component {['x', 'y', 'yaw'][c]}")
    return array


def check_imagination(imagination: Imagination, grid: GridSpec, trajectories: np.ndarray, where: str) -> None:
    """Raise a clear error unless ``imagination`` answers ``trajectories`` [G, F, 3] on ``grid``.

    :class:`~adr1.occupancy.grid.GridMismatchError` (a ``ValueError``) for volumes of the
    wrong shape, ``ValueError`` for the wrong G or F, ``TypeError`` for anything but an
    :class:`Imagination`.
    """
    if not isinstance(imagination, Imagination):
        raise TypeError(f"{where}: imagine() must return an Imagination, got {type(imagination).__name__}")
    grid.check_array(imagination.semantics, f"{where}: imagined semantics", leading=2)
    g, f = trajectories.shape[:2]
    if imagination.num_rollouts != g:
        raise ValueError(f"{where}: imagined {imagination.num_rollouts} futures for G = {g} trajectories")
    if imagination.horizon != f:
        raise ValueError(f"{where}: imagined {imagination.horizon} frames for trajectories of F = {f} poses")


WorldModelFactory = Callable[["DatasetStore | None", str], WorldModel]
"""Builds a named world model from the benchmark's dataset (``None`` when there is none) and the frame
the caller works in (a model that can imagine in either frame, like copy-last, imagines in it; one
with a native frame keeps its own and is converted by the caller)."""
CheckpointLoader = Callable[[Path], "WorldModel | None"]
"""Loads a world model from a checkpoint path, or returns ``None`` if the path is not its kind."""

_FACTORIES: dict[str, WorldModelFactory] = {}
_CHECKPOINT_LOADERS: list[CheckpointLoader] = []


def register_world_model(name: str, factory: WorldModelFactory) -> None:
    """Make ``name`` resolve to ``factory(data)`` in :func:`world_model_by_name`."""
    if name in _FACTORIES:
        raise ValueError(f"a world model named {name!r} is already registered")
    _FACTORIES[name] = factory


def register_checkpoint_loader(loader: CheckpointLoader) -> None:
    """Let :func:`load_world_model` try ``loader`` on paths that are not registered names."""
    _CHECKPOINT_LOADERS.append(loader)


def world_model_names() -> list[str]:
    """The registered names, sorted."""
    return sorted(_FACTORIES)


def world_model_by_name(name: str, data: DatasetStore | None = None, frame: str = "anchor") -> WorldModel:
    """The registered world model ``name``; ``data`` is the dataset it will be run on (the oracle needs it).

    ``frame`` is the convention the caller works in (see :data:`WorldModelFactory`); the
    model's own ``frame`` says which one it imagines in.
    """
    try:
        factory = _FACTORIES[name]
    except KeyError:
        raise ValueError(
            f"unknown world model {name!r}{did_you_mean(name, _FACTORIES)}; registered names are {world_model_names()}"
        ) from None
    return factory(data, check_frame(frame, f"world model {name!r}"))


def load_world_model(name_or_checkpoint: str | os.PathLike[str], data: DatasetStore | None = None, frame: str = "anchor") -> WorldModel:
    """A world model by registered name, else from a checkpoint file or folder.

    A name wins over a path of the same spelling; ``frame`` goes to a named model's factory
    (checkpoints imagine in the frame they were trained in). A path that does not exist, or that no
    registered checkpoint loader recognises, is a clear error naming it.
    """
    text = os.fspath(name_or_checkpoint)
    if text in _FACTORIES:
        return world_model_by_name(text, data, frame)
    path = Path(text)
    if not path.exists():
        raise FileNotFoundError(
            2,
            f"not a registered world model name{did_you_mean(text, _FACTORIES)} ({', '.join(world_model_names())}) "
            "and no checkpoint at that path",
            text,
        )
    for loader in _CHECKPOINT_LOADERS:
        model = loader(path)
        if model is not None:
            return model
    raise ValueError(
        f"{path}: no registered checkpoint loader recognises this world model checkpoint "
        f"(registered names: {', '.join(world_model_names())})"
    )
