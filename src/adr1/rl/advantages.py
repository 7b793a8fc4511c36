"""Standardised advantages (paper §3.3): how much better each rollout is than its group (or the batch).

GRPO replaces a learned value baseline by the group itself: the G rollouts sampled for one
observation are scored, and each rollout's advantage is its reward's distance from the group
mean in units of the group's spread (:func:`group_advantages`). :func:`batch_advantages`
standardises by the whole batch instead; :func:`shuffle_advantages` is the null control.
"""

from __future__ import annotations

import numpy as np
import torch

from adr1.rl.batches import SHUFFLE_STREAM, stream_seed
from adr1.rl.config import ADVANTAGE_EPS, ADVANTAGE_NORMS, RefineConfig


def _checked(rewards: torch.Tensor | np.ndarray, eps: float, floor: float, where: str) -> torch.Tensor:
    r = torch.as_tensor(rewards, dtype=torch.float64)
    if r.ndim != 2 or r.shape[1] < 1:
        raise ValueError(f"{where}: rewards must be float[B, G] (one group per row), got shape {list(r.shape)}")
    if not bool(torch.isfinite(r).all()):
        b, i = (int(v) for v in torch.nonzero(~torch.isfinite(r))[0])
        raise ValueError(f"{where}: reward of rollout {i} in group {b} is NaN or infinite")
    if not eps >= 0:
        raise ValueError(f"{where}: eps must be >= 0, got {eps}")
    if not floor >= 0:
        raise ValueError(f"{where}: std floor must be >= 0, got {floor}")
    return r


def group_advantages(rewards: torch.Tensor | np.ndarray, eps: float = ADVANTAGE_EPS, floor: float = 0.0) -> torch.Tensor:
    """``A[b, i] = (r[b, i] - mean_j r[b, j]) / (max(std_j r[b, j], floor) + eps)`` for rewards float[B, G].

    Each row is one group (the G rollouts of one observation). ``std`` is the population
    standard deviation (divisor G), as the paper's ``std({r_j})``; ``floor`` (reward units)
    keeps a group whose rewards barely differ from being blown up to unit advantages. A group
    whose rewards are all equal, G = 1 included, gets exactly zero advantages: it says nothing
    about which rollout is better. Returns float64[B, G] on the rewards' device.
    """
    r = _checked(rewards, eps, floor, "group_advantages")
    mean = r.mean(dim=1, keepdim=True)
    std = r.std(dim=1, unbiased=False, keepdim=True).clamp(min=floor)
    flat = r.amax(dim=1, keepdim=True) == r.amin(dim=1, keepdim=True)
    return torch.where(flat, torch.zeros_like(r), (r - mean) / (std + eps))


def batch_advantages(rewards: torch.Tensor | np.ndarray, eps: float = ADVANTAGE_EPS, floor: float = 0.0) -> torch.Tensor:
    """``A = (r - mean r) / (max(std r, floor) + eps)`` with mean and population std over all B·G rewards float[B, G].

    A batch whose rewards are all equal gets exactly zero advantages. Returns float64[B, G].
    """
    r = _checked(rewards, eps, floor, "batch_advantages")
    if bool(r.max() == r.min()):
        return torch.zeros_like(r)
    return (r - r.mean()) / (r.std(unbiased=False).clamp(min=floor) + eps)


def standardise_advantages(
    rewards: torch.Tensor | np.ndarray, norm: str = "group", eps: float = ADVANTAGE_EPS, floor: float = 0.0
) -> torch.Tensor:
    """The advantages float64[B, G] of rewards float[B, G] standardised per ``norm`` (one of :data:`ADVANTAGE_NORMS`)."""
    if norm == "group":
        return group_advantages(rewards, eps, floor)
    if norm == "batch":
        return batch_advantages(rewards, eps, floor)
    raise ValueError(f"standardise_advantages: unknown normalisation {norm!r}; choose one of {ADVANTAGE_NORMS}")


def shuffle_advantages(advantages: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
    """``advantages`` float[B, G] permuted over all B·G entries by ``torch.randperm(B·G, generator)`` (the null control)."""
    flat = advantages.reshape(-1)
    order = torch.randperm(flat.numel(), generator=generator).to(flat.device)
    return flat[order].view(advantages.shape)


def step_advantages(rewards: torch.Tensor | np.ndarray, config: RefineConfig, step: int) -> torch.Tensor:
    """The advantages float64[B, G] of step ``step`` (0-based) from the whole batch's rewards float[B, G].

    Standardised per ``config.advantage_norm`` with ``advantage_eps`` and ``advantage_std_floor``;
    with ``shuffle_advantages`` permuted by a generator seeded ``(seed, step)`` on the
    :data:`~adr1.rl.batches.SHUFFLE_STREAM`. A function of the full batch and ``(seed, step)``
    only, so under DDP every rank computes the same tensor and takes its rows.
    """
    a = standardise_advantages(rewards, config.advantage_norm, config.advantage_eps, config.advantage_std_floor)
    if not config.shuffle_advantages:
        return a
    return shuffle_advantages(a, torch.Generator().manual_seed(stream_seed(config.seed, step, 0, SHUFFLE_STREAM)))
