"""Transformer pieces of the trajectory networks.

Trajectories travel as tokens ``[B, R, ..., d]``: B observations, R trajectories (chains,
anchors or noise draws) per observation, then one token per trajectory (DiffusionDrive) or
one token per row of the normalised state — per temporal mode, see
:mod:`~adr1.planning.diffusion.normalization` — (the DiT), d channels. Self-attention runs
over the 8 row tokens of one trajectory; cross-attention lets every token of every trajectory of an observation read
that observation's BEV tokens ``[B, N, d]`` — all queries of one observation go in one
call, so the context is never copied R times.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from adr1.attention import Attention, feed_forward
from adr1.data.clip import PLAN_POSES
from adr1.planning.diffusion.normalization import STATE_DIM

__all__ = ["Attention", "StateTokens", "TimestepEmbedding", "cross_attend", "feed_forward", "modulate", "self_attend", "timestep_embedding"]


def timestep_embedding(t: torch.Tensor, dim: int, max_period: float = 10_000.0) -> torch.Tensor:
    """float[*t.shape, dim]: sinusoidal features of integer diffusion steps ``t`` (as in DDPM / DiT)."""
    half = dim // 2
    freqs = torch.exp(-math.log(max_period) * torch.arange(half, dtype=torch.float32, device=t.device) / half)
    angles = t.float()[..., None] * freqs
    return torch.cat([angles.cos(), angles.sin()], dim=-1)


class TimestepEmbedding(nn.Module):
    """Integer steps int[...] → float[..., d]: sinusoidal features through a two-layer MLP."""

    def __init__(self, d: int) -> None:
        super().__init__()
        self.d = d
        self.mlp = nn.Sequential(nn.Linear(d, d), nn.SiLU(), nn.Linear(d, d))

    def forward(self, t: torch.Tensor) -> torch.Tensor:
        return self.mlp(timestep_embedding(t, self.d))


class StateTokens(nn.Module):
    """Normalised states float[B, R, 8, D] → one token per state row float[B, R, 8, d] (a linear map plus a learnt row embedding)."""

    def __init__(self, d: int) -> None:
        super().__init__()
        self.embed = nn.Linear(STATE_DIM, d)
        self.position = nn.Parameter(torch.randn(PLAN_POSES, d) * 0.02)

    def forward(self, states: torch.Tensor) -> torch.Tensor:
        return self.embed(states) + self.position


def self_attend(attention: Attention, tokens: torch.Tensor) -> torch.Tensor:
    """``attention`` over the 8 row tokens of each trajectory: tokens [B, R, 8, d] → [B, R, 8, d]."""
    b, r, p, d = tokens.shape
    return attention(tokens.reshape(b * r, p, d)).view(b, r, p, d)


def cross_attend(attention: Attention, tokens: torch.Tensor, context: torch.Tensor) -> torch.Tensor:
    """``attention`` of every token [B, ..., d] over its observation's context [B, N, d]."""
    b, d = tokens.shape[0], tokens.shape[-1]
    return attention(tokens.reshape(b, -1, d), context).view(tokens.shape)


def modulate(x: torch.Tensor, shift: torch.Tensor, scale: torch.Tensor) -> torch.Tensor:
    """``x · (1 + scale) + shift`` (adaLN / FiLM modulation; shift and scale broadcast against x)."""
    return x * (1 + scale) + shift
