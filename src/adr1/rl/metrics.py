"""What a GRPO run logs per step (``metrics.jsonl``) and its picture (``refine_curves.png``).

A record is computed from the whole step's batch (all ranks' rows), so it is the same
whatever the number of ranks. Keys:

- ``step`` (1-based: the record after the ``step``-th optimiser update), ``lr``;
- ``loss`` = ``l_rl`` + λ ``l_bc`` (``l_bc`` is ``null`` when λ = 0), ``grad_norm`` (global L2 norm
  before clipping);
- ``reward_mean``, ``reward_std`` (over all B·G candidates), ``reward_min``, ``reward_max``,
  ``reward_group_std`` (mean over groups of the within-group std: what GRPO learns from);
- ``collision``, ``offroad``, ``clearance``, ``stability``, ``progress``, ``velocity``,
  ``safety_penalty``: means over candidates of the reward components (non-negative
  magnitudes, see :mod:`adr1.reward`), switched-off components included;
- ``collision_share`` / ``offroad_share``: share of candidates with a collision (offroad) term > 0;
- ``advantage_range``: mean over groups of max A − min A; ``flat_groups``: share of groups
  whose rewards are all equal (their advantages are zero, they teach nothing);
- ``log_prob_mean``: mean log π_θ of the sampled chains (before the update);
- ``deterministic_reward``: mean over the batch's observations of the critic's reward of the
  deterministic plan (η = 0 from the argmax anchor: the plan ``adr1 evaluate`` scores);
- planners with a categorical choice (diffusion-drive) only: ``anchor_entropy``, mean over
  observations of the entropy (nats) of the tempered choice softmax(logits / τ), and
  ``distinct_anchors``, mean over groups of the number of distinct anchors the G chains drew.

With ``include_deterministic`` the groups have G+1 members (the deterministic plan last), and
the reward, component, advantage and log π statistics are over those G+1.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import torch

from adr1.reward import COMPONENTS
from adr1.train.curves import plot_training_curves

CURVES_FILE = "refine_curves.png"
LOGGED_COMPONENTS: tuple[str, ...] = (*COMPONENTS, "safety_penalty")
"""Reward breakdown fields logged per step, in this order (the columns of ``components`` in :func:`step_record`)."""


def step_record(
    step: int,
    lr: float,
    loss: float,
    l_rl: float,
    l_bc: float | None,
    grad_norm: float,
    rewards: torch.Tensor,
    components: torch.Tensor,
    advantages: torch.Tensor,
    log_probs: torch.Tensor,
    *,
    deterministic_rewards: torch.Tensor | None = None,
    anchor_entropy: torch.Tensor | None = None,
    distinct_anchors: torch.Tensor | None = None,
) -> dict[str, Any]:
    """The metrics record of one step from the full batch.

    ``rewards``, ``advantages``, ``log_probs`` float[B, G]; ``components`` float[B, G, C] with the
    C = len(:data:`LOGGED_COMPONENTS`) breakdown fields in that order. ``deterministic_rewards``,
    ``anchor_entropy`` (nats) and ``distinct_anchors`` float[B], one per observation; a key whose
    values are ``None`` is left out of the record.
    """
    r = rewards.double()
    record: dict[str, Any] = {
        "step": int(step),
        "lr": float(lr),
        "loss": float(loss),
        "l_rl": float(l_rl),
        "l_bc": None if l_bc is None else float(l_bc),
        "grad_norm": float(grad_norm),
        "reward_mean": float(r.mean()),
        "reward_std": float(r.std(unbiased=False)),
        "reward_min": float(r.min()),
        "reward_max": float(r.max()),
        "reward_group_std": float(r.std(dim=1, unbiased=False).mean()),
    }
    for k, name in enumerate(LOGGED_COMPONENTS):
        record[name] = float(components[..., k].double().mean())
    record["collision_share"] = float((components[..., LOGGED_COMPONENTS.index("collision")] > 0).double().mean())
    record["offroad_share"] = float((components[..., LOGGED_COMPONENTS.index("offroad")] > 0).double().mean())
    a = advantages.double()
    record["advantage_range"] = float((a.amax(dim=1) - a.amin(dim=1)).mean())
    record["flat_groups"] = float((r.amax(dim=1) == r.amin(dim=1)).double().mean())
    record["log_prob_mean"] = float(log_probs.double().mean())
    for name, values in (
        ("deterministic_reward", deterministic_rewards),
        ("anchor_entropy", anchor_entropy),
        ("distinct_anchors", distinct_anchors),
    ):
        if values is not None:
            record[name] = float(values.double().mean())
    return record


SMOOTHING = 10
"""Steps of the trailing mean drawn over the per-step reward (batches differ, so the raw mean is noisy)."""
CURVE_PANELS: dict[str, tuple[str, ...]] = {
    "GRPO loss L_RL": ("l_rl",),
    "BC loss L_BC (before λ)": ("l_bc",),
    "critic reward": ("reward_mean", f"reward_mean, mean of last {SMOOTHING} steps", "reward_group_std", "deterministic_reward"),
    "share of candidates / groups": ("collision_share", "offroad_share", "flat_groups"),
}
"""The panels of ``refine_curves.png``: title -> metrics keys."""


def plot_curves(records: Sequence[dict[str, Any]], path: Path, title: str) -> Path:
    """Losses, reward (raw and trailing mean) and collision / off-road / flat-group shares per step, as a PNG at ``path``."""
    smooth = f"reward_mean, mean of last {SMOOTHING} steps"
    rewards = [r["reward_mean"] for r in records]
    shown = [{**r, smooth: sum(rewards[max(0, n + 1 - SMOOTHING) : n + 1]) / min(n + 1, SMOOTHING)} for n, r in enumerate(records)]
    return plot_training_curves(shown, CURVE_PANELS, path, suptitle=title)
