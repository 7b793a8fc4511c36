"""The critic of GRPO: a world model imagines each candidate's future, the 4D reward scores it.

A candidate is a planner trajectory float[8, 3] (rear-axle ``(x, y, yaw)`` at t + 0.5 s ..
t + 4 s, anchor frame of the scenario's clip: x forward, y left, metres, radians). The critic
judges it as the PDM score does, over the whole 4 s:

1. **Tracked** (``tracked``, default): the plan is executed by the PDM scorer's own LQR tracker
   on the kinematic bicycle (:func:`~adr1.planning.tracking.track_trajectories`, from the ego's
   speed and acceleration at t), and the tracked poses at 0.5 .. 4 s are what the world model is
   commanded with and what the reward scores; the tracked 10 Hz states give the comfort penalty
   (1 when any of NAVSIM's six comfort checks fails, :func:`~adr1.planning.comfort.comfort_checks`).
2. **Imagined**: the world model imagines the first ``frames`` = F = 6 poses (t + 0.5 .. 3 s, the
   horizon it was trained for), all G candidates of one observation in one batched ``imagine``.
3. **Extended** to ``horizon`` = 8 frames: the last imagined second is extrapolated at constant
   velocity (:func:`~adr1.world_model.horizon.extend_horizon`), so poses 7 and 8 (3.5 s, 4 s) are
   scored too, against a world the model did not imagine.
4. **Rewarded** by :func:`~adr1.reward.compute_rewards` on the ``horizon`` poses. With
   ``ego_source = "imagined"`` (default) the collision and off-road terms read the ego the model
   imagined (the paper's VC-IoU uses the predicted ego voxels), the commanded box where it imagined
   none and in the extrapolated frames 7 and 8, which have no imagined ego
   (:mod:`adr1.reward.imagined`); ``"commanded"`` stamps the commanded box everywhere. Models that
   stamp the commanded ego themselves (copy-last, warp-last, constant velocity, the oracle) score
   the same either way.

``tracked=False, horizon=6`` with the ``six-terms`` reward (:data:`adr1.reward.config.REWARD_PRESETS`) is
the critic as this project had it before issue 12: the plan's own first six poses, no TTC or comfort term.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np

from adr1.data.clip import FUTURE, PLAN_POSES
from adr1.data.store import DatasetStore
from adr1.occupancy.frames import restamp_at_poses
from adr1.planning.comfort import comfort_checks
from adr1.planning.interface import check_trajectories
from adr1.planning.tracking import TrackerConfig, track_trajectories
from adr1.planning.trajectory import NUM_STATES
from adr1.reward import EGO_SOURCES, GROUPS, RewardBreakdown, RewardConfig, compute_rewards
from adr1.rl.config import RefineConfig
from adr1.world_model.frames import imagination_in_frame, imagine_in_frame
from adr1.world_model.horizon import extend_horizon
from adr1.world_model.protocol import History, WorldModel, load_world_model

STATES_PER_POSE = (NUM_STATES - 1) // PLAN_POSES
"""10 Hz tracked states per 0.5 s plan pose (state ``5 k`` is at pose ``k``'s time)."""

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
    """Rewards G candidate trajectories of one observation by imagining their futures (module docstring).

    ``world_model`` answers ``imagine(history, trajectories[G, F, 3])``; ``reward`` weights the
    components; ``frames`` is F, the poses imagined (1 .. 8); ``horizon`` the poses scored
    (``frames`` .. 8; those past ``frames`` against extrapolated frames); ``tracked`` whether the
    tracked plan is scored (and comfort measured) rather than the plan's own poses; ``tracker``
    the LQR tracker's settings (the PDM scorer's by default); ``ego_source`` which ego the
    collision and off-road terms read (:data:`~adr1.reward.EGO_SOURCES`: the imagined one, or the
    commanded box). The reward works in the anchor frame: a model that imagines ego-centred gets
    its history converted and its imagination converted back
    (:func:`~adr1.world_model.frames.imagine_in_frame`), its ego warped, except that an exact stamp
    at the origin is re-stamped at the commanded pose (:func:`~adr1.occupancy.frames.restamp_at_poses`).
    """

    world_model: WorldModel
    reward: RewardConfig = RewardConfig()
    frames: int = FUTURE
    horizon: int = PLAN_POSES
    tracked: bool = True
    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    ego_source: str = "imagined"

    def __post_init__(self) -> None:
        if self.ego_source not in EGO_SOURCES:
            raise ValueError(f"critic ego_source must be one of {list(EGO_SOURCES)}, got {self.ego_source!r}")
        if not 1 <= self.frames <= PLAN_POSES:
            raise ValueError(f"critic frames must lie in 1..{PLAN_POSES}, got {self.frames}")
        if not self.frames <= self.horizon <= PLAN_POSES:
            raise ValueError(f"critic horizon must lie in frames..{PLAN_POSES} = {self.frames}..{PLAN_POSES}, got {self.horizon}")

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
        comfort: np.ndarray | None = None
        if self.tracked:
            states = track_trajectories(
                plans, float(history.ego_speed[-1]), float(history.ego_accel[-1]), self.reward.ego.wheelbase, self.tracker
            )
            plans = states.poses[:, STATES_PER_POSE::STATES_PER_POSE]
            comfort = np.asarray(~comfort_checks(states).all(axis=1), dtype=np.float64)
        scored = np.ascontiguousarray(plans[:, : self.horizon])
        commanded = np.ascontiguousarray(scored[:, : self.frames])
        own = self.world_model.frame
        imagination = imagine_in_frame(self.world_model, history, commanded, own, where)
        anchor = imagination_in_frame(imagination, history.grid, commanded, own, "anchor")
        semantics = extend_horizon(anchor.semantics, self.horizon, history.grid, self.reward.frame_dt)
        ego = None
        if self.ego_source == "imagined":
            ego = anchor.ego if own == "anchor" else restamp_at_poses(imagination.ego, anchor.ego, history.grid, commanded, self.reward.ego)
        # Imagination validated every class id when it was built, so compute_rewards need not scan them again.
        return compute_rewards(
            semantics, scored, history.grid, history.route, history.speed_limit, self.reward, comfort=comfort, ego=ego, check_ids=False
        )


def load_critic(
    world_model: str | os.PathLike[str],
    data: DatasetStore,
    without: Iterable[str] = (),
    no_4d: bool = False,
    frames: int = FUTURE,
    horizon: int = PLAN_POSES,
    tracked: bool = True,
    base: RewardConfig = RewardConfig(),
    ego_source: str = "imagined",
) -> WorldModelCritic:
    """A critic from a world-model name (``oracle``, ``constant-velocity``, ``copy-last``) or checkpoint path.

    ``data`` is the dataset the critic will score (the oracle answers with its true futures).
    Named models are built for the anchor frame, the reward's (copy-last then imagines in it).
    ``base`` is the reward before the ablation switches; the other arguments are
    :class:`WorldModelCritic`'s.
    """
    model = load_world_model(world_model, data=data, frame="anchor")
    return WorldModelCritic(model, critic_reward_config(without, no_4d, base), frames, horizon, tracked, ego_source=ego_source)


def refine_critic(world_model: str | os.PathLike[str], data: DatasetStore, config: RefineConfig) -> WorldModelCritic:
    """The critic a GRPO run with ``config`` uses: its world model, reward preset, aggregation, switches, frames, horizon and ego source."""
    base = RewardConfig.preset(config.reward, aggregation=config.aggregation)
    return load_critic(
        world_model, data, config.without, config.no_4d, config.frames, config.horizon, config.tracked, base, config.ego_source
    )
