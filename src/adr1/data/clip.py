"""The data model: :class:`Clip` (a training / evaluation window) and :class:`Scenario`.

Everything in a clip is in its *anchor frame*: the ego frame at the current time t, the
last history frame (x forward, y left, z up, metres; yaw radians counter-clockwise from +x).
Frames are 0.5 s apart; frame ``history - 1`` is t.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from adr1.occupancy.grid import GridSpec

HISTORY = 4
"""H: history frames, t-1.5 s .. t."""
FUTURE = 6
"""F: future frames, t+0.5 s .. t+3 s."""
FRAME_DT = 0.5
"""Seconds between clip frames (2 Hz keyframes)."""
SIM_DT = 0.1
"""Seconds between simulation / scoring states (10 Hz)."""
PLAN_POSES = 8
"""Poses in a planner trajectory (NAVSIM: 8 at 0.5 s, 4 s)."""

FailureType = Literal["none", "offroad", "static", "dynamic"]
FAILURE_TYPES: tuple[str, ...] = ("none", "offroad", "static", "dynamic")
COMMANDS: tuple[str, ...] = ("left", "straight", "right")
COMMAND_LATERAL_THRESHOLD_M = 2.0
"""NAVSIM's driving-command rule: a final lateral offset beyond this (m) is a turn."""


def driving_command(final_lateral_offset_m: float) -> str:
    """The driving command for a route whose end lies ``final_lateral_offset_m`` to the left.

    The offset is the lateral (y, metres, positive to the left) coordinate of the route's
    final point in the anchor frame. NAVSIM rule: above +2 m is ``left``, below -2 m is
    ``right``, anything in between (2 m included) is ``straight``.
    """
    offset = float(final_lateral_offset_m)
    if offset != offset:
        raise ValueError("driving_command: the final lateral offset is NaN")
    if offset > COMMAND_LATERAL_THRESHOLD_M:
        return "left"
    if offset < -COMMAND_LATERAL_THRESHOLD_M:
        return "right"
    return "straight"


@dataclass
class AgentTable:
    """Agent states as flat columns, one row per (frame, agent).

    ``frame`` int32[N] (clip frame index, or 10 Hz step for scenario futures), ``id``
    int32[N] (stable across a clip; matches ``Clip.instances``), ``cls`` uint8[N] (class
    id), ``center`` float32[N, 3] (box centre, m), ``size`` float32[N, 3] (length, width,
    height, m), ``yaw`` float32[N] (rad), ``velocity`` float32[N, 2] (m/s, anchor frame).
    """

    frame: np.ndarray
    id: np.ndarray
    cls: np.ndarray
    center: np.ndarray
    size: np.ndarray
    yaw: np.ndarray
    velocity: np.ndarray

    FIELDS = ("frame", "id", "cls", "center", "size", "yaw", "velocity")

    @classmethod
    def empty(cls) -> AgentTable:
        """A table with no rows."""
        return cls(
            frame=np.zeros(0, np.int32), id=np.zeros(0, np.int32), cls=np.zeros(0, np.uint8),
            center=np.zeros((0, 3), np.float32), size=np.zeros((0, 3), np.float32),
            yaw=np.zeros(0, np.float32), velocity=np.zeros((0, 2), np.float32),
        )

    def __len__(self) -> int:
        return int(self.frame.shape[0])

    def select(self, rows: np.ndarray) -> AgentTable:
        """The rows picked by a boolean mask or index array."""
        return AgentTable(**{f: getattr(self, f)[rows] for f in self.FIELDS})

    def at_frame(self, frame: int) -> AgentTable:
        """Rows of one frame."""
        return self.select(self.frame == frame)


@dataclass
class Failure:
    """What a counterfactual clip is made to show: type, first failing frame, target (x, y)."""

    type: FailureType
    frame: int
    target: tuple[float, float]


@dataclass
class Clip:
    """One window of T = H + F frames in the anchor frame.

    Arrays: ``semantics`` uint8[T, X, Y, Z] (world without the ego), ``ego`` bool[T, X, Y, Z],
    ``valid`` bool[T, X, Y, Z], ``instances`` int32[T, X, Y, Z] (0 = none), ``ego_poses``
    float32[T, 3], ``ego_speed`` float32[T] (m/s), ``ego_accel`` float32[T] (m/s^2, along
    the heading), ``route`` float32[N, 2] (centreline polyline the ego follows, m).
    ``command`` is one of ``COMMANDS``; ``speed_limit`` in m/s.
    """

    id: str
    grid: GridSpec
    semantics: np.ndarray
    ego: np.ndarray
    valid: np.ndarray
    instances: np.ndarray
    ego_poses: np.ndarray
    ego_speed: np.ndarray
    ego_accel: np.ndarray
    command: str
    agents: AgentTable
    speed_limit: float
    route: np.ndarray
    source: str
    history: int = HISTORY
    failure: Failure | None = None
    tags: tuple[str, ...] = field(default_factory=tuple)

    @property
    def num_frames(self) -> int:
        """T."""
        return int(self.semantics.shape[0])

    @property
    def future(self) -> int:
        """F = T - H."""
        return self.num_frames - self.history

    @property
    def failure_type(self) -> str:
        """``none`` for a safe clip, else the failure's type."""
        return "none" if self.failure is None else self.failure.type


@dataclass
class Scenario:
    """A clip plus what closed-loop scoring needs, all in the clip's anchor frame.

    ``drivable`` is the drivable area (a shapely geometry), ``lanes`` the lane polygons,
    ``lane_centerlines`` a list of float[N, 2] polylines, ``agent_futures`` the true
    future of every agent and static obstacle at 10 Hz for 4 s (``frame`` = 10 Hz step,
    0 = t), ``expert_trajectory`` float[8, 3] poses at 0.5 s, and ``static_objects`` the
    static obstacles on and beside the road (barriers, cones, parked construction gear)
    as boxes with ``frame`` 0.
    """

    clip: Clip
    drivable: object
    lanes: list
    lane_centerlines: list[np.ndarray]
    agent_futures: AgentTable
    static_objects: AgentTable
    expert_trajectory: np.ndarray
