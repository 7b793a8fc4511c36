"""The GRPO objective (paper §3.3, eqs. L_RL, L_BC, L_total).

``log π_θ(chain | obs)`` is the policy's ``log_prob``: the log density of a whole stochastic
denoising chain (plus the anchor choice where there is one), see
``adr1.planning.diffusion.base.DiffusionPlanner.log_prob``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import torch

from adr1.planning.diffusion.base import DiffusionPlanner
from adr1.planning.diffusion.chains import Chains
from adr1.planning.observation import Observation
from adr1.rl.config import BC_MODES

BCMode = Literal["reference-chains", "expert-denoising"]


def rl_loss(log_probs: torch.Tensor, advantages: torch.Tensor) -> torch.Tensor:
    """``L_RL = -mean_{b,i} log π_θ(chain_{b,i}) · A_{b,i}`` over log_probs and advantages float[B, G].

    The advantages are constants (no gradient flows into them); the mean over the G rollouts
    of a group is the paper's ``1/G Σ_i``, averaged over the B groups of a batch.
    """
    if log_probs.shape != advantages.shape or log_probs.ndim != 2:
        raise ValueError(f"rl_loss: log_probs {list(log_probs.shape)} and advantages {list(advantages.shape)} must both be [B, G]")
    return -(log_probs * advantages.detach().to(log_probs)).mean()


def bc_loss(
    policy: DiffusionPlanner,
    obs: Observation,
    mode: BCMode,
    reference_chains: Chains | None = None,
    expert: torch.Tensor | None = None,
    generators: Sequence[torch.Generator] | None = None,
) -> torch.Tensor:
    """The behaviour-cloning regulariser L_BC (a scalar, differentiable in the policy's parameters).

    ``reference-chains``: ``-mean log π_θ(reference_chains | obs)``, the chains float[B, G', S+1,
    8, D] sampled from the frozen pre-trained policy π_ref (the paper's ``E_{T~π_ref}[-log π_θ(T)]``).
    ``expert-denoising``: the mean over the B observations of ``policy.imitation_loss`` on each
    one's expert trajectory (``expert`` float[B, 8, 3]; m, m, rad; anchor frame), the objective
    π_ref was pre-trained with; observation ``i`` draws its noise from ``generators[i]``, so its
    term does not depend on which observations share the batch.
    """
    if mode == "reference-chains":
        if reference_chains is None:
            raise ValueError("bc_loss: mode 'reference-chains' needs the chains sampled from the reference policy")
        return -policy.log_prob(obs, reference_chains).mean()
    if mode == "expert-denoising":
        if expert is None or generators is None or len(generators) != len(obs) or expert.shape[0] != len(obs):
            raise ValueError("bc_loss: mode 'expert-denoising' needs the expert trajectories and one generator per observation")
        return torch.stack(
            [policy.imitation_loss(obs.index(slice(i, i + 1)), expert[i : i + 1], g) for i, g in enumerate(generators)]
        ).mean()
    raise ValueError(f"bc_loss: unknown mode {mode!r}; choose one of {BC_MODES}")


def grpo_loss(
    l_rl: torch.Tensor,
    l_bc: torch.Tensor | None,
    bc_weight: float,
    entropy: torch.Tensor | None = None,
    entropy_weight: float = 0.0,
) -> torch.Tensor:
    """``L = L_RL + λ L_BC - β H`` (``l_bc`` may be ``None`` when λ = 0 and it was not computed; ``entropy`` H, the mean
    anchor-choice entropy in nats, may be ``None`` when β = 0 or the planner makes no choice, and then adds nothing)."""
    if l_bc is None and bc_weight != 0:
        raise ValueError(f"grpo_loss: bc_weight is {bc_weight} but no L_BC was given")
    loss = l_rl if l_bc is None else l_rl + bc_weight * l_bc
    return loss if entropy is None or entropy_weight == 0 else loss - entropy_weight * entropy
