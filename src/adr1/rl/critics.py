"""The critic of GRPO: a world model imagines each candidate's future, the 4D reward scores it.

A candidate is a planner trajectory float[8, 3] (rear-axle ``(x, y, yaw)`` at t + 0.5 s ..
t + 4 s, anchor frame of the scenario's clip: x forward, y left, metres, radians). The world
model imagines the first ``frames`` = F = 6 poses (t + 0.5 .. t + 3 s, the horizon it was
trained for), all G candidates of one observation in one batched ``imagine`` call, and
:func:`~adr1.reward.compute_rewards` scores those F frames: progress and velocity too are
measured on the first F poses only (the reward is defined on the imagined frames), so poses
7 and 8 (3.5 s, 4 s) never enter the reward.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from adr1.data.clip import FUTURE, PLAN_POSES
from adr1.data.store import DatasetStore
from adr1.planning.interface import check_trajectories
from adr1.reward import GROUPS, RewardBreakdown, RewardConfig, compute_rewards
from adr1.world_model.frames import imagine_in_frame
from adr1.world_model.protocol import History, WorldModel, load_world_model

NO_4D_COMPONENTS: tuple[str, ...] = ("clearance", "stability")
"""What ``--no-4d`` switches off: the two terms only a 3D/4D occupancy can see (roof clearance, surface height)."""


def critic_reward_config(without: Iterable[str] = (), no_4d: bool = False, base: RewardConfig = RewardConfig()) -> RewardConfig:
    """The reward configuration of a critic: ``base`` with the ablation switches applied.

    ``without``: reward groups to switch off (``safety``, ``comfort``, ``progress``; see
    :data:`adr1.reward.GROUPS`). ``no_4d``: the weights of clearance and stability become 0,
    leaving collision, off-road, progress and velocity. Switched-off components are still
    computed and logged; only the total ignores them.
    """
    names = list(without)
    unknown = sorted(set(names) - set(GROUPS))
    if unknown:
        raise ValueError(f"--without: unknown reward group(s) {unknown}; choose from {sorted(GROUPS)}")
    if no_4d:
        names += NO_4D_COMPONENTS
    return base.without(*names) if names else base


@dataclass(frozen=True)
class WorldModelCritic:
    """Rewards G candidate trajectories of one observation by imagining their futures.

    ``world_model`` answers ``imagine(history, trajectories[G, F, 3])``; ``reward`` weights the
    components; ``frames`` is F, the poses imagined and scored (1 .. 8). The reward works in the
    anchor frame: a model that imagines ego-centred gets its history converted and its
    imagination converted back (:func:`~adr1.world_model.frames.imagine_in_frame`).
    """

    world_model: WorldModel
    reward: RewardConfig = RewardConfig()
    frames: int = FUTURE

    def __post_init__(self) -> None:
        if not 1 <= self.frames <= PLAN_POSES:
            raise ValueError(f"critic frames must lie in 1..{PLAN_POSES}, got {self.frames}")

    @property
    def name(self) -> str:
        """The world model's name."""
        return str(self.world_model.name)

    def score(self, history: History, trajectories: np.ndarray) -> RewardBreakdown:
        """Reward breakdown of the G candidates float[G, 8, 3]; ``.total`` float64[G] is the reward.

        Raises ``ValueError`` naming the clip for non-finite or ill-shaped trajectories, and
        for an imagination that does not answer them (wrong G, F or grid).
        """
        where = f"critic {self.name}: clip {history.clip_id!r}"
        plans = check_trajectories(trajectories, where=f"{where}: candidate trajectories")
        scored = np.ascontiguousarray(plans[:, : self.frames])
        imagination = imagine_in_frame(self.world_model, history, scored, "anchor", where)
        # Imagination validated every class id when it was built, so compute_rewards need not scan them again.
        return compute_rewards(
            imagination.semantics, scored, history.grid, history.route, history.speed_limit, self.reward, check_ids=False
        )


def load_critic(
    world_model: str | os.PathLike[str], data: DatasetStore, without: Iterable[str] = (), no_4d: bool = False, frames: int = FUTURE
) -> WorldModelCritic:
    """A critic from a world-model name (``oracle``, ``constant-velocity``, ``copy-last``) or checkpoint path.

    ``data`` is the dataset the critic will score (the oracle answers with its true futures).
    Named models are built for the anchor frame, the reward's (copy-last then imagines in it).
    """
    return WorldModelCritic(load_world_model(world_model, data=data, frame="anchor"), critic_reward_config(without, no_4d), frames)
