"""Settings of a GRPO refinement run (``adr1 refine``), with their checks.

Defaults are sized for the ``tiny`` preset on a 2-core CPU: 20 steps of B = 2 observations x
G = 8 chains take about 15 s with the oracle critic and about 5 minutes with a learned tiny IWM,
whose imagination of 8 futures costs seconds (docs/benchmarks/grpo_speed.md). The learning rate
is the paper's for DiffusionDrive (AdamW 1e-5); its G = 64 and 10 epochs on 8 GPUs are for a
GPU cluster.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, ClassVar

from adr1.config import Config, ConfigError, choices
from adr1.data.clip import FUTURE, PLAN_POSES
from adr1.reward import EGO_SOURCES, GROUPS
from adr1.reward.config import AGGREGATIONS, REWARD_PRESETS
from adr1.train.device import DEFAULT_DEVICE, device_name

ADVANTAGE_EPS = 1e-6
"""Default ε added to the group std (reward units), so a near-flat group does not divide by zero."""
BC_MODES: tuple[str, ...] = ("reference-chains", "expert-denoising")
"""``reference-chains``: L_BC = -mean log π_θ(chains the frozen pre-trained policy sampled), the paper's eq.
``expert-denoising``: L_BC = π_θ's own pre-training (imitation) loss on the expert trajectories."""
ADVANTAGE_NORMS: tuple[str, ...] = ("group", "batch")
"""``group``: standardise each observation's rewards by its group's mean and std (the paper's GRPO);
``batch``: by the mean and std over all B·G rewards of the step's batch."""
TRAIN_SCENARIOS: tuple[str, ...] = ("all", "curated")
"""Which train scenarios GRPO samples: all of them, or those the curation rule keeps."""
RUN_ONLY_FIELDS: tuple[str, ...] = ("steps", "checkpoint_every", "device")
"""Fields that do not change what a step computes: a resumed run may change them."""


@dataclass(frozen=True)
class RefineConfig(Config):
    """GRPO hyper-parameters (see docs/refine.md)."""

    group: int = 8
    """G: rollouts (stochastic denoising chains) sampled per observation."""
    batch_size: int = 2
    """B: observations (train scenarios) per step, split over the ranks under torchrun."""
    steps: int = 20
    """Optimiser steps in total (a resumed run continues to this)."""
    lr: float = 1e-5
    """AdamW learning rate."""
    weight_decay: float = 0.0
    """AdamW weight decay."""
    max_grad_norm: float = 1.0
    """Gradients are clipped to this global L2 norm."""
    bc: str = field(default="reference-chains", metadata=choices(BC_MODES))
    """L_BC: -log π of chains sampled from the frozen pre-trained policy (reference-chains), or the policy's pre-training loss on the
    expert trajectories (expert-denoising)."""
    bc_weight: float = 0.1
    """λ, the weight of the behaviour-cloning term (0 switches it off)."""
    bc_group: int = 4
    """Chains sampled from the frozen reference per observation for reference-chains."""
    advantage_eps: float = ADVANTAGE_EPS
    """ε added to the group std (reward units) in the group standardisation."""
    advantage_norm: str = field(default="group", metadata=choices(ADVANTAGE_NORMS))
    """Advantage standardisation: per group (group) or over all B·G rewards of the step's batch (batch)."""
    advantage_std_floor: float = 0.0
    """Floor (reward units) on the std the advantages divide by: max(std, floor) + ε; caps |A| at (max r - min r) / floor."""
    shuffle_advantages: bool = False
    """Null control: permute the advantages over all B·G candidates of the step's batch (seeded by seed, step), so no
    candidate is credited for its own reward."""
    anchor_temperature: float = 2.0
    """τ of the categorical anchor choice (diffusion-drive): training draws from and scores softmax(logits / τ); the evaluated
    argmax plan does not depend on it. 2 keeps the choice open (docs/benchmarks/grpo_choices.md); 1 is the policy's own."""
    entropy_weight: float = 0.0
    """β: adds -β · H(softmax(logits / τ)), the mean anchor-choice entropy (nats) over the batch's observations, to the loss
    (no effect on planners without a choice)."""
    start_noise_scale: float = 0.5
    """Scale of the start noise of a training chain: diffusion-drive's noise added to the anchor at the truncation step,
    dit-ddim's pure-noise start (a prior N(0, scale²)). 0.5 samples closer to the evaluated plan (measured: +2.6 PDMS with the
    oracle, docs/benchmarks/grpo_choices.md); 1 is the policy's own sampler."""
    eta: float | None = None
    """DDIM η of the training chains and their log π; None: the policy's own config eta."""
    include_deterministic: bool = False
    """Add each observation's deterministic plan (the one adr1 evaluate scores) to its group as member G+1 for the advantages
    and L_RL."""
    frames: int = FUTURE
    """F: the poses the world model imagines (its trained horizon)."""
    horizon: int = PLAN_POSES
    """Poses the reward scores (frames .. 8): those past F against the last imagined second extrapolated (docs/refine.md)."""
    tracked: bool = True
    """Score the plan as the PDM scorer's LQR tracker executes it (and its comfort), not its raw poses."""
    reward: str = field(default="aligned", metadata=choices(tuple(REWARD_PRESETS)))
    """The reward: aligned (the paper's six terms and weights plus TTC and comfort, half-voxel contact margin), six-terms (the
    six, the box as it is) or paper (the paper's literal definitions); docs/reward.md."""
    aggregation: str = field(default="sum", metadata=choices(AGGREGATIONS))
    """How the reward's components make its total: sum (the paper's weighted sum) or gated (PDMS-style; docs/reward.md)."""
    train_scenarios: str = field(default="all", metadata=choices(TRAIN_SCENARIOS))
    """all: every train scenario; curated: those NAVSIM's rule keeps (constant velocity < 0.8, expert >= 0.8), from the dataset's
    curation.json (adr1 curate --splits train ...), as navtrain is filtered like navtest."""
    without: tuple[str, ...] = field(default=(), metadata=choices(sorted(GROUPS)))
    """Reward groups switched off: safety (collision, off-road, clearance, ttc), comfort (stability, comfort), progress (progress,
    velocity)."""
    no_4d: bool = False
    """Switch off the two terms only 3D/4D occupancy can see (clearance, stability)."""
    ego_source: str = field(default="imagined", metadata=choices(EGO_SOURCES))
    """Which ego the critic's collision and off-road terms read: imagined (the world model's imagined ego, the commanded box where
    it imagines none and past its F frames; the paper's VC-IoU) or commanded (the commanded box everywhere). Models that stamp the
    commanded ego (copy-last, warp-last, constant-velocity, oracle) score the same either way (docs/reward.md)."""
    seed: int = 0
    """Seed of the scenario order and every sampled chain."""
    checkpoint_every: int = 10
    """Steps between checkpoints (one is always written at the end)."""
    device: str = DEFAULT_DEVICE
    """Torch device of the policy and of a learned critic: auto (cuda when torch sees a GPU, else cpu), cpu, cuda or cuda:N; under
    torchrun a bare cuda is cuda:LOCAL_RANK."""

    RENAMED_KEYS: ClassVar[dict[str, str]] = {"batch": "batch_size"}
    """refine.json files written before the rename call the batch size ``batch``."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "without", tuple(sorted(set(self.without))))
        for name, low in (("group", 2), ("batch_size", 1), ("steps", 1), ("bc_group", 1), ("checkpoint_every", 1)):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < low:
                raise ConfigError(f"refine config: field {name!r} must be an integer >= {low}, got {value!r}")
        if not isinstance(self.frames, int) or not 1 <= self.frames <= PLAN_POSES:
            raise ConfigError(f"refine config: field 'frames' must be an integer in 1..{PLAN_POSES}, got {self.frames!r}")
        if not isinstance(self.horizon, int) or not self.frames <= self.horizon <= PLAN_POSES:
            raise ConfigError(f"refine config: field 'horizon' must be an integer in frames..{PLAN_POSES}, got {self.horizon!r}")
        if self.reward not in REWARD_PRESETS:
            raise ConfigError(f"refine config: field 'reward' must be one of {tuple(REWARD_PRESETS)}, got {self.reward!r}")
        if self.aggregation not in AGGREGATIONS:
            raise ConfigError(f"refine config: field 'aggregation' must be one of {AGGREGATIONS}, got {self.aggregation!r}")
        if self.ego_source not in EGO_SOURCES:
            raise ConfigError(f"refine config: field 'ego_source' must be one of {EGO_SOURCES}, got {self.ego_source!r}")
        if self.train_scenarios not in TRAIN_SCENARIOS:
            raise ConfigError(f"refine config: field 'train_scenarios' must be one of {TRAIN_SCENARIOS}, got {self.train_scenarios!r}")
        for name in ("lr", "max_grad_norm", "anchor_temperature"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ConfigError(f"refine config: field {name!r} must be a positive number, got {value!r}")
        for name in ("weight_decay", "bc_weight", "advantage_eps", "advantage_std_floor", "entropy_weight", "start_noise_scale"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ConfigError(f"refine config: field {name!r} must be a number >= 0, got {value!r}")
        if self.eta is not None and not (
            isinstance(self.eta, (int, float)) and not isinstance(self.eta, bool) and math.isfinite(self.eta) and self.eta >= 0
        ):
            raise ConfigError(f"refine config: field 'eta' must be null (the policy's own) or a number >= 0, got {self.eta!r}")
        for name in ("shuffle_advantages", "include_deterministic", "tracked"):
            if not isinstance(getattr(self, name), bool):
                raise ConfigError(f"refine config: field {name!r} must be true or false, got {getattr(self, name)!r}")
        if self.advantage_norm not in ADVANTAGE_NORMS:
            raise ConfigError(f"refine config: field 'advantage_norm' must be one of {ADVANTAGE_NORMS}, got {self.advantage_norm!r}")
        if self.bc not in BC_MODES:
            raise ConfigError(f"refine config: field 'bc' must be one of {BC_MODES}, got {self.bc!r}")
        unknown = sorted(set(self.without) - set(GROUPS))
        if unknown:
            raise ConfigError(f"refine config: field 'without' names unknown reward groups {unknown}; choose from {sorted(GROUPS)}")
        if not isinstance(self.seed, int) or self.seed < 0:
            raise ConfigError(f"refine config: field 'seed' must be an integer >= 0, got {self.seed!r}")
        try:
            device_name(self.device)
        except ValueError as err:
            raise ConfigError(f"refine config: field 'device': {err}") from None

    def identity(self) -> dict[str, Any]:
        """The fields that determine what every step computes (everything but :data:`RUN_ONLY_FIELDS`)."""
        return {k: v for k, v in self.to_dict().items() if k not in RUN_ONLY_FIELDS}
