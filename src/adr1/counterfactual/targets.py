"""Step 2 of Counterfactual Synthesis: target points, one family per failure mode.

All points are ``(x, y)`` metres in the anchor frame, read off the decomposed current frame:

* **off-road** — column centres whose surface (lowest non-free voxel) is non-drivable and
  that lie ``offroad_depth`` metres outside the drivable area (distance to the nearest
  drivable column centre), just outside the nearest drivable boundary; columns with a
  static obstacle at body height are left out (they make static failures);
* **static** — column centres holding a static-obstacle voxel (others, barrier, cone,
  manmade, vegetation) at the ego body's height on flat ground, grouped into obstacles by
  8-connected BEV components; per obstacle, its nearest reachable column and one random one;
* **dynamic** — each dynamic agent's constant-velocity box centre at the planned impact
  frame ``k*``: ``centre + velocity * k* * dt``.

Only targets the ego can plausibly reach are kept: ahead (within ``max_bearing`` of the
heading), within the grid, within reach of the horizon at the speed and acceleration limits,
and on a circular arc tangent to the current heading whose curvature and lateral acceleration
(at the current speed) stay within the limits; of those, the nearest ``max_targets`` objects.
Each target is paired with every impact frame ``k* = 1..K`` whose straight-line pace to its
aim point, ``|aim - p_0| / (k* dt)``, is under the speed cap and differs from the current
speed by at most what the acceleration limit allows on average over the horizon
(``max_long_accel * K * dt / 2``). These filters only prune; the kinematic limits are
checked on every trajectory.

The *aim point* is where the rear axle is steered: for collisions, the point minus the
distance from the rear axle to the front bumper along the approach, so the bumper meets the
target; for off-road, minus the distance to the box centre, so the footprint's centre ends
up off the road.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from adr1.counterfactual.config import SynthesisConfig
from adr1.counterfactual.decompose import SceneDecomposition
from adr1.counterfactual.kinematics import EgoState
from adr1.occupancy.boxes import box_z_range
from adr1.occupancy.classes import CLASS_NAMES, DRIVABLE, NON_DRIVABLE, NUM_CLASSES, STATIC_OBSTACLE, class_mask
from adr1.occupancy.contact import surface_class
from adr1.occupancy.ego import FLAT_GROUND_TOP_Z, NAVSIM_EGO, EgoSpec
from adr1.occupancy.grid import GridSpec

MIN_AIM_DISTANCE = 1.0
"""Metres: a target whose aim point is closer than this to the rear axle is already touching and is skipped."""
_STATIC_TABLE = class_mask(STATIC_OBSTACLE)
_DRIVABLE_TABLE = class_mask(DRIVABLE)
_NON_DRIVABLE_TABLE = class_mask(NON_DRIVABLE)


@dataclass(frozen=True)
class Target:
    """One candidate failure: ``mode``, the failure ``point`` and the rear-axle ``aim`` (x, y in m),
    the planned ``impact_frame`` k* (1..K future frames after t), a ``label`` (the agent's or
    surface / obstacle class name) and, for dynamic targets, the agent's id (else 0)."""

    mode: str
    point: tuple[float, float]
    aim: tuple[float, float]
    impact_frame: int
    label: str
    agent_id: int = 0


def reach(state: EgoState, config: SynthesisConfig, seconds: float) -> float:
    """Metres the ego can cover in ``seconds`` from its current speed at the acceleration and speed limits."""
    lim = config.limits
    return float(min(lim.max_speed * seconds, state.speed * seconds + 0.5 * lim.max_long_accel * seconds**2))


def aim_offset(mode: str, spec: EgoSpec = NAVSIM_EGO) -> float:
    """Rear axle to the ego point that meets the target: the front bumper for collisions, the box centre off-road."""
    return spec.rear_axle_to_center if mode == "offroad" else spec.length - spec.rear_axle_to_rear


def body_obstacle_columns(static: np.ndarray, grid: GridSpec, spec: EgoSpec = NAVSIM_EGO) -> np.ndarray:
    """bool[X, Y]: columns with a static-obstacle voxel at the height of the ego body standing on flat ground."""
    k0, k1 = box_z_range(grid, FLAT_GROUND_TOP_Z, FLAT_GROUND_TOP_Z + spec.height)
    return _STATIC_TABLE[static[:, :, k0:k1]].any(axis=-1)


def _plausible(state: EgoState, points: np.ndarray, config: SynthesisConfig) -> np.ndarray:
    """bool[N]: points ahead within ``max_bearing`` on an arc the limits allow (see the module docstring)."""
    d = np.asarray(points, dtype=np.float64).reshape(-1, 2) - state.position[None]
    c, s = np.cos(state.yaw), np.sin(state.yaw)
    along, lateral = c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]
    bearing = np.abs(np.arctan2(lateral, along))
    curvature = 2.0 * np.abs(lateral) / np.maximum(along**2 + lateral**2, 1e-9)
    lim = config.limits
    return (bearing <= config.max_bearing) & (curvature <= lim.max_curvature) & (state.speed**2 * curvature <= lim.max_lat_accel)


def _pairs(
    state: EgoState,
    mode: str,
    point: np.ndarray,
    label: str,
    frames: range,
    horizon: int,
    dt: float,
    config: SynthesisConfig,
    spec: EgoSpec,
    agent_id: int = 0,
) -> list[Target]:
    """The target at ``point`` paired with every impact frame whose pace to the aim point is plausible."""
    p0 = state.position
    offset = aim_offset(mode, spec)
    d = np.asarray(point, dtype=np.float64) - p0
    dist = float(np.hypot(*d))
    if dist - offset < MIN_AIM_DISTANCE:
        return []
    aim = np.asarray(point, dtype=np.float64) - offset * d / dist
    out = []
    slack = 0.5 * config.limits.max_long_accel * horizon * dt
    for k in frames:
        pace = (dist - offset) / (k * dt)
        if pace <= config.limits.max_speed and abs(pace - state.speed) <= slack:
            out.append(Target(mode, (float(point[0]), float(point[1])), (float(aim[0]), float(aim[1])), k, label, agent_id))
    return out


def dynamic_targets(
    dec: SceneDecomposition, grid: GridSpec, config: SynthesisConfig, horizon: int, dt: float, spec: EgoSpec = NAVSIM_EGO
) -> list[Target]:
    """(agent, k*) pairs: each nearby agent's constant-velocity centre at frame k*."""
    agents, state = dec.agents, dec.ego
    if len(agents) == 0:
        return []
    centres = agents.center[:, :2].astype(np.float64)
    order = np.argsort(np.hypot(*(centres - state.position[None]).T), kind="stable")
    out: list[Target] = []
    used = 0
    for n in order:
        found = []
        for k in range(1, horizon + 1):
            point = centres[n] + agents.velocity[n].astype(np.float64) * k * dt
            if not grid.contains_xy(point) or not _plausible(state, point, config)[0]:
                continue
            if np.hypot(*(point - state.position)) > reach(state, config, k * dt) + aim_offset("dynamic", spec):
                continue
            found += _pairs(
                state, "dynamic", point, CLASS_NAMES[int(agents.cls[n])], range(k, k + 1), horizon, dt, config, spec, int(agents.id[n])
            )
        if found:
            out += found
            used += 1
            if used == config.max_targets:
                break
    return out


def _reachable(
    state: EgoState, config: SynthesisConfig, horizon: int, dt: float, mode: str, spec: EgoSpec, cx: np.ndarray, cy: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """bool mask of column centres ahead and within reach of the horizon, and their distances."""
    dist = np.hypot(cx - state.x, cy - state.y)
    ok = dist <= reach(state, config, horizon * dt) + aim_offset(mode, spec)
    ok &= dist - aim_offset(mode, spec) >= MIN_AIM_DISTANCE
    ok[ok] = _plausible(state, np.stack([cx[ok], cy[ok]], axis=-1), config)
    return ok, dist


def static_targets(
    dec: SceneDecomposition,
    grid: GridSpec,
    config: SynthesisConfig,
    horizon: int,
    dt: float,
    rng: np.random.Generator,
    spec: EgoSpec = NAVSIM_EGO,
) -> list[Target]:
    """(obstacle point, k*) pairs inside the nearest static obstacles that reach into the body's height."""
    state = dec.ego
    solid = body_obstacle_columns(dec.static, grid, spec)
    labels, count = ndimage.label(solid, structure=np.ones((3, 3), dtype=bool))
    if count == 0:
        return []
    cx, cy = grid.xy_centers()
    ok, dist = _reachable(state, config, horizon, dt, "static", spec, cx, cy)
    ok &= solid
    k0, k1 = box_z_range(grid, FLAT_GROUND_TOP_Z, FLAT_GROUND_TOP_Z + spec.height)
    objects = []
    for comp in np.unique(labels[ok]):
        ii, jj = np.nonzero(ok & (labels == comp))
        near = int(np.argmin(dist[ii, jj]))
        picks = [near] if ii.size == 1 else [near, int(rng.integers(ii.size))]
        objects.append((float(dist[ii[near], jj[near]]), [(ii[p], jj[p]) for p in dict.fromkeys(picks)]))
    objects.sort(key=lambda o: o[0])
    out: list[Target] = []
    for _, cols in objects[: config.max_targets]:
        for i, j in cols:
            column = dec.static[i, j, k0:k1]
            classes = column[_STATIC_TABLE[column]]
            label = CLASS_NAMES[int(np.bincount(classes, minlength=NUM_CLASSES).argmax())]
            out += _pairs(state, "static", np.array([cx[i, j], cy[i, j]]), label, range(1, horizon + 1), horizon, dt, config, spec)
    return out


def offroad_targets(
    dec: SceneDecomposition, grid: GridSpec, config: SynthesisConfig, horizon: int, dt: float, spec: EgoSpec = NAVSIM_EGO
) -> list[Target]:
    """(off-road point, k*) pairs just outside the nearest drivable boundary, at least ``min_boundary_spacing`` apart."""
    state = dec.ego
    surface = surface_class(dec.static)
    drivable = _DRIVABLE_TABLE[surface]
    if not drivable.any():
        return []
    outside = ndimage.distance_transform_edt(~drivable, sampling=grid.voxel[:2])
    lo, hi = config.offroad_depth
    cx, cy = grid.xy_centers()
    ok, dist = _reachable(state, config, horizon, dt, "offroad", spec, cx, cy)
    ok &= _NON_DRIVABLE_TABLE[surface] & (outside >= lo) & (outside <= hi) & ~body_obstacle_columns(dec.static, grid, spec)
    ii, jj = np.nonzero(ok)
    order = np.argsort(dist[ii, jj], kind="stable")
    chosen: list[tuple[int, int]] = []
    for n in order:
        p = np.array([cx[ii[n], jj[n]], cy[ii[n], jj[n]]])
        if all(np.hypot(*(p - np.array([cx[a, b], cy[a, b]]))) >= config.min_boundary_spacing for a, b in chosen):
            chosen.append((ii[n], jj[n]))
            if len(chosen) == config.max_targets:
                break
    out: list[Target] = []
    for i, j in chosen:
        out += _pairs(
            state,
            "offroad",
            np.array([cx[i, j], cy[i, j]]),
            CLASS_NAMES[int(surface[i, j])],
            range(1, horizon + 1),
            horizon,
            dt,
            config,
            spec,
        )
    return out


def candidate_targets(
    dec: SceneDecomposition,
    mode: str,
    grid: GridSpec,
    config: SynthesisConfig,
    horizon: int,
    dt: float,
    rng: np.random.Generator,
    spec: EgoSpec = NAVSIM_EGO,
) -> list[Target]:
    """Every (target, impact frame) candidate of one failure mode, nearest objects first."""
    if mode == "dynamic":
        return dynamic_targets(dec, grid, config, horizon, dt, spec)
    if mode == "static":
        return static_targets(dec, grid, config, horizon, dt, rng, spec)
    if mode == "offroad":
        return offroad_targets(dec, grid, config, horizon, dt, spec)
    raise ValueError(f"unknown failure mode {mode!r}; choose dynamic, static or offroad")
