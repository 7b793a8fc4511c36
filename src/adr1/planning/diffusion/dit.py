"""``dit-ddim``: a DiT that denoises the whole 8-pose trajectory from pure noise, in the manner of ReCogDrive's planner.

ReCogDrive (Li et al., 2025) conditions a diffusion transformer on a vision-language model's
hidden states; here the condition is what every planner of this project sees — the BEV
tokens of the current occupancy, the ego status and the command — and there is no language
model. The network predicts the noise ε of the normalised trajectory, one token per row of
the state (per temporal mode of x, y and yaw). Each
block is adaLN-zero (Peebles & Xie, 2023): shift, scale and gate of the self-attention and
the MLP come from the timestep embedding plus the condition vector (ego status + command +
pooled BEV), and are zero at initialisation so that every block starts as the identity; a
cross-attention to the BEV tokens sits between them (as in PixArt-α). Training is DDPM's
ε-prediction MSE over a ``diffusion_timesteps`` cosine schedule; sampling is DDIM from pure noise
(step T-1) in ``inference_steps`` steps, η > 0 and the std floor when stochastic, η = 0 from
the zero state (the mode of the prior) when deterministic. There is no categorical choice.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import torch
from torch import nn

from adr1.data.clip import PLAN_POSES
from adr1.occupancy.grid import OCC3D
from adr1.planning.diffusion.base import DEFAULT_EXPLORATION, DiffusionPlanner, Exploration, gaussian, random_steps
from adr1.planning.diffusion.config import DiffusionConfig
from adr1.planning.diffusion.encoder import Context
from adr1.planning.diffusion.layers import Attention, StateTokens, TimestepEmbedding, cross_attend, feed_forward, modulate, self_attend
from adr1.planning.diffusion.normalization import STATE_DIM
from adr1.planning.observation import Observation

KIND = "dit-ddim"


@dataclass(frozen=True)
class DiTConfig(DiffusionConfig):
    """:class:`DiffusionConfig` with the DiT's defaults: 4 blocks, a 100-step cosine schedule, 10 DDIM steps."""

    layers: int = 4

    PRESETS: ClassVar[dict[str, dict[str, Any]]] = {
        "tiny": {},
        "paper": {
            "grid": OCC3D,
            "patch_size": 2,
            "encoder_widths": (64, 128, 256, 384),
            "d_model": 384,
            "heads": 6,
            "layers": 12,
        },
    }


class DiTBlock(nn.Module):
    """adaLN-zero self-attention and MLP around a cross-attention to the BEV tokens."""

    def __init__(self, d: int, heads: int) -> None:
        super().__init__()
        self.norm_self = nn.LayerNorm(d, elementwise_affine=False)
        self.norm_cross = nn.LayerNorm(d)
        self.norm_mlp = nn.LayerNorm(d, elementwise_affine=False)
        self.self_attention = Attention(d, heads)
        self.cross_attention = Attention(d, heads)
        self.mlp = feed_forward(d)
        projection = nn.Linear(d, 6 * d)
        nn.init.zeros_(projection.weight)
        nn.init.zeros_(projection.bias)
        self.modulation = nn.Sequential(nn.SiLU(), projection)

    def forward(self, tokens: torch.Tensor, context: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        shift1, scale1, gate1, shift2, scale2, gate2 = self.modulation(cond).unsqueeze(-2).chunk(6, dim=-1)
        tokens = tokens + gate1 * self_attend(self.self_attention, modulate(self.norm_self(tokens), shift1, scale1))
        tokens = tokens + cross_attend(self.cross_attention, self.norm_cross(tokens), context)
        return tokens + gate2 * self.mlp(modulate(self.norm_mlp(tokens), shift2, scale2))


class DiTPlanner(DiffusionPlanner):
    """The ``dit-ddim`` planner (module docstring)."""

    kind = KIND
    config_class = DiTConfig
    prediction = "epsilon"
    config: DiTConfig

    def __init__(self, config: DiTConfig) -> None:
        super().__init__(config)
        d = config.d_model
        self.state_tokens = StateTokens(d)
        self.time = TimestepEmbedding(d)
        self.blocks = nn.ModuleList(DiTBlock(d, config.heads) for _ in range(config.layers))
        self.final_norm = nn.LayerNorm(d, elementwise_affine=False)
        final_projection = nn.Linear(d, 2 * d)
        self.final_modulation = nn.Sequential(nn.SiLU(), final_projection)
        self.head = nn.Linear(d, STATE_DIM)
        for layer in (final_projection, self.head):
            nn.init.zeros_(layer.weight)
            nn.init.zeros_(layer.bias)

    @property
    def start_step(self) -> int:
        return self.config.diffusion_timesteps - 1

    def denoise(self, ctx: Context, states: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        tokens = self.state_tokens(states)
        cond = ctx.cond[:, None] + self.time(t)
        for block in self.blocks:
            tokens = block(tokens, ctx.tokens, cond)
        shift, scale = self.final_modulation(cond).unsqueeze(-2).chunk(2, dim=-1)
        return self.head(modulate(self.final_norm(tokens), shift, scale))

    def start(
        self, ctx: Context, group: int, generator: torch.Generator | None, exploration: Exploration = DEFAULT_EXPLORATION
    ) -> tuple[torch.Tensor, None]:
        shape = (ctx.cond.shape[0], group, PLAN_POSES, STATE_DIM)
        device = ctx.cond.device
        if generator is None:
            return torch.zeros(shape, device=device), None
        return gaussian(shape, generator, device) * exploration.start_noise_scale, None

    def imitation_loss(self, obs: Observation, expert: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        """ε-prediction MSE at uniform steps ``0 .. diffusion_timesteps-1``, ``noise_samples`` draws per observation."""
        x0 = self.normalizer.encode(self.checked_expert(expert, len(obs)))
        ctx = self.encode(obs)
        x0 = x0[:, None].expand(-1, self.config.noise_samples, -1, -1)
        t = random_steps(self.config.diffusion_timesteps, x0.shape[:2], generator, x0.device)
        noise = gaussian(x0.shape, generator, x0.device)
        return (self.denoise(ctx, self.scheduler.add_noise(x0, noise, t), t) - noise).pow(2).mean()
