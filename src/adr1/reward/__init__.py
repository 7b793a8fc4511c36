"""The 4D reward: safety, comfort and task terms read from (imagined) future occupancy.

``compute_rewards(future_semantics[G, F, X, Y, Z], trajectories[G, F, 3], grid, route,
speed_limit, config)`` scores G rollouts at once and returns a :class:`RewardBreakdown`
(components, weighted total, safety penalty, per-frame detail); given the world model's imagined
ego (``ego=``), the collision and off-road terms read it. Definitions, defaults and departures
from the paper: docs/reward.md.
"""

from adr1.reward.breakdown import FRAME_DETAIL, RewardBreakdown
from adr1.reward.collision import CROP_MARGIN_M, collision_penalty, touching_components
from adr1.reward.compute import compute_rewards
from adr1.reward.config import COMPONENTS, GROUPS, MANMADE, PAPER_NON_DRIVABLE, PENALTIES, RewardConfig
from adr1.reward.imagined import EGO_SOURCES
from adr1.reward.levels import ego_levels
from adr1.reward.reference import reference_rewards
from adr1.reward.task import pose_speeds, progress_reward, route_arclength, velocity_reward

__all__ = [
    "RewardBreakdown",
    "FRAME_DETAIL",
    "RewardConfig",
    "COMPONENTS",
    "EGO_SOURCES",
    "GROUPS",
    "MANMADE",
    "PAPER_NON_DRIVABLE",
    "PENALTIES",
    "compute_rewards",
    "reference_rewards",
    "CROP_MARGIN_M",
    "collision_penalty",
    "touching_components",
    "ego_levels",
    "pose_speeds",
    "progress_reward",
    "route_arclength",
    "velocity_reward",
]
