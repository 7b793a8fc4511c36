"""What the ego would actually drive: a plan tracked by LQR on a kinematic bicycle at 10 Hz.

NAVSIM v1 does not score a planner's poses; it scores what nuPlan's closed-loop machinery
makes of them (``PDMSimulator``: a batched LQR tracker and kinematic bicycle model,
nuPlan v1.2's algorithm and parameters). This module is that simulation, written from its
maths, for B plans at once. Frames: the anchor frame (x forward, y left, m; yaw rad
counter-clockwise from +x); states refer to the rear-axle centre; time step ``dt`` = 0.1 s.

**Reference.** The 41 reference poses ``p_0..p_40`` of
:func:`~adr1.planning.trajectory.reference_poses`. From their 40 displacements two
regularised least-squares fits give a speed profile and a curvature profile
(:func:`fit_speed_and_curvature`):

* speed: unknowns ``v_0`` and accelerations ``a_0..a_38``; model ``Δp_j ≈ dt · v_j ·
  (cos ψ_j, sin ψ_j)`` with ``v_j = v_0 + dt Σ_{i<j} a_i`` and ``ψ_j`` the reference yaw at
  the start of displacement ``j``; penalty ``λ_jerk (Σ_{i<37} a_i² + (a_38 − a_37)²)``
  (λ_jerk = 1e-4). nuPlan's own tracker penalises the jerk ``Σ (a_{i+1} − a_i)²``; NAVSIM's
  batch version builds its difference matrix with an overwrite that leaves this penalty,
  and it is NAVSIM's that scores, so it is reproduced;
* curvature: unknowns ``κ_0`` and rates ``κ'_0..κ'_38``; model ``Δψ_j ≈ dt · v_j · κ_j``
  (``Δψ`` wrapped to (−π, π]) with ``κ_j = κ_0 + dt Σ_{i<j} κ'_i``; penalty
  ``λ_curv Σ κ'_i² + 1e-10 κ_0²`` (λ_curv = 1e-2; the tiny weight keeps a standstill
  solvable).

**Controller** (at each step ``k`` = 0..39, from the simulated state ``(x, y, ψ, v, a, δ)``;
horizon N = 10 steps):

* *stopping*: when the reference speed ``v_ref = v_{min(k+N, 39)}`` and ``v`` are both at
  most 0.2 m/s: acceleration ``−0.5 (v − v_ref)``, steering rate 0;
* otherwise *longitudinal LQR*: with ``v_N = v + N dt · u`` and weights q = 10, r = 1,
  ``u = −q N dt (v − v_ref) / (q (N dt)² + r)``;
* and *lateral LQR*: error state ``e = (lateral error, heading error, δ)`` of the rear
  axle relative to reference pose ``p_k``; the small-angle dynamics ``ė_lat = v e_ψ``,
  ``ė_ψ = v (δ / L − κ)``, ``δ̇ = δ_rate``, Euler-discretised along the speeds
  ``v + i dt u`` and curvatures ``κ_{min(k+i, 39)}`` (i = 0..N−1) with the steering rate held,
  compose to ``e_N = A e + B δ_rate + g``; then
  ``δ_rate = −Bᵀ Q ē / (Bᵀ Q B + R)`` with ``ē = A e + g`` (angles wrapped),
  Q = diag(1, 10, 0), R = 1.

**Bicycle** (wheelbase L, 3.089 m for NAVSIM's vehicle): the commands pass first-order
lags, ``a ← a + dt/(dt + 0.2 s) (u − a)`` and the steering rate scaled by
``dt/(dt + 0.05 s)``; then one explicit Euler step with the state before it:
``x += v cos ψ dt``, ``y += v sin ψ dt``, ``ψ += v tan δ / L dt``, ``v += a dt``,
``δ ← clip(δ + δ_rate dt, ±π/3)``. The tracked acceleration is that lagged ``a``; the
lateral acceleration of a kinematic bicycle is 0.

The initial state is the origin with the ego's speed and acceleration along +x and a
straight wheel (``δ = 0``), as NAVSIM builds it from a log (nuPlan's database holds no
steering angle).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from adr1.config import Config, ConfigError, require_non_negative, require_positive
from adr1.data.clip import SIM_DT
from adr1.occupancy.ego import NAVSIM_EGO
from adr1.planning.trajectory import NUM_STATES, EgoStates, reference_poses

TRACKER = (
    "nuPlan v1.2 / NAVSIM v1.1 simulation: LQR tracker (longitudinal + lateral) on a kinematic bicycle model "
    "at 10 Hz, reference poses linear in time between the plan's poses"
)
"""One-line description of :func:`track_trajectories`, recorded in result files."""


@dataclass(frozen=True)
class TrackerConfig(Config):
    """nuPlan v1.2's tracker and motion-model parameters (``lqr.py``, ``kinematic_bicycle.py``; NAVSIM's batch copies)."""

    q_longitudinal: float = 10.0
    """Weight of the longitudinal LQR's speed error."""
    r_longitudinal: float = 1.0
    """Weight of the longitudinal LQR's acceleration input."""
    q_lateral: tuple[float, float, float] = (1.0, 10.0, 0.0)
    """Weights of lateral error (m), heading error (rad) and steering angle (rad)."""
    r_lateral: float = 1.0
    """Weight of the lateral LQR's steering-rate input."""
    tracking_horizon: int = 10
    """Steps ahead the LQR objectives look."""
    jerk_penalty: float = 1e-4
    """Regularisation of the jerk when the reference's acceleration is fitted."""
    curvature_rate_penalty: float = 1e-2
    """Regularisation of the curvature rate when the reference's curvature is fitted."""
    initial_curvature_penalty: float = 1e-10
    """Regularisation of the initial curvature in that fit."""
    stopping_gain: float = 0.5
    """1/s: the proportional stopping controller's gain."""
    stopping_speed: float = 0.2
    """m/s: at or below this (reference and ego) the stopping controller replaces LQR."""
    max_steering_angle: float = np.pi / 3
    """rad: the steering angle is clipped here."""
    accel_time_constant: float = 0.2
    """s: first-order lag of the acceleration command."""
    steering_time_constant: float = 0.05
    """s: first-order lag of the steering command."""

    def __post_init__(self) -> None:
        require_positive(
            self,
            "q_longitudinal",
            "r_longitudinal",
            "r_lateral",
            "tracking_horizon",
            "stopping_gain",
            "max_steering_angle",
            "accel_time_constant",
            "steering_time_constant",
        )
        require_non_negative(self, "jerk_penalty", "curvature_rate_penalty", "initial_curvature_penalty", "stopping_speed")
        if len(self.q_lateral) != 3 or any(not q >= 0 for q in self.q_lateral):
            raise ConfigError(f"TrackerConfig.q_lateral must be three weights >= 0, got {self.q_lateral}")


def _wrap(angle: np.ndarray) -> np.ndarray:
    """Angles (rad) wrapped to (−π, π]."""
    return np.arctan2(np.sin(angle), np.cos(angle))


def _integrate(initial: np.ndarray, derivatives: np.ndarray, dt: float) -> np.ndarray:
    """float[B, M+1]: ``initial`` float[B] followed by its Euler integral of ``derivatives`` float[B, M]."""
    return initial[:, None] + np.concatenate([np.zeros((initial.shape[0], 1)), np.cumsum(derivatives * dt, axis=1)], axis=1)


def _regularised_least_squares(a: np.ndarray, y: np.ndarray, penalty: np.ndarray) -> np.ndarray:
    """float[B, n]: ``argmin_x |a x − y|² + xᵀ penalty x`` for ``a`` float[B, m, n], ``y`` float[B, m], ``penalty`` float[n, n]."""
    at = np.swapaxes(a, 1, 2)
    return np.linalg.solve(at @ a + penalty, (at @ y[..., None]))[..., 0]


def fit_speed_and_curvature(
    poses: np.ndarray, config: TrackerConfig = TrackerConfig(), dt: float = SIM_DT
) -> tuple[np.ndarray, np.ndarray]:
    """``(speed, curvature)`` float[B, M] (m/s, 1/m) fitted to ``poses`` float[B, M+1, 3] sampled every ``dt`` s.

    Entry ``j`` belongs to the displacement from pose ``j`` to ``j + 1`` (see the module
    docstring for the two least-squares problems). Speed is signed: negative along a
    stretch driven backwards.
    """
    b, m = poses.shape[0], poses.shape[1] - 1
    dxy = np.diff(poses[..., :2], axis=1).reshape(b, 2 * m)
    yaw = poses[:, :-1, 2]
    direction = np.stack([np.cos(yaw), np.sin(yaw)], axis=-1).reshape(b, 2 * m)
    rows = np.repeat(np.arange(m), 2)
    lower = np.arange(m)[None, :] <= rows[:, None]
    design = np.where(lower, direction[..., None] * dt**2, 0.0)
    design[..., 0] = direction * dt
    penalised = np.zeros((m - 2, m))
    penalised[np.arange(m - 2), np.arange(1, m - 1)] = -1.0
    penalised[-1, -1] = 1.0
    x = _regularised_least_squares(design, dxy, config.jerk_penalty * penalised.T @ penalised)
    speed = _integrate(x[:, 0], x[:, 1:], dt)

    dyaw = _wrap(np.diff(poses[..., 2], axis=1))
    design = np.where(np.tri(m, dtype=bool)[None], speed[:, :, None] * dt**2, 0.0)
    design[..., 0] = speed * dt
    penalty = config.curvature_rate_penalty * np.eye(m)
    penalty[0, 0] = config.initial_curvature_penalty
    x = _regularised_least_squares(design, dyaw, penalty)
    return speed, _integrate(x[:, 0], x[:, 1:], dt)


def _lateral_steering_rate(
    lateral: np.ndarray,
    heading: np.ndarray,
    steering: np.ndarray,
    speeds: np.ndarray,
    curvatures: np.ndarray,
    wheelbase: float,
    config: TrackerConfig,
    dt: float,
    later: np.ndarray,
) -> np.ndarray:
    """float[B]: the lateral LQR's steering rate (rad/s) for the error state (m, rad, rad; float[B] each) along
    the horizon's speeds and curvatures float[B, N]; ``later`` float[N, N] sums what follows a
    step (``(v @ later)_j = Σ_{i>j} v_i``).

    Step ``i`` maps ``e`` to ``M_i e + (0, 0, dt) δ_rate + (0, −v_i κ_i dt, 0)`` with
    ``M_i = [[1, α_i, 0], [0, 1, β_i], [0, 0, 1]]``, ``α_i = v_i dt``, ``β_i = v_i dt / L``.
    These unit upper-triangular matrices compose in closed form: with ``w_j = Σ_{i>j} v_i``
    (the speeds after step ``j``), ``A = [[1, Σα, Σ_j β_j dt w_j], [0, 1, Σβ], [0, 0, 1]]``,
    ``B = dt (Σ_j j β_j dt w_j, Σ_j j β_j, N)`` and ``g = −dt Σ_j v_j κ_j (dt w_j, 1, 0)``.
    """
    n = speeds.shape[1]
    after = speeds @ later
    beta_scale = dt / wheelbase
    coupled = speeds * after
    turning = speeds * curvatures
    steps = np.arange(n, dtype=np.float64)
    lat = (
        lateral
        + dt * speeds.sum(axis=1) * heading
        + beta_scale * dt * coupled.sum(axis=1) * steering
        - dt * dt * (turning * after).sum(axis=1)
    )
    head = _wrap(heading + beta_scale * speeds.sum(axis=1) * steering - dt * turning.sum(axis=1))
    steer = _wrap(steering)
    b_lat = dt * beta_scale * dt * (coupled @ steps)
    b_head = dt * beta_scale * (speeds @ steps)
    b_steer = dt * n
    q_lat, q_head, q_steer = config.q_lateral
    return -(q_lat * b_lat * lat + q_head * b_head * head + q_steer * b_steer * steer) / (
        q_lat * b_lat * b_lat + q_head * b_head * b_head + q_steer * b_steer * b_steer + config.r_lateral
    )


def track_trajectories(
    trajectories: np.ndarray,
    ego_speed: float | np.ndarray,
    ego_accel: float | np.ndarray = 0.0,
    wheelbase: float = NAVSIM_EGO.wheelbase,
    config: TrackerConfig = TrackerConfig(),
) -> EgoStates:
    """The 41 tracked states of each of ``trajectories`` float[B, 8, 3] (or one float[8, 3]).

    ``ego_speed`` (m/s) and ``ego_accel`` (m/s²) are the current speed and acceleration
    along +x, scalars or float[B]; the ego starts at the origin, heading +x, wheels straight.
    """
    ref = reference_poses(trajectories)
    b = ref.shape[0]
    initial = []
    for name, value in (("ego_speed", ego_speed), ("ego_accel", ego_accel)):
        arr = np.asarray(value, dtype=np.float64)
        if arr.ndim > 1 or (arr.ndim == 1 and arr.shape[0] != b):
            raise ValueError(f"track_trajectories: {name} must be a scalar or float[{b}] (one per trajectory), got shape {arr.shape}")
        if not np.isfinite(arr).all():
            raise ValueError(f"track_trajectories: {name} is NaN or infinite")
        initial.append(np.broadcast_to(arr, (b,)).copy())
    dt, horizon = SIM_DT, config.tracking_horizon
    if horizon < 2:
        raise ConfigError(f"TrackerConfig.tracking_horizon must be at least 2 (else steering cannot act), got {horizon}")
    ref_speed, ref_curvature = fit_speed_and_curvature(ref, config, dt)
    last = ref_speed.shape[1] - 1
    steps = np.arange(NUM_STATES - 1)
    targets = ref_speed[:, np.minimum(steps + horizon, last)]
    curvatures = ref_curvature[:, np.minimum(steps[:, None] + np.arange(horizon)[None], last)]
    ref_x, ref_y, ref_cos, ref_sin, ref_yaw = ref[..., 0], ref[..., 1], np.cos(ref[..., 2]), np.sin(ref[..., 2]), ref[..., 2]
    offsets = dt * np.arange(horizon)[None]
    later = np.tril(np.ones((horizon, horizon)), k=-1)
    lon_gain = config.q_longitudinal * horizon * dt / (config.q_longitudinal * (horizon * dt) ** 2 + config.r_longitudinal)
    accel_gain = dt / (dt + config.accel_time_constant)
    steer_gain = dt / (dt + config.steering_time_constant)
    x, y, yaw, v, a, steer = np.zeros(b), np.zeros(b), np.zeros(b), initial[0], initial[1], np.zeros(b)
    states = [(x, y, yaw, v, a, steer)]
    for k in range(NUM_STATES - 1):
        speed_error = v - targets[:, k]
        stopping = (targets[:, k] <= config.stopping_speed) & (v <= config.stopping_speed)
        lqr = -lon_gain * speed_error
        accel_cmd = np.where(stopping, -config.stopping_gain * speed_error, lqr)
        dx, dy = x - ref_x[:, k], y - ref_y[:, k]
        rate_cmd = _lateral_steering_rate(
            -dx * ref_sin[:, k] + dy * ref_cos[:, k],
            _wrap(yaw - ref_yaw[:, k]),
            steer,
            v[:, None] + offsets * lqr[:, None],
            curvatures[:, k],
            wheelbase,
            config,
            dt,
            later,
        )
        a = a + accel_gain * (accel_cmd - a)
        rate = np.where(stopping, 0.0, steer_gain * rate_cmd)
        x, y, yaw = x + v * np.cos(yaw) * dt, y + v * np.sin(yaw) * dt, yaw + v * np.tan(steer) / wheelbase * dt
        v = v + a * dt
        steer = np.clip(steer + rate * dt, -config.max_steering_angle, config.max_steering_angle)
        states.append((x, y, yaw, v, a, steer))
    x, y, yaw, v, a, steer = (np.stack(s, axis=1) for s in zip(*states))
    return EgoStates(
        poses=np.stack([x, y, yaw], axis=-1),
        velocity=v[..., None] * np.stack([np.cos(yaw), np.sin(yaw)], axis=-1),
        speed=np.abs(v),
        lon_accel=a,
        lat_accel=np.zeros_like(a),
        steering=steer,
    )
