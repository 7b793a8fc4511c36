"""The PDM score (NAVSIM v1) of planner trajectories against a scene.

As in NAVSIM, a trajectory (8 poses at 0.5 s, anchor frame) is not scored as given: its
poses, interpolated linearly to a 10 Hz reference (:func:`~adr1.planning.trajectory.
reference_poses`), are tracked from the ego's current speed and acceleration by nuPlan
v1.2's LQR controller on a kinematic bicycle model (:mod:`adr1.planning.tracking`), and the
41 tracked states (t = 0 .. 4 s) are scored, with the ego box of
:data:`~adr1.occupancy.NAVSIM_EGO`:

* **NC** (no at-fault collision): 1, or 0 at the first at-fault contact with a vehicle,
  pedestrian or bicycle class, 0.5 with anything else (barrier, cone, other static
  object). A contact is typed as nuPlan does: the ego at or below 0.05 m/s → *stopped
  ego* (not at fault); the object at or below 0.05 m/s when it was first seen (NAVSIM
  keeps each track as first seen), or static → *stopped track* (at fault); the object's
  centre more than 150° off the ego heading, seen from the rear axle → *rear* (not at
  fault); the ego's front edge touching the object → *front* (at fault); otherwise
  *lateral*, at fault only while the ego is off its lane (corners in more than one lane
  polygon and no lane holding all four, or a corner off the drivable area). An object
  once touched without fault is ignored for the rest of that trajectory.
* **DAC** (drivable-area compliance): 0 if any ego corner is ever outside ``drivable``.
* **TTC** (time to collision within bound): 0 if, at any state where the ego moves faster
  than 5e-3 m/s, the ego box moved on at constant speed along its heading for 0.3, 0.6
  or 0.9 s (or not at all) meets an object at that later step whose centre is ahead
  (within 30° of the heading) — or, while the ego is off its lane, not behind (within
  150°). Objects that fail that test are ignored afterwards, as in NAVSIM.
* **EP** (ego progress): the distance the ego box centre advances along the route
  centreline (projection at 4 s minus at 0 s, at least 0), times NC·DAC, over the larger
  of this and the reference progress; 1 when that larger value is at most 5 m (0 for a
  trajectory with NC·DAC = 0).
* **C** (comfort): :func:`adr1.planning.comfort.comfort_checks`, all six, on the tracked
  acceleration and heading, rounded as NAVSIM rounds.

``PDMS = NC · DAC · (5·TTC + 5·EP + 2·C) / 12``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import shapely

from adr1.config import Config, require_non_negative
from adr1.data.clip import SIM_DT, Scenario
from adr1.occupancy.ego import NAVSIM_EGO, EgoSpec
from adr1.planning.comfort import COMFORT_CHECKS, comfort_checks
from adr1.planning.interface import check_trajectories
from adr1.planning.scene import STOPPED_SPEED, TTC_LOOKAHEAD_STEPS, PDMScene, SceneObjects
from adr1.planning.tracking import TrackerConfig, track_trajectories
from adr1.planning.trajectory import NUM_STATES, EgoStates

SUB_SCORES: tuple[str, ...] = ("nc", "dac", "ttc", "comfort", "ep", "pdms")
"""The per-trajectory scores of a :class:`PDMResult`, in NAVSIM's table order."""


@dataclass(frozen=True)
class PDMConfig(Config):
    """NAVSIM v1's weights and thresholds (``pdm_scorer.py``, ``pdm_scorer_utils.py``, nuPlan)."""

    progress_weight: float = 5.0
    """Weight of ego progress (EP) in the weighted average of the PDM score."""
    ttc_weight: float = 5.0
    """Weight of time to collision (TTC) in the weighted average."""
    comfort_weight: float = 2.0
    """Weight of comfort in the weighted average."""
    progress_distance_threshold: float = 5.0
    """m: below this best progress every safe trajectory gets EP 1."""
    ttc_stopped_speed: float = 5e-3
    """m/s: the ego at or below this speed is never flagged by TTC."""
    collision_stopped_speed: float = STOPPED_SPEED
    """m/s: an ego at or below this speed is never at fault in a collision."""
    ahead_angle_deg: float = 30.0
    """deg: an object within this bearing of the ego's heading is ahead of it."""
    behind_angle_deg: float = 150.0
    """deg: an object beyond this bearing of the ego's heading is behind it."""
    ego: EgoSpec = field(default=NAVSIM_EGO)
    """The ego vehicle's dimensions."""
    tracker: TrackerConfig = field(default=TrackerConfig())
    """The LQR tracker and motion model that turn a plan into 10 Hz states."""

    def __post_init__(self) -> None:
        require_non_negative(
            self,
            "progress_weight",
            "ttc_weight",
            "comfort_weight",
            "progress_distance_threshold",
            "ttc_stopped_speed",
            "collision_stopped_speed",
            "ahead_angle_deg",
            "behind_angle_deg",
        )


@dataclass(frozen=True)
class PDMResult:
    """Scores of B trajectories: every field float[B] unless said otherwise.

    ``progress`` raw route progress (m); ``collision`` bool[B], an at-fault collision;
    ``collision_step`` / ``ttc_step`` int[B], the first 10 Hz state of the at-fault
    collision / the TTC violation (-1: none); ``comfort_checks`` bool[B, 6] in the order
    of :data:`~adr1.planning.comfort.COMFORT_CHECKS`; ``reference_progress`` (m) the
    masked reference progress EP was normalised with (``nan`` when normalised within the batch).
    """

    nc: np.ndarray
    dac: np.ndarray
    ttc: np.ndarray
    comfort: np.ndarray
    ep: np.ndarray
    pdms: np.ndarray
    progress: np.ndarray
    collision: np.ndarray
    collision_step: np.ndarray
    ttc_step: np.ndarray
    comfort_checks: np.ndarray
    reference_progress: float

    def __len__(self) -> int:
        return int(self.pdms.shape[0])

    def row(self, i: int) -> dict[str, Any]:
        """Trajectory ``i``'s scores as a JSON-ready dict."""
        out: dict[str, Any] = {k: float(getattr(self, k)[i]) for k in SUB_SCORES}
        out.update(
            progress_m=float(self.progress[i]),
            collision=bool(self.collision[i]),
            collision_step=int(self.collision_step[i]),
            ttc_step=int(self.ttc_step[i]),
            comfort_checks={name: bool(v) for name, v in zip(COMFORT_CHECKS, self.comfort_checks[i])},
        )
        return out


@dataclass(frozen=True)
class _Metrics:
    nc: np.ndarray
    dac: np.ndarray
    ttc: np.ndarray
    comfort_checks: np.ndarray
    progress: np.ndarray
    collision_step: np.ndarray
    ttc_step: np.ndarray


def _relative_angle(rear_axle: np.ndarray, target: np.ndarray) -> float:
    """Angle (rad) between the heading of pose (x, y, yaw) and the direction to ``target`` (x, y)."""
    d = target - rear_axle[:2]
    norm = float(np.hypot(d[0], d[1]))
    if norm == 0.0:
        return 0.0
    return float(np.arccos(np.clip((np.cos(rear_axle[2]) * d[0] + np.sin(rear_axle[2]) * d[1]) / norm, -1.0, 1.0)))


def _off_lane(scene: PDMScene, corners: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(off_drivable, off_lane)`` bool[B, 41] for ego corners float[B, 41, 4, 2]."""
    x, y = corners[..., 0], corners[..., 1]
    off_drivable = ~shapely.contains_xy(scene.drivable, x, y).all(axis=-1)
    if not scene.lanes:
        return off_drivable, off_drivable
    in_lane = np.stack([shapely.contains_xy(lane, x, y) for lane in scene.lanes])
    multiple = (in_lane.any(axis=-1).sum(axis=0) > 1) & ~in_lane.all(axis=-1).any(axis=0)
    return off_drivable, multiple | off_drivable


def _contacts(
    corners: np.ndarray, step_of: np.ndarray, objects: SceneObjects, ego_radius: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(b, k, j)``: the ego box with ``corners[b, k]`` float[4, 2] overlaps object ``j`` at step ``step_of[k]``.

    Sorted by ``k``: the order in which the rules visit contacts. Only pairs whose
    circumscribed circles meet become polygons and are tested exactly (vectorised
    ``shapely.intersects``).
    """
    centers = corners.mean(axis=2)
    obj = objects.centers[step_of]
    dx = centers[:, :, None, 0] - obj[None, :, :, 0]
    dy = centers[:, :, None, 1] - obj[None, :, :, 1]
    near = (dx * dx + dy * dy < (ego_radius + objects.radius)[None, None] ** 2) & objects.present[step_of][None]
    b, k, j = np.nonzero(near)
    hit = shapely.intersects(shapely.polygons(corners[b, k]), objects.polygons[step_of[k], j])
    b, k, j = b[hit], k[hit], j[hit]
    order = np.lexsort((j, b, k))
    return b[order], k[order], j[order]


def _no_collision(
    scene: PDMScene, states: EgoStates, corners: np.ndarray, off_lane: np.ndarray, config: PDMConfig
) -> tuple[np.ndarray, np.ndarray]:
    b = len(states)
    nc = np.ones(b)
    first = np.full(b, -1, dtype=np.int64)
    ignored: list[set[int]] = [set() for _ in range(b)]
    objs = scene.objects
    behind = np.deg2rad(config.behind_angle_deg)
    radius = 0.5 * float(np.hypot(config.ego.length, config.ego.width))
    for i, k, j in zip(*(a.tolist() for a in _contacts(corners, np.arange(NUM_STATES), objs, radius))):
        token = int(objs.tokens[j])
        if token in ignored[i]:
            continue
        if states.speed[i, k] <= config.collision_stopped_speed:
            at_fault = False
        elif objs.stopped[j]:
            at_fault = True
        elif _relative_angle(states.poses[i, k], objs.centers[k, j]) > behind:
            at_fault = False
        elif shapely.intersects(shapely.LineString([corners[i, k, 0], corners[i, k, 3]]), objs.polygons[k, j]):
            at_fault = True
        else:
            at_fault = bool(off_lane[i, k])
        if at_fault:
            nc[i] = min(nc[i], 0.0 if objs.agent[j] else 0.5)
            first[i] = k if first[i] < 0 else first[i]
        else:
            ignored[i].add(token)
    return nc, first


def _time_to_collision(
    scene: PDMScene, states: EgoStates, corners: np.ndarray, off_lane: np.ndarray, config: PDMConfig
) -> tuple[np.ndarray, np.ndarray]:
    b = len(states)
    ttc = np.ones(b)
    first = np.full(b, -1, dtype=np.int64)
    ignored: list[set[int]] = [set() for _ in range(b)]
    objs = scene.objects
    lookahead = np.asarray(TTC_LOOKAHEAD_STEPS)
    yaw = states.poses[..., 2]
    heading = np.stack([np.cos(yaw), np.sin(yaw)], axis=-1)
    shift = states.speed[:, :, None, None] * (lookahead * SIM_DT)[None, None, :, None] * heading[:, :, None, :]
    n_look = lookahead.size
    projected = (corners[:, :, None] + shift[:, :, :, None, :]).reshape(b, NUM_STATES * n_look, 4, 2)
    step_of = (np.arange(NUM_STATES)[:, None] + lookahead[None]).ravel()
    radius = 0.5 * float(np.hypot(config.ego.length, config.ego.width))
    ahead, behind = np.deg2rad(config.ahead_angle_deg), np.deg2rad(config.behind_angle_deg)
    for i, q, j in zip(*(a.tolist() for a in _contacts(projected, step_of, objs, radius))):
        k, step = q // n_look, int(step_of[q])
        token = int(objs.tokens[j])
        if token in ignored[i] or states.speed[i, k] < config.ttc_stopped_speed:
            continue
        angle = _relative_angle(states.poses[i, k], objs.centers[step, j])
        if angle < ahead or (off_lane[i, k] and angle <= behind):
            ttc[i] = 0.0
            first[i] = k if first[i] < 0 else first[i]
        else:
            ignored[i].add(token)
    return ttc, first


def _metrics(scene: PDMScene, trajectories: np.ndarray, config: PDMConfig) -> _Metrics:
    states = track_trajectories(trajectories, scene.ego_speed, scene.ego_accel, config.ego.wheelbase, config.tracker)
    corners = config.ego.footprint_corners(states.poses)
    off_drivable, off_lane = _off_lane(scene, corners)
    nc, collision_step = _no_collision(scene, states, corners, off_lane, config)
    ttc, ttc_step = _time_to_collision(scene, states, corners, off_lane, config)
    centers = config.ego.box_centers(states.poses[:, [0, -1]])
    s, _ = scene.route.project(centers.reshape(-1, 2))
    s = s.reshape(-1, 2)
    return _Metrics(
        nc=nc,
        dac=(~np.any(off_drivable, axis=1)).astype(np.float64),
        ttc=ttc,
        comfort_checks=comfort_checks(states),
        progress=np.maximum(s[:, 1] - s[:, 0], 0.0),
        collision_step=collision_step,
        ttc_step=ttc_step,
    )


def masked_progress(progress: np.ndarray, nc: np.ndarray, dac: np.ndarray) -> np.ndarray:
    """Route progress (m) that counts for EP: raw progress times NC·DAC."""
    return progress * nc * dac


def _aggregate(m: _Metrics, reference_progress: float | None, config: PDMConfig) -> PDMResult:
    multiplier = m.nc * m.dac
    counted = masked_progress(m.progress, m.nc, m.dac)
    if reference_progress is None:
        best = np.full_like(counted, counted.max() if counted.size else 0.0)
        reference = float("nan")
    else:
        try:
            reference = float(reference_progress)
        except (TypeError, ValueError):
            reference = float("nan")
        if not np.isfinite(reference) or reference < 0:
            raise ValueError(f"reference_progress must be a finite distance >= 0 m, got {reference_progress!r}")
        best = np.maximum(counted, reference)
    above = best > config.progress_distance_threshold
    ep = np.where(above, counted / np.where(above, best, 1.0), (multiplier > 0).astype(np.float64))
    comfort = np.all(m.comfort_checks, axis=1).astype(np.float64)
    weights = config.progress_weight + config.ttc_weight + config.comfort_weight
    pdms = multiplier * (config.ttc_weight * m.ttc + config.progress_weight * ep + config.comfort_weight * comfort) / weights
    return PDMResult(
        nc=m.nc,
        dac=m.dac,
        ttc=m.ttc,
        comfort=comfort,
        ep=ep,
        pdms=pdms,
        progress=m.progress,
        collision=m.nc < 1.0,
        collision_step=m.collision_step,
        ttc_step=m.ttc_step,
        comfort_checks=m.comfort_checks,
        reference_progress=reference,
    )


def score_scene(
    scene: PDMScene, trajectories: np.ndarray, reference_progress: float | None = None, config: PDMConfig = PDMConfig()
) -> PDMResult:
    """Score trajectories float[B, 8, 3] (or one float[8, 3]) against ``scene``.

    ``reference_progress`` (m) is the reference planner's masked progress; each trajectory's
    EP is then normalised by the larger of it and its own, exactly as NAVSIM scores a
    prediction beside the PDM-Closed reference, so a trajectory's scores never depend on
    the rest of the batch. ``None`` normalises by the batch's best progress instead, as
    PDM-Closed ranks its proposals.
    """
    traj = check_trajectories(trajectories, f"{scene.where}: trajectories")
    return _aggregate(_metrics(scene, traj, config), reference_progress, config)


def score_trajectories(
    scenario: Scenario, trajectories: np.ndarray, reference_progress: float, config: PDMConfig = PDMConfig(), scene: PDMScene | None = None
) -> PDMResult:
    """Score trajectories float[B, 8, 3] against ``scenario``'s true, non-reactive future.

    ``reference_progress`` (m) is EP's reference for this scenario, computed once per
    scenario set by :class:`adr1.planning.reference.ProgressReferences` (the rule-based
    planner's trajectory scored against the same true future, its progress times its own
    NC·DAC), as NAVSIM reads it from its metric cache. Pass ``scene``
    (``PDMScene.from_scenario(scenario)``) to reuse one across calls.
    """
    traj = check_trajectories(trajectories, f"scenario {scenario.clip.id}: trajectories")
    scene = PDMScene.from_scenario(scenario) if scene is None else scene
    return _aggregate(_metrics(scene, traj, config), reference_progress, config)


def scene_progress(scene: PDMScene, trajectory: np.ndarray, config: PDMConfig = PDMConfig()) -> float:
    """One trajectory's masked route progress (m) in ``scene``: raw progress times its NC·DAC."""
    m = _metrics(scene, check_trajectories(trajectory, f"{scene.where}: reference trajectory"), config)
    return float(masked_progress(m.progress, m.nc, m.dac)[0])
