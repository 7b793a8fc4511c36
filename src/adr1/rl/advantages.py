"""Group-standardised advantages (paper §3.3): how much better each rollout is than its group.

GRPO replaces a learned value baseline by the group itself: the G rollouts sampled for one
observation are scored, and each rollout's advantage is its reward's distance from the group
mean in units of the group's spread.
"""

from __future__ import annotations

import numpy as np
import torch

from adr1.rl.config import ADVANTAGE_EPS


def group_advantages(rewards: torch.Tensor | np.ndarray, eps: float = ADVANTAGE_EPS) -> torch.Tensor:
    """``A[b, i] = (r[b, i] - mean_j r[b, j]) / (std_j r[b, j] + eps)`` for rewards float[B, G].

    Each row is one group (the G rollouts of one observation). ``std`` is the population
    standard deviation (divisor G), as the paper's ``std({r_j})``. A group whose rewards are
    all equal, G = 1 included, gets exactly zero advantages: it says nothing about which
    rollout is better. Returns float64[B, G] on the rewards' device.
    """
    r = torch.as_tensor(rewards, dtype=torch.float64)
    if r.ndim != 2 or r.shape[1] < 1:
        raise ValueError(f"group_advantages: rewards must be float[B, G] (one group per row), got shape {list(r.shape)}")
    if not bool(torch.isfinite(r).all()):
        b, i = (int(v) for v in torch.nonzero(~torch.isfinite(r))[0])
        raise ValueError(f"group_advantages: reward of rollout {i} in group {b} is NaN or infinite")
    if not eps >= 0:
        raise ValueError(f"group_advantages: eps must be >= 0, got {eps}")
    mean = r.mean(dim=1, keepdim=True)
    std = r.std(dim=1, unbiased=False, keepdim=True)
    flat = r.amax(dim=1, keepdim=True) == r.amin(dim=1, keepdim=True)
    return torch.where(flat, torch.zeros_like(r), (r - mean) / (std + eps))
