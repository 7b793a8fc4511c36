"""Settings of a GRPO refinement run (``adr1 refine``), with their checks.

Defaults are sized for the ``tiny`` preset on a 2-core CPU: 20 steps of B = 2 observations x
G = 8 chains take about 15 s with the oracle critic and about 5 minutes with a learned tiny IWM,
whose imagination of 8 futures costs seconds (docs/benchmarks/grpo_speed.md). The learning rate
is the paper's for DiffusionDrive (AdamW 1e-5); its G = 64 and 10 epochs on 8 GPUs are for a
GPU cluster.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from typing import Any

from adr1.data.clip import FUTURE, PLAN_POSES
from adr1.reward import GROUPS

ADVANTAGE_EPS = 1e-6
"""Default ε added to the group std (reward units), so a near-flat group does not divide by zero."""
BC_MODES: tuple[str, ...] = ("reference-chains", "expert-denoising")
"""``reference-chains``: L_BC = -mean log π_θ(chains the frozen pre-trained policy sampled), the paper's eq.
``expert-denoising``: L_BC = π_θ's own pre-training (imitation) loss on the expert trajectories."""
RUN_ONLY_FIELDS: tuple[str, ...] = ("steps", "checkpoint_every", "device")
"""Fields that do not change what a step computes: a resumed run may change them."""


@dataclass(frozen=True)
class RefineConfig:
    """GRPO hyper-parameters.

    ``group``: G rollouts sampled per observation. ``batch``: observations (train scenarios)
    per step, split over the ranks under torchrun. ``steps``: optimiser steps in total.
    ``lr``, ``weight_decay``: AdamW. ``max_grad_norm``: gradients are clipped to this global
    L2 norm. ``bc``: what L_BC is (see :data:`adr1.rl.losses.BC_MODES`); ``bc_weight``: λ;
    ``bc_group``: chains sampled from the frozen reference per observation for
    ``reference-chains``. ``advantage_eps``: ε of the group standardisation (reward units).
    ``frames``: F, the poses the world model imagines and the reward scores. ``without``:
    reward groups switched off (``safety``, ``comfort``, ``progress``); ``no_4d``: clearance
    and stability switched off. ``seed``: scenario order and every random draw.
    ``checkpoint_every``: steps between checkpoints (and one at the end). ``device``: where
    the policy runs (``cpu``, ``cuda``, ``cuda:N``; under torchrun with CUDA each rank uses
    ``cuda:LOCAL_RANK``).
    """

    group: int = 8
    batch: int = 2
    steps: int = 20
    lr: float = 1e-5
    weight_decay: float = 0.0
    max_grad_norm: float = 1.0
    bc: str = "reference-chains"
    bc_weight: float = 0.1
    bc_group: int = 4
    advantage_eps: float = ADVANTAGE_EPS
    frames: int = FUTURE
    without: tuple[str, ...] = ()
    no_4d: bool = False
    seed: int = 0
    checkpoint_every: int = 10
    device: str = "cpu"

    def __post_init__(self) -> None:
        object.__setattr__(self, "without", tuple(sorted(set(self.without))))
        for name, low in (("group", 2), ("batch", 1), ("steps", 1), ("bc_group", 1), ("checkpoint_every", 1)):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < low:
                raise ValueError(f"refine config: field {name!r} must be an integer >= {low}, got {value!r}")
        if not isinstance(self.frames, int) or not 1 <= self.frames <= PLAN_POSES:
            raise ValueError(f"refine config: field 'frames' must be an integer in 1..{PLAN_POSES}, got {self.frames!r}")
        for name in ("lr", "max_grad_norm"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"refine config: field {name!r} must be a positive number, got {value!r}")
        for name in ("weight_decay", "bc_weight", "advantage_eps"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ValueError(f"refine config: field {name!r} must be a number >= 0, got {value!r}")
        if self.bc not in BC_MODES:
            raise ValueError(f"refine config: field 'bc' must be one of {BC_MODES}, got {self.bc!r}")
        unknown = sorted(set(self.without) - set(GROUPS))
        if unknown:
            raise ValueError(f"refine config: field 'without' names unknown reward groups {unknown}; choose from {sorted(GROUPS)}")
        if not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"refine config: field 'seed' must be an integer >= 0, got {self.seed!r}")

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (``without`` as a list)."""
        d = asdict(self)
        d["without"] = list(self.without)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any], where: str = "refine config") -> RefineConfig:
        """Rebuild from :meth:`to_dict` output; missing keys take their defaults, unknown keys are an error naming ``where``."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"{where}: unknown keys {unknown}; known keys are {sorted(known)}")
        values = dict(d)
        if "without" in values:
            values["without"] = tuple(values["without"])
        return cls(**values)

    def identity(self) -> dict[str, Any]:
        """The fields that determine what every step computes (everything but :data:`RUN_ONLY_FIELDS`)."""
        return {k: v for k, v in self.to_dict().items() if k not in RUN_ONLY_FIELDS}
