"""Planner trajectories resampled to the 10 Hz states the PDM scorer works on.

A trajectory is 8 rear-axle poses at 0.5 s (anchor frame). Prepending the current pose
(the origin, yaw 0, at t = 0) gives 9 knots over 4 s; the scorer needs 41 states
(t = 0, 0.1, .., 4.0 s). The interpolation:

* ``x(t)``, ``y(t)``: cubic splines through the 9 knots whose first derivative at t = 0 is
  clamped to the ego's current velocity (its speed along +x, the anchor heading) and
  whose end is *not-a-knot* (so any motion with constant acceleration, or constant jerk,
  is reproduced exactly);
* ``yaw(t)``: a not-a-knot cubic spline through the unwrapped yaws.

Velocity and acceleration are the splines' first and second derivatives; longitudinal
and lateral acceleration are the acceleration vector projected on the heading and on
its left normal. NAVSIM instead tracks the trajectory with an LQR controller and a
kinematic bicycle model; we score the interpolated motion itself (see docs/pdm.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline

from adr1.data.clip import PLAN_POSES, SIM_DT
from adr1.planning.interface import PLAN_TIMES, check_trajectories

NUM_STATES = 41
"""States per scored trajectory: t = 0 .. 4 s at 10 Hz."""
STATE_TIMES = SIM_DT * np.arange(NUM_STATES)
"""float[41]: seconds after t of each state."""
KNOT_TIMES = np.concatenate([[0.0], PLAN_TIMES])
INTERPOLATION = ("10 Hz states from cubic splines through the origin pose at t=0 and the 8 poses: x(t), y(t) with the "
                 "first derivative at t=0 clamped to the current velocity and a not-a-knot end; yaw(t) not-a-knot "
                 "through the unwrapped yaws")
"""One-line description of :func:`interpolate_trajectories`, recorded in result files."""


@dataclass(frozen=True)
class EgoStates:
    """Ego motion of B trajectories at 10 Hz, anchor frame.

    ``poses`` float[B, 41, 3] rear-axle ``(x, y, yaw)`` with yaw unwrapped (continuous);
    ``velocity`` float[B, 41, 2] (m/s); ``speed`` float[B, 41] (m/s, >= 0);
    ``lon_accel`` / ``lat_accel`` float[B, 41] (m/s², along the heading / to its left).
    """

    poses: np.ndarray
    velocity: np.ndarray
    speed: np.ndarray
    lon_accel: np.ndarray
    lat_accel: np.ndarray

    def __len__(self) -> int:
        return int(self.poses.shape[0])


def interpolate_trajectories(trajectories: np.ndarray, ego_speed: float | np.ndarray) -> EgoStates:
    """The 41 states of each of ``trajectories`` float[B, 8, 3] (or one float[8, 3]).

    ``ego_speed`` (m/s) is the current speed, a scalar or float[B]; the motion starts at
    the origin heading +x with that speed.
    """
    traj = check_trajectories(trajectories)
    b = traj.shape[0]
    v0 = np.asarray(ego_speed, dtype=np.float64)
    if v0.ndim > 1 or (v0.ndim == 1 and v0.shape[0] != b):
        raise ValueError(f"interpolate_trajectories: ego_speed must be a scalar or float[{b}] (one per trajectory), "
                         f"got shape {v0.shape}")
    v0 = np.broadcast_to(v0, (b,))
    if not np.isfinite(v0).all():
        raise ValueError("interpolate_trajectories: ego_speed is NaN or infinite")
    knots = np.concatenate([np.zeros((b, 1, 3)), traj], axis=1)
    yaw = np.unwrap(knots[..., 2], axis=1)
    start_velocity = np.stack([v0, np.zeros(b)], axis=-1)
    xy = CubicSpline(KNOT_TIMES, knots[..., :2], axis=1, bc_type=((1, start_velocity), "not-a-knot"))
    heading = CubicSpline(KNOT_TIMES, yaw, axis=1, bc_type="not-a-knot")
    pos, vel, acc = xy(STATE_TIMES), xy(STATE_TIMES, 1), xy(STATE_TIMES, 2)
    h = heading(STATE_TIMES)
    c, s = np.cos(h), np.sin(h)
    return EgoStates(
        poses=np.concatenate([pos, h[..., None]], axis=-1),
        velocity=vel,
        speed=np.hypot(vel[..., 0], vel[..., 1]),
        lon_accel=c * acc[..., 0] + s * acc[..., 1],
        lat_accel=-s * acc[..., 0] + c * acc[..., 1],
    )


def sample_plan_poses(states_10hz: np.ndarray) -> np.ndarray:
    """The 8 planner poses float[..., 8, 3] (t = 0.5 .. 4 s) of 10 Hz poses float[..., 41, 3]."""
    step = round((PLAN_TIMES[0]) / SIM_DT)
    return states_10hz[..., step : step * PLAN_POSES + 1 : step, :]
