"""``diffusion-drive``: a truncated-diffusion planner over k-means anchors, after DiffusionDrive (Liao et al., CVPR 2025).

K anchors — k-means centres of the train split's expert trajectories
(:mod:`~adr1.planning.diffusion.anchors`), kept as a buffer in the weights — replace
DiffusionDrive's pure-noise start: a chain starts from one anchor noised only to the small
``truncation_step`` of a 1000-step schedule and takes ``inference_steps`` = 2 DDIM steps.
One small transformer decoder serves both heads. A trajectory state and its diffusion step
become one query token: an MLP of the state, plus the BEV features bilinearly read at its 8
positions (DiffusionDrive's spatial cross-attention at the trajectory's points, in spirit),
plus the condition (ego status, command, step). Each layer cross-attends to the BEV tokens
and runs an FFN modulated by the condition (DiffusionDrive's timestep modulation). The
trajectory head predicts the clean trajectory x̂_0 (as a correction of the input), the
confidence head one logit per trajectory. Trajectories never attend to each other, so a
chain's denoising does not depend on the other chains sampled with it.

Policy: the anchor logits are the confidence head's output for the K anchors at the
truncation step without noise; a stochastic chain draws its anchor from their softmax (the
chain's ``choices``), noises it with fresh noise and denoises with η > 0; the deterministic
plan takes the most confident anchor, no noise, η = 0. An
:class:`~adr1.planning.diffusion.base.Exploration` tempers that softmax (τ), scales the start
noise and sets η of the stochastic chains.

Imitation loss (DiffusionDrive's): the anchor nearest the expert (mean position distance)
is the classification target (cross-entropy over the K logits), and that anchor, noised
``noise_samples`` times to uniform steps in ``0..truncation_step``, is denoised and regressed
onto the expert with the L1 loss in metres and radians; the two terms are weighted
``classification_weight`` and ``regression_weight``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import torch
import torch.nn.functional as F
from torch import nn

from adr1.data.clip import PLAN_POSES
from adr1.occupancy.grid import OCC3D
from adr1.planning.diffusion.anchors import nearest_anchor
from adr1.planning.diffusion.base import DEFAULT_EXPLORATION, DiffusionPlanner, Exploration, gaussian, random_steps
from adr1.planning.diffusion.config import DiffusionConfig
from adr1.planning.diffusion.encoder import Context, sample_points
from adr1.planning.diffusion.layers import Attention, TimestepEmbedding, cross_attend, feed_forward, modulate
from adr1.planning.diffusion.normalization import STATE_DIM
from adr1.planning.observation import Observation

KIND = "diffusion-drive"


@dataclass(frozen=True)
class DiffusionDriveConfig(DiffusionConfig):
    """:class:`DiffusionConfig` plus the anchors, the truncation and the loss weights."""

    diffusion_timesteps: int = 1000
    beta_schedule: str = "linear"
    inference_steps: int = 2
    num_anchors: int = 20
    """K: k-means anchor trajectories."""
    truncation_step: int = 50
    """Chains start at this diffusion timestep of the schedule (truncated diffusion)."""
    classification_weight: float = 1.0
    """Weight of the anchor-classification loss."""
    regression_weight: float = 1.0
    """Weight of the trajectory-regression loss."""

    PRESETS: ClassVar[dict[str, dict[str, Any]]] = {
        "tiny": {},
        "paper": {
            "grid": OCC3D,
            "patch_size": 2,
            "encoder_widths": (64, 128, 256, 256),
            "d_model": 256,
            "heads": 8,
            "layers": 4,
        },
    }

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.num_anchors < 1:
            raise ValueError(f"DiffusionDriveConfig.num_anchors must be at least 1, got {self.num_anchors}")
        if not 0 <= self.truncation_step < self.diffusion_timesteps or self.inference_steps > self.truncation_step + 1:
            raise ValueError(
                f"DiffusionDriveConfig: truncation_step={self.truncation_step} must lie in 0..diffusion_timesteps-1="
                f"{self.diffusion_timesteps - 1} and allow inference_steps={self.inference_steps} steps"
            )


class TrajectoryQuery(nn.Module):
    """One query token float[B, R, d] per trajectory: an MLP of its state plus the BEV features read at its 8 positions."""

    def __init__(self, config: DiffusionDriveConfig) -> None:
        super().__init__()
        d = config.d_model
        self.config = config
        self.state = nn.Sequential(nn.Linear(PLAN_POSES * STATE_DIM, d), nn.SiLU(), nn.Linear(d, d))
        self.points = nn.Linear(PLAN_POSES * d, d)

    def forward(self, states: torch.Tensor, positions: torch.Tensor, ctx: Context) -> torch.Tensor:
        """States float[B, R, 8, D] whose metric positions are ``positions`` float[B, R, 8, 2]."""
        features = sample_points(ctx.features, positions, self.config)
        return self.state(states.flatten(-2)) + self.points(features.flatten(-2))


class AnchorDecoderLayer(nn.Module):
    """Cross-attention of the trajectory queries to the BEV tokens, then an FFN modulated by the condition [B, R, d]."""

    def __init__(self, d: int, heads: int) -> None:
        super().__init__()
        self.norm_cross, self.norm_ffn = nn.LayerNorm(d), nn.LayerNorm(d)
        self.cross_attention = Attention(d, heads)
        self.ffn = feed_forward(d)
        self.modulation = nn.Sequential(nn.SiLU(), nn.Linear(d, 2 * d))

    def forward(self, tokens: torch.Tensor, context: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        tokens = tokens + cross_attend(self.cross_attention, self.norm_cross(tokens), context)
        shift, scale = self.modulation(cond).chunk(2, dim=-1)
        return tokens + self.ffn(modulate(self.norm_ffn(tokens), shift, scale))


class DiffusionDrivePlanner(DiffusionPlanner):
    """The ``diffusion-drive`` planner (module docstring); ``anchors`` float32[K, 8, 3] metric anchor-frame poses."""

    kind = KIND
    config_class = DiffusionDriveConfig
    prediction = "sample"
    has_choices = True
    config: DiffusionDriveConfig
    anchors: torch.Tensor

    def __init__(self, config: DiffusionDriveConfig) -> None:
        super().__init__(config)
        d = config.d_model
        self.query = TrajectoryQuery(config)
        self.time = TimestepEmbedding(d)
        self.layers = nn.ModuleList(AnchorDecoderLayer(d, config.heads) for _ in range(config.layers))
        self.norm = nn.LayerNorm(d)
        self.trajectory_head = nn.Linear(d, PLAN_POSES * STATE_DIM)
        self.confidence_head = nn.Sequential(nn.Linear(d, d), nn.SiLU(), nn.Linear(d, 1))
        self.register_buffer("anchors", torch.zeros(config.num_anchors, PLAN_POSES, 3))

    @property
    def start_step(self) -> int:
        return self.config.truncation_step

    def predict(self, ctx: Context, states: torch.Tensor, t: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(x̂_0 float[B, R, 8, D], confidence logits float[B, R])`` of states [B, R, 8, D] at steps int[B, R]."""
        cond = ctx.cond[:, None] + self.time(t)
        tokens = self.query(states, self.normalizer.decode(states)[..., :2], ctx) + cond
        for layer in self.layers:
            tokens = layer(tokens, ctx.tokens, cond)
        tokens = self.norm(tokens)
        return states + self.trajectory_head(tokens).view(states.shape), self.confidence_head(tokens).squeeze(-1)

    def denoise(self, ctx: Context, states: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        return self.predict(ctx, states, t)[0]

    def anchor_states(self) -> torch.Tensor:
        """float[K, 8, D]: the anchors in the normalised space."""
        return self.normalizer.encode(self.anchors)

    def anchor_logits(self, ctx: Context) -> torch.Tensor:
        """float[B, K]: the confidence of each anchor, read at the truncation step without noise."""
        b = ctx.cond.shape[0]
        a = self.anchor_states().expand(b, -1, -1, -1)
        t = torch.full(a.shape[:2], self.config.truncation_step, device=a.device)
        return self.predict(ctx, self.scheduler.add_noise(a, torch.zeros_like(a), t), t)[1]

    def choice_logits(self, ctx: Context) -> torch.Tensor:
        return self.anchor_logits(ctx)

    def start(
        self, ctx: Context, group: int, generator: torch.Generator | None, exploration: Exploration = DEFAULT_EXPLORATION
    ) -> tuple[torch.Tensor, torch.Tensor]:
        logits = self.anchor_logits(ctx)
        b = logits.shape[0]
        if generator is None:
            choices = logits.argmax(1, keepdim=True).expand(b, group)
        else:
            probs = (logits / exploration.anchor_temperature).softmax(-1).to(generator.device)
            choices = torch.multinomial(probs, group, replacement=True, generator=generator).to(logits.device)
        a = self.anchor_states()[choices]
        noise = torch.zeros_like(a) if generator is None else gaussian(a.shape, generator, a.device) * exploration.start_noise_scale
        return self.scheduler.add_noise(a, noise, torch.full(choices.shape, self.config.truncation_step, device=a.device)), choices

    def imitation_loss(self, obs: Observation, expert: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        """``classification_weight · CE(anchor logits, nearest anchor) + regression_weight · L1(denoised nearest anchor, expert)``."""
        expert = self.checked_expert(expert, len(obs))
        ctx = self.encode(obs)
        target = nearest_anchor(expert, self.anchors)
        classification = F.cross_entropy(self.anchor_logits(ctx), target)
        b, r = len(obs), self.config.noise_samples
        a = self.anchor_states()[target][:, None].expand(b, r, -1, -1)
        t = random_steps(self.config.truncation_step + 1, (b, r), generator, a.device)
        x_t = self.scheduler.add_noise(a, gaussian(a.shape, generator, a.device), t)
        regression = (self.normalizer.decode(self.denoise(ctx, x_t, t)) - expert[:, None]).abs().mean()
        return self.config.classification_weight * classification + self.config.regression_weight * regression
