"""The blending kinematic model of Counterfactual Synthesis and the limits its trajectories obey.

Supplementary B of the paper: the future rear-axle position at frame ``k = 1..K`` is

    p_k = (1 - g_k) * p_inertial(k) + g_k * p_intercept(k) + noise,    g_k = (k / K)^2

* ``p_inertial(k)``: the ego keeps its current speed and yaw rate (constant turn rate and
  velocity from the current pose; the yaw rate is the last history step's), so the
  manoeuvre starts from the ego's momentum, on a curve as on a straight road;
* ``p_intercept(k) = p_0 + (k / k*) (aim - p_0)``: the straight line from the current
  position that reaches the aim point at the planned impact frame ``k*`` and carries on at
  that pace afterwards (the non-reactive ego does not stop at an impact);
* ``noise``: i.i.d. Gaussian, ``sigma`` metres per coordinate per pose.

With ``k* = K`` the last pose lies on the aim point; with ``k* < K`` the blend still lags
the intercept line at ``k*`` and the failure, if any, is found by geometric verification.
Headings are the path tangent (central differences of positions, the last segment's
direction at the end). Frames are ``dt`` = 0.5 s apart; all values in the anchor frame.

Motion profiles are computed from the poses alone (``p_0`` = the current pose, ``v_0`` its
logged speed): the speed of frame ``k`` is ``|p_k - p_{k-1}| / dt``, the longitudinal
acceleration ``(v_k - v_{k-1}) / dt``, the curvature the change of segment direction over
the mean of the two segment lengths (``2 * angle / length`` for the first segment, which
leaves the current heading), and the lateral acceleration the mean speed squared times the
curvature. Those are also the speeds and accelerations stored in a counterfactual clip.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from adr1.counterfactual.config import KinematicLimits
from adr1.occupancy.warp import wrap_angle

MIN_SEGMENT = 0.05
"""Metres: a step shorter than this keeps the previous heading (a standing ego has no tangent)."""
LIMIT_TOLERANCE = 1e-6
"""Relative slack on the limit checks (float32 storage of poses)."""


@dataclass(frozen=True)
class EgoState:
    """The ego at the current time t in the anchor frame.

    ``x, y`` rear-axle position (m), ``yaw`` heading (rad), ``speed`` (m/s, >= 0),
    ``yaw_rate`` (rad/s, counter-clockwise positive).
    """

    x: float
    y: float
    yaw: float
    speed: float
    yaw_rate: float = 0.0

    @property
    def position(self) -> np.ndarray:
        """float64[2]: ``(x, y)``."""
        return np.array([self.x, self.y], dtype=np.float64)

    @property
    def pose(self) -> np.ndarray:
        """float64[3]: ``(x, y, yaw)``."""
        return np.array([self.x, self.y, self.yaw], dtype=np.float64)


def blend_weights(horizon: int) -> np.ndarray:
    """``g_k = (k / K)^2`` for ``k = 1..K``: float64[K]."""
    if horizon < 1:
        raise ValueError(f"the horizon K must be at least 1 frame, got {horizon}")
    return (np.arange(1, horizon + 1, dtype=np.float64) / horizon) ** 2


def inertial_positions(state: EgoState, horizon: int, dt: float) -> np.ndarray:
    """Positions float64[K, 2] at ``k * dt`` when speed and yaw rate stay constant."""
    tau = np.arange(1, horizon + 1, dtype=np.float64) * dt
    v, w, yaw = float(state.speed), float(state.yaw_rate), float(state.yaw)
    if abs(w) < 1e-6:
        dx, dy = v * tau * np.cos(yaw), v * tau * np.sin(yaw)
    else:
        dx = (v / w) * (np.sin(yaw + w * tau) - np.sin(yaw))
        dy = (v / w) * (np.cos(yaw) - np.cos(yaw + w * tau))
    return np.stack([state.x + dx, state.y + dy], axis=1)


def intercept_positions(state: EgoState, aim: np.ndarray, impact_frame: int, horizon: int) -> np.ndarray:
    """Positions float64[K, 2] on the straight line from ``p_0`` that reaches ``aim`` at frame ``impact_frame``."""
    if not 1 <= impact_frame <= horizon:
        raise ValueError(f"the impact frame must be in 1..{horizon}, got {impact_frame}")
    p0 = state.position
    frac = np.arange(1, horizon + 1, dtype=np.float64) / impact_frame
    return p0[None, :] + frac[:, None] * (np.asarray(aim, dtype=np.float64)[None, :2] - p0[None, :])


def blend_positions(
    state: EgoState,
    aim: np.ndarray,
    impact_frame: int,
    horizon: int,
    dt: float,
    noise_sigma: float = 0.0,
    rng: np.random.Generator | None = None,
) -> np.ndarray:
    """The blended future positions float64[K, 2] (see the module docstring)."""
    g = blend_weights(horizon)[:, None]
    p = (1.0 - g) * inertial_positions(state, horizon, dt) + g * intercept_positions(state, aim, impact_frame, horizon)
    if noise_sigma > 0:
        if rng is None:
            raise ValueError("blend_positions: noise_sigma > 0 needs a seeded rng")
        p = p + rng.normal(0.0, noise_sigma, size=p.shape)
    return p


def path_headings(start: EgoState, positions: np.ndarray) -> np.ndarray:
    """Tangent headings float64[K] of the path ``p_0, p_1..p_K`` at ``p_1..p_K``.

    Central differences inside, the last segment's direction at the end; where the two
    neighbours are closer than :data:`MIN_SEGMENT` the previous heading is kept.
    """
    pts = np.concatenate([start.position[None], np.asarray(positions, dtype=np.float64)], axis=0)
    n = pts.shape[0] - 1
    yaw = np.empty(n)
    previous = float(start.yaw)
    for k in range(1, n + 1):
        step = pts[min(k + 1, n)] - pts[k - 1]
        if np.hypot(*step) >= MIN_SEGMENT:
            previous = float(np.arctan2(step[1], step[0]))
        yaw[k - 1] = previous
    return yaw


def blend_trajectory(
    state: EgoState,
    aim: np.ndarray,
    impact_frame: int,
    horizon: int,
    dt: float,
    noise_sigma: float = 0.0,
    rng: np.random.Generator | None = None,
) -> np.ndarray:
    """Future rear-axle poses float64[K, 3] ``(x, y, yaw)`` of the blending model."""
    positions = blend_positions(state, aim, impact_frame, horizon, dt, noise_sigma, rng)
    return np.concatenate([positions, path_headings(state, positions)[:, None]], axis=1)


@dataclass(frozen=True)
class MotionProfile:
    """Per future frame ``k = 1..K``: ``speed`` m/s, ``accel`` m/s^2 (longitudinal),
    ``curvature`` 1/m (signed, left positive), ``lat_accel`` m/s^2 (magnitude)."""

    speed: np.ndarray
    accel: np.ndarray
    curvature: np.ndarray
    lat_accel: np.ndarray


def motion_profile(start: EgoState, poses: np.ndarray, dt: float) -> MotionProfile:
    """Speeds, accelerations and curvatures of future poses float[K, 2+] (see the module docstring)."""
    pts = np.concatenate([start.position[None], np.asarray(poses, dtype=np.float64)[:, :2]], axis=0)
    steps = np.diff(pts, axis=0)
    length = np.hypot(steps[:, 0], steps[:, 1])
    speed = length / dt
    accel = np.diff(np.concatenate([[float(start.speed)], speed])) / dt
    curvature = np.zeros_like(length)
    direction = float(start.yaw)
    for k, (step, s) in enumerate(zip(steps, length)):
        if s < MIN_SEGMENT:
            continue
        heading = float(np.arctan2(step[1], step[0]))
        turn = float(wrap_angle(heading - direction))
        arc = 0.5 * s if k == 0 else 0.5 * (length[k - 1] + s)
        curvature[k] = turn / max(arc, MIN_SEGMENT)
        direction = heading
    mean_speed = 0.5 * (np.concatenate([[float(start.speed)], speed[:-1]]) + speed)
    return MotionProfile(speed=speed, accel=accel, curvature=curvature, lat_accel=mean_speed**2 * np.abs(curvature))


def limit_violation(profile: MotionProfile, limits: KinematicLimits) -> str | None:
    """The first limit a profile breaks (``speed``, ``long_accel``, ``curvature``, ``lat_accel``), or ``None``."""
    slack = 1.0 + LIMIT_TOLERANCE
    if np.any(profile.speed > limits.max_speed * slack):
        return "speed"
    if np.any(np.abs(profile.accel) > limits.max_long_accel * slack):
        return "long_accel"
    if np.any(np.abs(profile.curvature) > limits.max_curvature * slack):
        return "curvature"
    if np.any(profile.lat_accel > limits.max_lat_accel * slack):
        return "lat_accel"
    return None
