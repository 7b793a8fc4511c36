"""Planner trajectories as the 10 Hz reference the PDM scorer's tracker follows, and tracked states.

A trajectory is 8 rear-axle poses at 0.5 s (anchor frame). Prepending the current pose
(the origin, yaw 0, at t = 0) gives 9 knots over 4 s; the scorer works on 41 states
(t = 0, 0.1, .., 4.0 s). As in NAVSIM (which builds a nuPlan ``InterpolatedTrajectory``
from the current ego state and the poses and samples it at 10 Hz), the reference poses are
the knots interpolated linearly in time: ``x`` and ``y`` piecewise linear, ``yaw`` piecewise
linear in the unwrapped yaws (each step turns the short way). Velocities and accelerations
given with the poses are ignored: the tracker (:mod:`adr1.planning.tracking`) estimates
them from the poses, and the states the scorer judges (:class:`EgoStates`) are what the
tracker and its kinematic bicycle make of them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from adr1.data.clip import PLAN_POSES, SIM_DT
from adr1.planning.interface import PLAN_TIMES, check_trajectories

NUM_STATES = 41
"""States per scored trajectory: t = 0 .. 4 s at 10 Hz."""
STATE_TIMES = SIM_DT * np.arange(NUM_STATES)
"""float[41]: seconds after t of each state."""
KNOT_TIMES = np.concatenate([[0.0], PLAN_TIMES])
"""float[9]: seconds after t of the origin pose and the 8 planner poses."""


@dataclass(frozen=True)
class EgoStates:
    """Ego motion of B trajectories at 10 Hz, anchor frame.

    ``poses`` float[B, 41, 3] rear-axle ``(x, y, yaw)`` with yaw unwrapped (continuous);
    ``velocity`` float[B, 41, 2] (m/s, anchor frame; along the heading, negative when
    reversing); ``speed`` float[B, 41] (m/s, >= 0); ``lon_accel`` / ``lat_accel``
    float[B, 41] (m/s², along the heading / to its left); ``steering`` float[B, 41] (rad,
    front-wheel angle, positive to the left).
    """

    poses: np.ndarray
    velocity: np.ndarray
    speed: np.ndarray
    lon_accel: np.ndarray
    lat_accel: np.ndarray
    steering: np.ndarray

    def __len__(self) -> int:
        return int(self.poses.shape[0])


def reference_poses(trajectories: np.ndarray) -> np.ndarray:
    """float[B, 41, 3]: the 10 Hz reference poses of ``trajectories`` float[B, 8, 3] (or one float[8, 3]).

    Linear in time between the origin at t = 0 and the poses at 0.5 .. 4 s, yaw unwrapped
    first; state 5k is pose k (state 0 the origin).
    """
    traj = check_trajectories(trajectories)
    knots = np.concatenate([np.zeros((traj.shape[0], 1, 3)), traj], axis=1)
    knots[..., 2] = np.unwrap(knots[..., 2], axis=1)
    step = round(PLAN_TIMES[0] / SIM_DT)
    w = (np.arange(step) / step)[None, :, None]
    inner = knots[:, :-1, None] * (1.0 - w) + knots[:, 1:, None] * w
    return np.concatenate([inner.reshape(traj.shape[0], -1, 3), knots[:, -1:]], axis=1)


def sample_plan_poses(states_10hz: np.ndarray) -> np.ndarray:
    """The 8 planner poses float[..., 8, 3] (t = 0.5 .. 4 s) of 10 Hz poses float[..., 41, 3]."""
    step = round((PLAN_TIMES[0]) / SIM_DT)
    return states_10hz[..., step : step * PLAN_POSES + 1 : step, :]
