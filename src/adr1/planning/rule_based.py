"""A privileged rule-based planner in the manner of PDM-Closed (Dauner et al., 2023).

Proposals: the route centreline at a few lateral offsets, each driven with the
Intelligent Driver Model (IDM) towards a few target speeds. The offsets are taken around
two bases — the route centreline itself and the centre of the lane the ego is in (they
differ after a lane change away from the route lane) — and each proposal blends from the
ego's current lateral offset to its own over ``lateral_blend`` seconds. Every proposal is
forward-simulated at 10 Hz for 4 s against the current agents moved at constant velocity
and the static objects (the IDM leader is the nearest box ahead whose footprint reaches
into the proposal's corridor), then all of them are scored with the PDM scorer against
the same constant-velocity forecast — never the true future — and the best is returned.
If every proposal scores 0, the planner brakes to a stop in its lane.

Departures from PDM-Closed: no LQR tracker or bicycle model (poses come straight from the
path and the IDM speed profile); target speeds are also capped on curves so that the
lateral acceleration stays below ``max_lateral_accel``; a stop proposal is always included.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from adr1.config import Config, ConfigError, require_non_negative, require_positive
from adr1.data.clip import SIM_DT
from adr1.motion.blend import smoothstep
from adr1.motion.idm import idm_acceleration
from adr1.motion.paths import Path
from adr1.planning.interface import PlannerInput, SequentialPlanner
from adr1.planning.pdm import PDMConfig, PDMResult, score_scene
from adr1.planning.scene import PDMScene
from adr1.planning.trajectory import NUM_STATES, sample_plan_poses


@dataclass(frozen=True)
class RuleBasedConfig(Config):
    """Proposal grid and IDM parameters (PDM-Closed's defaults where it has them)."""

    lateral_offsets: tuple[float, ...] = (0.0, -1.0, 1.0)
    """m, left positive, around each base path."""
    speed_fractions: tuple[float, ...] = (1.0, 0.8, 0.6, 0.4, 0.2)
    """Target speeds as fractions of the speed limit."""
    accel_max: float = 1.5
    """m/s²: IDM's maximum acceleration."""
    comfortable_decel: float = 3.0
    """m/s²: IDM's comfortable deceleration and the stop proposal's braking."""
    max_decel: float = 4.0
    """m/s²: IDM braking is clipped here."""
    headway: float = 1.5
    """s: IDM's desired time headway."""
    min_gap: float = 1.0
    """m: IDM's minimum gap to the leader."""
    corridor_margin: float = 0.3
    """m added to the half widths when testing whether a box reaches into a corridor."""
    lateral_blend: float = 2.0
    """s to move from the current lateral offset to a proposal's."""
    max_lateral_accel: float = 3.0
    """m/s²: target speeds are capped at sqrt(max_lateral_accel / curvature) ahead."""
    lane_match_distance: float = 2.5
    """m: the ego is 'in' a lane whose centreline is this close to its box centre."""

    def __post_init__(self) -> None:
        if not self.lateral_offsets or not self.speed_fractions or any(not 0 < f <= 1 for f in self.speed_fractions):
            raise ConfigError(
                f"RuleBasedConfig: lateral_offsets must be non-empty and speed_fractions in (0, 1], "
                f"got {self.lateral_offsets}, {self.speed_fractions}"
            )
        require_positive(
            self,
            "accel_max",
            "comfortable_decel",
            "max_decel",
            "headway",
            "min_gap",
            "lateral_blend",
            "max_lateral_accel",
            "lane_match_distance",
        )
        require_non_negative(self, "corridor_margin")


def _lane_offset(inp: PlannerInput, route: Path, center: np.ndarray, config: RuleBasedConfig) -> float | None:
    """Lateral offset (m) from the route of the nearest aligned lane centreline at the ego, or ``None``."""
    best, best_dist = None, config.lane_match_distance
    for given in inp.lane_centerlines:
        line = np.asarray(given, dtype=np.float64)
        seg = np.diff(line, axis=0)
        seg_len2 = np.maximum((seg**2).sum(axis=1), 1e-12)
        u = np.clip(((center - line[:-1]) * seg).sum(axis=1) / seg_len2, 0.0, 1.0)
        foot = line[:-1] + u[:, None] * seg
        dist = np.hypot(*(foot - center).T)
        i = int(np.argmin(dist))
        if dist[i] < best_dist and seg[i, 0] / np.sqrt(seg_len2[i]) > 0.7:
            best, best_dist = foot[i], float(dist[i])
    if best is None:
        return None
    return float(route.project(best[None])[1][0])


@dataclass(frozen=True)
class Proposals:
    """Candidate trajectories float[C, 8, 3] with their lateral offset (m) and target speed (m/s)."""

    trajectories: np.ndarray
    offsets: np.ndarray
    target_speeds: np.ndarray


class RuleBasedPlanner(SequentialPlanner):
    """PDM-Closed-style planner: IDM proposals along the route, ranked by the PDM score."""

    name = "rule-based"

    def __init__(self, config: RuleBasedConfig = RuleBasedConfig(), scorer: PDMConfig = PDMConfig()) -> None:
        self.config = config
        self.scorer = scorer

    def proposals(self, inp: PlannerInput) -> Proposals:
        """Every proposal for ``inp``; the last is the stop proposal in the ego's lane."""
        cfg, ego = self.config, self.scorer.ego
        route = Path(inp.route)
        center0 = np.array([ego.rear_axle_to_center, 0.0])
        s0, d0 = (float(a[0]) for a in route.project(center0[None]))
        lane = _lane_offset(inp, route, center0, cfg)
        bases = [0.0] if lane is None or abs(lane) < 0.25 else [lane, 0.0]
        offsets = [b + o for b in bases for o in cfg.lateral_offsets]
        pairs = [(d, f * inp.speed_limit) for d in offsets for f in cfg.speed_fractions] + [(bases[0], 0.0)]
        d_target = np.array([p[0] for p in pairs])
        v_target = np.array([p[1] for p in pairs])
        poses = self._simulate(inp, route, s0, d0, d_target, v_target)
        return Proposals(sample_plan_poses(poses), d_target, v_target)

    def _obstacles(self, inp: PlannerInput, route: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Constant-velocity obstacle tracks on the route: ``(s, d, half_length, half_width, speed_along)`` float[41, M]."""
        a, st = inp.agents, inp.static_objects
        steps = np.arange(NUM_STATES)[:, None, None] * SIM_DT
        moving = a.center[None, :, :2] + steps * a.velocity[None]
        center = np.concatenate([moving, np.broadcast_to(st.center[None, :, :2], (NUM_STATES, len(st), 2))], axis=1)
        size = np.concatenate([a.size, st.size]).astype(np.float64)
        yaw = np.concatenate([a.yaw, st.yaw]).astype(np.float64)
        vel = np.concatenate([a.velocity, st.velocity]).astype(np.float64)
        m = size.shape[0]
        if m == 0:
            empty = np.zeros((NUM_STATES, 0))
            return empty, empty, empty, empty, empty
        s, d = route.project(center.reshape(-1, 2))
        s, d = s.reshape(NUM_STATES, m), d.reshape(NUM_STATES, m)
        path_heading = route.heading_at(s)
        c, sn = np.abs(np.cos(yaw - path_heading)), np.abs(np.sin(yaw - path_heading))
        half_length = 0.5 * (size[:, 0] * c + size[:, 1] * sn)
        half_width = 0.5 * (size[:, 1] * c + size[:, 0] * sn)
        along = vel[:, 0] * np.cos(path_heading) + vel[:, 1] * np.sin(path_heading)
        along = np.where(sn > 0.5, 0.0, np.maximum(along, 0.0))
        return s, d, half_length, half_width, along

    def _simulate(self, inp: PlannerInput, route: Path, s0: float, d0: float, d_target: np.ndarray, v_target: np.ndarray) -> np.ndarray:
        """Rear-axle poses float[C, 41, 3] of each proposal at 10 Hz (state 0 is the current pose)."""
        cfg, ego = self.config, self.scorer.ego
        obs_s, obs_d, obs_hl, obs_hw, obs_v = self._obstacles(inp, route)
        n = d_target.size
        s = np.full(n, s0)
        v = np.full(n, float(inp.ego_speed))
        path_s = np.zeros((n, NUM_STATES))
        path_d = np.zeros((n, NUM_STATES))
        speeds = np.zeros((n, NUM_STATES))
        stop = v_target <= 0.0
        for k in range(NUM_STATES):
            path_s[:, k], path_d[:, k], speeds[:, k] = s, d0 + (d_target - d0) * smoothstep(k * SIM_DT / cfg.lateral_blend)[0], v
            if k == NUM_STATES - 1:
                break
            d = path_d[:, k]
            ahead = obs_s[k][None] > s[:, None]
            inside = np.abs(obs_d[k][None] - d[:, None]) < 0.5 * ego.width + obs_hw[k][None] + cfg.corridor_margin
            gap = np.where(ahead & inside, obs_s[k][None] - s[:, None] - 0.5 * ego.length - obs_hl[k][None], np.inf)
            lead = np.broadcast_to(obs_v[k][None], gap.shape)
            look = s[:, None] + np.linspace(0.0, 1.0, 8)[None] * np.maximum(3.0 * v, 15.0)[:, None]
            kappa = route.curvature_at(look).max(axis=1)
            v_des = np.minimum(v_target, np.sqrt(cfg.max_lateral_accel / np.maximum(kappa, 1e-6)))
            accel = idm_acceleration(v, v_des, gap, lead, cfg.accel_max, cfg.comfortable_decel, cfg.headway, cfg.min_gap)
            accel = np.where(stop, -cfg.comfortable_decel, np.clip(accel, -cfg.max_decel, cfg.accel_max))
            v_next = np.maximum(v + accel * SIM_DT, 0.0)
            s = s + 0.5 * (v + v_next) * SIM_DT
            v = v_next
        heading = route.heading_at(path_s)
        du = smoothstep(np.arange(NUM_STATES)[None] * SIM_DT / cfg.lateral_blend)[1]
        d_dot = (d_target - d0)[:, None] * du / cfg.lateral_blend
        heading = heading + np.arctan2(d_dot, np.maximum(speeds, 1.0))
        center = route.point_at(path_s, path_d)
        back = ego.rear_axle_to_center
        rear = center - back * np.stack([np.cos(heading), np.sin(heading)], axis=-1)
        return np.concatenate([rear, heading[..., None]], axis=-1)

    def plan_with_scores(self, inp: PlannerInput) -> tuple[np.ndarray, Proposals, PDMResult, int]:
        """``(trajectory, proposals, their scores, chosen index)`` for one input."""
        props = self.proposals(inp)
        scores = score_scene(PDMScene.from_planner_input(inp), props.trajectories, None, self.scorer)
        best = int(np.argmax(scores.pdms))
        if scores.pdms[best] <= 0.0:
            best = len(scores) - 1
        return props.trajectories[best], props, scores, best

    def plan(self, inp: PlannerInput) -> np.ndarray:
        """The best proposal, float[8, 3]."""
        return self.plan_with_scores(inp)[0]
