"""The transformer layers the world model's forecaster and the diffusion planners share.

Tokens are ``float[N, L, d]``: N independent sequences (frames, token positions, trajectories),
L tokens each, d channels.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


class KeyValueCache:
    """The keys and values ``float[N, heads, L, d / heads]`` one :class:`Attention` layer has computed.

    It lets a sequence be decoded a few positions at a time with the same result as one causal
    pass over all of it (a KV cache): see :meth:`Attention.forward`. Empty until first used.
    """

    def __init__(self) -> None:
        self.keys: torch.Tensor | None = None
        self.values: torch.Tensor | None = None

    @property
    def length(self) -> int:
        """Positions held."""
        return 0 if self.keys is None else int(self.keys.shape[2])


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

    def _keys_values(self, context: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        k, v = self.key_value(context).view(context.shape[0], context.shape[1], 2, self.heads, -1).permute(2, 0, 3, 1, 4)
        return k, v

    def forward(
        self, x: torch.Tensor, context: torch.Tensor | None = None, causal: bool = False, cache: KeyValueCache | None = None
    ) -> torch.Tensor:
        """The attended ``float[N, L, d]``.

        With a ``cache``, self-attention treats ``x`` as the newest L positions of a longer
        sequence: their keys and values are appended to the cache and the queries attend to
        every cached position (and, with ``causal``, to the new ones up to their own), which is
        what one call over the whole sequence gives them. Cross-attention computes the
        context's keys and values at the first call and reuses them after (the context must
        then stay the same).
        """
        n, length, d = x.shape
        q = self.query(x).view(n, length, self.heads, -1).transpose(1, 2)
        mask = None
        if cache is None:
            k, v = self._keys_values(x if context is None else context)
        elif context is not None:
            if cache.keys is None or cache.values is None:
                cache.keys, cache.values = self._keys_values(context)
            k, v = cache.keys, cache.values
        else:
            k, v = self._keys_values(x)
            if cache.keys is not None and cache.values is not None:
                k, v = torch.cat([cache.keys, k], dim=2), torch.cat([cache.values, v], dim=2)
            cache.keys, cache.values = k, v
            if causal and length > 1:
                mask = torch.ones(length, k.shape[2], dtype=torch.bool, device=x.device).tril(k.shape[2] - length)
            causal = False
        o = F.scaled_dot_product_attention(q, k, v, attn_mask=mask, is_causal=causal)
        return self.out(o.transpose(1, 2).reshape(n, length, d))


def feed_forward(d: int, ratio: int = 4) -> nn.Sequential:
    """The transformer MLP ``d → ratio·d → d`` with GELU."""
    return nn.Sequential(nn.Linear(d, ratio * d), nn.GELU(), nn.Linear(ratio * d, d))
