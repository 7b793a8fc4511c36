"""GRPO refinement of a diffusion planner with a world model as critic (paper §3.3).

- :mod:`~adr1.rl.config` — :class:`RefineConfig`, the run's settings.
- :mod:`~adr1.rl.advantages` — group- or batch-standardised advantages, and the shuffled null control.
- :mod:`~adr1.rl.losses` — L_RL, L_BC (reference chains or expert denoising), L = L_RL + λ L_BC.
- :mod:`~adr1.rl.critics` — a world model plus the 4D reward as the critic of G candidates.
- :mod:`~adr1.rl.batches` — the seeded scenario order and the seeds of every draw.
- data-parallel steps under torchrun go through :mod:`adr1.train.distributed`.
- :mod:`~adr1.rl.metrics` — what is logged per step, and the curves.
- :mod:`~adr1.rl.refine` — the loop, checkpoints and exact resume (``adr1 refine``).

Names that need torch are imported on first use, so ``adr1 --help`` does not load it. The entry
point is ``from adr1.rl.refine import refine`` (``adr1.rl.refine`` is the module). See docs/refine.md.
"""

import importlib
from typing import Any

from adr1.rl.config import ADVANTAGE_EPS, BC_MODES, RefineConfig

_LAZY = {
    "group_advantages": "adr1.rl.advantages",
    "batch_advantages": "adr1.rl.advantages",
    "standardise_advantages": "adr1.rl.advantages",
    "shuffle_advantages": "adr1.rl.advantages",
    "step_advantages": "adr1.rl.advantages",
    "NO_4D_COMPONENTS": "adr1.rl.critics",
    "WorldModelCritic": "adr1.rl.critics",
    "critic_reward_config": "adr1.rl.critics",
    "load_critic": "adr1.rl.critics",
    "bc_loss": "adr1.rl.losses",
    "grpo_loss": "adr1.rl.losses",
    "rl_loss": "adr1.rl.losses",
    "RefineResult": "adr1.rl.refine",
    "grpo_step": "adr1.rl.refine",
    "load_policy": "adr1.rl.refine",
    "sample_groups": "adr1.rl.refine",
}


def __getattr__(name: str) -> Any:
    """Import the torch-based names from their modules on first use."""
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "ADVANTAGE_EPS",
    "BC_MODES",
    "RefineConfig",
    "group_advantages",
    "batch_advantages",
    "standardise_advantages",
    "shuffle_advantages",
    "step_advantages",
    "NO_4D_COMPONENTS",
    "WorldModelCritic",
    "critic_reward_config",
    "load_critic",
    "bc_loss",
    "grpo_loss",
    "rl_loss",
    "RefineResult",
    "grpo_step",
    "load_policy",
    "sample_groups",
]
