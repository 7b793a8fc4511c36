"""What a planner sees and what it returns.

A planner gets a :class:`PlannerInput` — what a perfect-perception stack knows at the
current time t (the clip's last history frame, ``H - 1``) — and returns a NAVSIM
trajectory: ``float[8, 3]`` rear-axle poses ``(x, y, yaw)`` at t + 0.5 s .. t + 4 s, in the
anchor frame (the ego frame at t: x forward, y left, metres; yaw radians counter-clockwise
from +x). Nothing after t enters a :class:`PlannerInput`.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from adr1.data.clip import COMMANDS, FRAME_DT, PLAN_POSES, AgentTable, Scenario
from adr1.occupancy.grid import GridSpec

PLAN_TIMES = FRAME_DT * np.arange(1, PLAN_POSES + 1)
"""float[8]: seconds after t of the poses of a planner trajectory (0.5 .. 4.0)."""


@dataclass(frozen=True)
class PlannerInput:
    """The planner's view at the current time t, all in the anchor frame.

    ``occupancy`` uint8[X, Y, Z] is the world's semantics at t (ego excluded) on ``grid``;
    ``ego_speed`` (m/s, along the heading) and ``ego_accel`` (m/s², along the heading) are
    the ego status at t; ``history_poses`` float[H, 3] the rear-axle poses of the history
    frames (the last is the origin); ``command`` one of ``left`` / ``straight`` / ``right``;
    ``route`` float[N, 2] the centreline the ego is to follow (m); ``speed_limit`` m/s;
    ``agents`` the agents at t (one row each, ``frame`` = H - 1, velocities in m/s);
    ``static_objects`` the static obstacles (``frame`` 0); ``drivable``, ``lanes`` and
    ``lane_centerlines`` the map, which only the privileged rule-based planner reads.
    """

    id: str
    grid: GridSpec
    occupancy: np.ndarray
    ego_speed: float
    ego_accel: float
    history_poses: np.ndarray
    command: str
    route: np.ndarray
    speed_limit: float
    agents: AgentTable
    static_objects: AgentTable
    drivable: object
    lanes: list
    lane_centerlines: list

    @classmethod
    def from_scenario(cls, scenario: Scenario) -> PlannerInput:
        """The input at the scenario's current time, read from history frames and the map only."""
        clip = scenario.clip
        now = clip.history - 1
        return cls(
            id=clip.id,
            grid=clip.grid,
            occupancy=clip.semantics[now].copy(),
            ego_speed=float(clip.ego_speed[now]),
            ego_accel=float(clip.ego_accel[now]),
            history_poses=np.asarray(clip.ego_poses[: clip.history], dtype=np.float64).copy(),
            command=clip.command,
            route=np.asarray(clip.route, dtype=np.float64).copy(),
            speed_limit=float(clip.speed_limit),
            agents=clip.agents.at_frame(now),
            static_objects=scenario.static_objects,
            drivable=scenario.drivable,
            lanes=list(scenario.lanes),
            lane_centerlines=list(scenario.lane_centerlines),
        )

    @property
    def command_index(self) -> int:
        """Index of ``command`` in ``COMMANDS`` (left 0, straight 1, right 2)."""
        return COMMANDS.index(self.command)


@runtime_checkable
class Planner(Protocol):
    """A planner: ``plan`` gives float[8, 3] poses for one input, ``plan_batch`` float[B, 8, 3]."""

    name: str

    def plan(self, inp: PlannerInput) -> np.ndarray: ...

    def plan_batch(self, inputs: Sequence[PlannerInput]) -> np.ndarray: ...


class SequentialPlanner(ABC):
    """Base for planners that plan one input at a time: subclasses define ``plan``; ``plan_batch`` stacks it."""

    name = "planner"

    @abstractmethod
    def plan(self, inp: PlannerInput) -> np.ndarray:
        """float[8, 3]: the trajectory for ``inp`` (anchor frame, see the module docstring)."""

    def plan_batch(self, inputs: Sequence[PlannerInput]) -> np.ndarray:
        """float[B, 8, 3]: one trajectory per input."""
        if not inputs:
            return np.zeros((0, PLAN_POSES, 3))
        return np.stack([self.plan(inp) for inp in inputs])


def check_trajectories(trajectories: object, where: str = "trajectories") -> np.ndarray:
    """``trajectories`` as float64[B, 8, 3] (a single float[8, 3] becomes B = 1).

    Raises ``ValueError`` naming ``where`` for anything that is not a finite array of
    8 poses ``(x, y, yaw)`` per trajectory.
    """
    try:
        arr = np.asarray(trajectories, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{where}: not a numeric array of poses ({err})") from None
    given = tuple(arr.shape)
    if arr.ndim == 2:
        arr = arr[None]
    if arr.ndim != 3 or arr.shape[1:] != (PLAN_POSES, 3):
        raise ValueError(
            f"{where}: must be float[{PLAN_POSES}, 3] or float[B, {PLAN_POSES}, 3] poses (x, y, yaw) at 0.5 s steps, got shape {given}"
        )
    if not np.isfinite(arr).all():
        b, k, c = (int(i) for i in np.argwhere(~np.isfinite(arr))[0])
        raise ValueError(f"{where}: trajectory {b} pose {k} field {'xy'[c] if c < 2 else 'yaw'} is NaN or infinite")
    return arr
