"""The transformer layers the world model's forecaster and the diffusion planners share.

Tokens are ``float[N, L, d]``: N independent sequences (frames, token positions, trajectories),
L tokens each, d channels.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


class Attention(nn.Module):
    """Multi-head attention of queries ``x [N, L, d]`` over ``context [N, Lc, d]`` (``None``: self-attention).

    ``causal`` lets query i see context positions 0..i only (self-attention over time).
    """

    def __init__(self, d: int, heads: int) -> None:
        super().__init__()
        if d % heads:
            raise ValueError(f"Attention: width {d} is not divisible by {heads} heads")
        self.heads = heads
        self.query = nn.Linear(d, d)
        self.key_value = nn.Linear(d, 2 * d)
        self.out = nn.Linear(d, d)

    def forward(self, x: torch.Tensor, context: torch.Tensor | None = None, causal: bool = False) -> torch.Tensor:
        n, length, d = x.shape
        context = x if context is None else context
        q = self.query(x).view(n, length, self.heads, -1).transpose(1, 2)
        k, v = self.key_value(context).view(n, context.shape[1], 2, self.heads, -1).permute(2, 0, 3, 1, 4)
        o = F.scaled_dot_product_attention(q, k, v, is_causal=causal)
        return self.out(o.transpose(1, 2).reshape(n, length, d))


def feed_forward(d: int, ratio: int = 4) -> nn.Sequential:
    """The transformer MLP ``d → ratio·d → d`` with GELU."""
    return nn.Sequential(nn.Linear(d, ratio * d), nn.GELU(), nn.Linear(ratio * d, d))
