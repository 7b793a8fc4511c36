"""Configurations of the scene tokenizer and the forecaster.

Two presets of each:

- ``tiny``: the :data:`~adr1.occupancy.grid.TINY` grid (100x100x8 at 0.8 m) on a 2-core CPU.
  Class embedding 8, encoder widths 32 → 64, two stride-2 stages (4x: a 25x25 latent),
  codebook 512 x 128 as in the paper (supplementary A.1).
- ``paper``: the :data:`~adr1.occupancy.grid.OCC3D` grid (200x200x16 at 0.4 m), I²-World-like
  widths 128 → 256, the same 4x downsampling (a 50x50 latent) and codebook 512 x 128.

The forecaster presets (:class:`ForecasterConfig`) merge 2x2 latent cells into one transformer
token (``tiny``: 13x13 tokens per frame, ``paper``: 25x25) and factorise attention into space
(within a frame) and time (across frames at one token position), which is what makes the
``tiny`` preset trainable on two CPU cores. ``paper`` has the paper's 24 layers (12 encoder
+ 12 decoder), 16 heads and d = 1024.

The training settings are apart from these architectures: :data:`TOKENIZER_TRAINING` and
:data:`WORLD_MODEL_TRAINING` (:class:`~adr1.train.settings.TrainSettings`, the defaults of
``adr1 train-tokenizer`` and ``adr1 train-world-model``) and :class:`MixingSettings` (real and
counterfactual clips). They live here, not beside the torch trainers, so that ``--help`` shows
them without importing torch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

from adr1.config import Config, ConfigError, choices
from adr1.errors import did_you_mean
from adr1.occupancy.grid import OCC3D, TINY, GridSpec
from adr1.train.settings import TrainSettings

CLASS_LOSSES: tuple[str, ...] = ("focal", "cross_entropy")
"""Per-voxel class losses :func:`adr1.world_model.losses.tokenizer_loss` knows."""
FRAMES: tuple[str, ...] = ("ego", "anchor")
"""Frame conventions a learned world model can be trained and imagine in (:mod:`adr1.occupancy.frames`)."""
PRIORS: tuple[str, ...] = ("voxels", "tokens", "none")
"""How a forecaster uses the motion-compensated last frame (:mod:`adr1.world_model.priors`)."""


@dataclass(frozen=True)
class TokenizerConfig(Config):
    """Architecture and loss settings of a :class:`~adr1.world_model.tokenizer.SceneTokenizer`.

    Each voxel's class embedding (plus one channel for ego) is folded over the grid's Z into BEV
    channels; each encoder stage halves X and Y, so the latent is ``(X, Y) / 2**len(widths)``.
    Vector quantisation is ``vector_quantize_pytorch.VectorQuantize`` with an EMA codebook. The
    loss (:func:`~adr1.world_model.losses.tokenizer_loss`) is
    ``class + lovasz_weight * lovasz + ego_weight * ego_bce + vq_weight * vq``.
    """

    name: str
    """Preset name."""
    grid: GridSpec
    """The voxel grid the tokenizer reads."""
    class_embed_dim: int = 8
    """Channels per voxel for its class."""
    widths: tuple[int, ...] = (32, 64)
    """Channels after each encoder stage (each a multiple of norm_groups)."""
    latent_dim: int = 128
    """Channels per latent cell = the codebook dimension."""
    norm_groups: int = 8
    """Groups of every GroupNorm."""
    codebook_size: int = 512
    """Codes in the codebook."""
    vq_decay: float = 0.99
    """EMA decay of the codebook."""
    commitment_weight: float = 0.25
    """Weight of the commitment loss inside the VQ loss."""
    vq_kmeans_init: bool = True
    """Initialise the codebook by k-means on the first batch."""
    vq_kmeans_iters: int = 10
    """k-means rounds of that initialisation."""
    vq_dead_code_ratio: float = 0.05
    """Codes whose EMA cluster size falls below this times the mean are re-seeded from the batch."""
    vq_cosine_sim: bool = False
    """Cosine instead of Euclidean distance to the codes."""
    class_loss: str = field(default="focal", metadata=choices(CLASS_LOSSES))
    """Per-voxel class loss: focal (with focal_gamma) or cross_entropy."""
    focal_gamma: float = 2.0
    """γ of the focal loss."""
    class_weights: tuple[float, ...] | None = None
    """One weight per class for the class loss (none: uniform)."""
    lovasz_weight: float = 1.0
    """Weight of the Lovász loss."""
    ego_weight: float = 1.0
    """Weight of the ego BCE."""
    ego_pos_weight: float = 100.0
    """The ego BCE weighs ego voxels this many times (the ego is about 40 of a tiny frame's 80,000 voxels; at 20 the decoder still drew
    no ego after 150 steps)."""
    vq_weight: float = 1.0
    """Weight of the VQ loss."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "widths", tuple(int(w) for w in self.widths))
        if self.class_weights is not None:
            object.__setattr__(self, "class_weights", tuple(float(w) for w in self.class_weights))
        if not self.widths or any(w <= 0 or w % self.norm_groups for w in self.widths):
            raise ConfigError(f"TokenizerConfig.widths must be positive multiples of norm_groups={self.norm_groups}, got {self.widths}")
        for name in ("class_embed_dim", "latent_dim", "codebook_size", "vq_kmeans_iters", "norm_groups"):
            if int(getattr(self, name)) <= 0:
                raise ConfigError(f"TokenizerConfig.{name} must be positive, got {getattr(self, name)}")
        factor = self.downsample
        if any(s % factor for s in self.grid.bev_shape):
            raise ConfigError(f"TokenizerConfig.grid: X, Y = {self.grid.bev_shape} must be divisible by the downsampling {factor}")
        if not 0.0 < self.vq_decay < 1.0:
            raise ConfigError(f"TokenizerConfig.vq_decay must be in (0, 1), got {self.vq_decay}")
        if not 0.0 <= self.vq_dead_code_ratio < 1.0:
            raise ConfigError(f"TokenizerConfig.vq_dead_code_ratio must be in [0, 1), got {self.vq_dead_code_ratio}")
        if self.class_loss not in CLASS_LOSSES:
            raise ConfigError(f"TokenizerConfig.class_loss must be one of {CLASS_LOSSES}, got {self.class_loss!r}")
        for name in ("commitment_weight", "focal_gamma", "lovasz_weight", "ego_weight", "ego_pos_weight", "vq_weight"):
            if not float(getattr(self, name)) >= 0.0:
                raise ConfigError(f"TokenizerConfig.{name} must be non-negative, got {getattr(self, name)}")

    @property
    def downsample(self) -> int:
        """How many grid cells along X (and Y) one latent cell covers."""
        return 2 ** len(self.widths)

    @property
    def latent_shape(self) -> tuple[int, int]:
        """``(h, w)``: the latent (token) grid of one frame."""
        x, y = self.grid.bev_shape
        return x // self.downsample, y // self.downsample


TOKENIZER_PRESETS: dict[str, TokenizerConfig] = {
    "tiny": TokenizerConfig(name="tiny", grid=TINY, class_embed_dim=8, widths=(32, 64)),
    "paper": TokenizerConfig(name="paper", grid=OCC3D, class_embed_dim=16, widths=(128, 256), norm_groups=32),
}


def tokenizer_preset(name: str, **overrides: Any) -> TokenizerConfig:
    """The preset ``name`` (``tiny`` or ``paper``), with any field replaced by ``overrides``."""
    try:
        config = TOKENIZER_PRESETS[name]
    except KeyError:
        raise ConfigError(
            f"unknown tokenizer preset {name!r}{did_you_mean(name, TOKENIZER_PRESETS)}; choose one of {sorted(TOKENIZER_PRESETS)}"
        ) from None
    return replace(config, **overrides) if overrides else config


@dataclass(frozen=True)
class ForecasterConfig(Config):
    """Architecture of the trajectory-conditioned forecaster and the switches of the IWM.

    Tokens: ``patch`` x ``patch`` latent cells of the tokenizer become one transformer token;
    ``encoder_layers`` blocks read the H history frames (with the F commanded poses as extra
    tokens), ``decoder_layers`` blocks produce the F future frames. Scheduled sampling feeds a
    future frame the model's own prediction of the previous one with a probability that grows
    linearly from 0 to ``scheduled_sampling_max`` over the first ``scheduled_sampling_ramp``
    share of training.

    ``frame`` is the convention the model reads its history in and imagines in (``"ego"``: each
    frame in the ego frame at its own pose, the commanded one for the future; ``"anchor"``: the
    clip's storage frame). ``prior`` is how it uses the motion-compensated last frame
    (:mod:`adr1.world_model.priors`): ``"tokens"`` feeds the prior's codes to the decoder and adds
    ``copy_logit`` to each cell's prior code; ``"voxels"`` does that and, where the predicted code
    is the prior's, keeps the prior's voxels instead of decoding the code; ``"none"`` forecasts
    without it (the model as it was before issue 13).
    """

    name: str
    """Preset name."""
    frame: str = field(default="ego", metadata=choices(FRAMES))
    """Frame the model reads and imagines in: ego (per-frame ego-centred) or anchor."""
    prior: str = field(default="voxels", metadata=choices(PRIORS))
    """Motion-compensated last frame as a prior: voxels (copy its voxels where the code is kept), tokens, or none."""
    copy_logit: float = 4.0
    """Initial bonus added to the logit of each cell's prior code (learned; with prior none unused)."""
    history: int = 4
    """H: history frames read."""
    future: int = 6
    """F: future frames forecast."""
    patch: int = 2
    """Latent cells per token side."""
    d_model: int = 128
    """Token width."""
    heads: int = 4
    """Attention heads."""
    encoder_layers: int = 2
    """Blocks reading the history."""
    decoder_layers: int = 2
    """Blocks producing the future."""
    mlp_ratio: int = 4
    """Widening of each block's MLP."""
    pose_scale: float = 20.0
    """m: poses enter divided by this."""
    tag: bool = True
    """Trajectory-Aware Gating on."""
    tag_channels: int = 16
    """Channels of TAG's CNN."""
    fidelity_weight: float = 0.001
    """λ of the ego-trajectory fidelity loss (0 switches it off). 0.001 because the fidelity gradient is 10 to 8,000 times the token
    loss's per unit λ (measured at tiny): at 0.02 it set the direction of every clipped step and the token accuracy fell from 0.63 to
    0.34 after 300 steps."""
    fidelity_frames: int = 1
    """How many of each sample's F future frames are decoded for the fidelity loss per step (0 = all F; the tokenizer decoder is the
    costly part on a CPU)."""
    fidelity_ramp: float = 0.5
    """λ ramps linearly from 0 over this share of training (the untrained forecaster's expected codes decode to no ego at all, and its
    first fidelity terms of about 1,000 m² would otherwise swamp the token loss)."""
    scheduled_sampling_max: float = 0.5
    """Final probability of feeding a future frame the model's own prediction."""
    scheduled_sampling_ramp: float = 0.5
    """Share of training over which that probability grows from 0."""

    def __post_init__(self) -> None:
        for name in ("history", "future", "patch", "d_model", "heads", "encoder_layers", "decoder_layers", "mlp_ratio", "tag_channels"):
            if int(getattr(self, name)) <= 0:
                raise ConfigError(f"ForecasterConfig.{name} must be positive, got {getattr(self, name)}")
        if self.frame not in FRAMES:
            raise ConfigError(f"ForecasterConfig.frame must be one of {FRAMES}, got {self.frame!r}")
        if self.prior not in PRIORS:
            raise ConfigError(f"ForecasterConfig.prior must be one of {PRIORS}, got {self.prior!r}")
        if not math.isfinite(self.copy_logit):
            raise ConfigError(f"ForecasterConfig.copy_logit must be a finite number, got {self.copy_logit}")
        if self.d_model % self.heads:
            raise ConfigError(f"ForecasterConfig.d_model={self.d_model} must be divisible by heads={self.heads}")
        if not (math.isfinite(self.pose_scale) and self.pose_scale > 0):
            raise ConfigError(f"ForecasterConfig.pose_scale must be a positive number of metres, got {self.pose_scale}")
        if not (math.isfinite(self.fidelity_weight) and self.fidelity_weight >= 0):
            raise ConfigError(f"ForecasterConfig.fidelity_weight must be >= 0, got {self.fidelity_weight}")
        if not 0 <= self.fidelity_frames <= self.future:
            raise ConfigError(f"ForecasterConfig.fidelity_frames must be in 0..future={self.future}, got {self.fidelity_frames}")
        if not 0.0 < self.fidelity_ramp <= 1.0:
            raise ConfigError(f"ForecasterConfig.fidelity_ramp must be in (0, 1], got {self.fidelity_ramp}")
        if not 0.0 <= self.scheduled_sampling_max <= 1.0 or not 0.0 < self.scheduled_sampling_ramp <= 1.0:
            raise ConfigError(
                "ForecasterConfig: scheduled_sampling_max must be in [0, 1] and scheduled_sampling_ramp in (0, 1], "
                f"got {self.scheduled_sampling_max}, {self.scheduled_sampling_ramp}"
            )

    @property
    def fidelity(self) -> bool:
        """Whether the fidelity loss is on."""
        return self.fidelity_weight > 0

    def token_shape(self, latent_shape: tuple[int, int]) -> tuple[int, int]:
        """Token grid ``(h', w')`` of one frame for a tokenizer latent of ``latent_shape`` (ceil division by ``patch``)."""
        return tuple(-(-s // self.patch) for s in latent_shape)  # type: ignore[return-value]


FORECASTER_PRESETS: dict[str, ForecasterConfig] = {
    "tiny": ForecasterConfig(name="tiny"),
    "paper": ForecasterConfig(
        name="paper", d_model=1024, heads=16, encoder_layers=12, decoder_layers=12, tag_channels=64, fidelity_frames=0
    ),
}


def forecaster_preset(name: str, **overrides: Any) -> ForecasterConfig:
    """The forecaster preset ``name`` (``tiny`` or ``paper``), with any field replaced by ``overrides``."""
    try:
        config = FORECASTER_PRESETS[name]
    except KeyError:
        raise ConfigError(
            f"unknown forecaster preset {name!r}{did_you_mean(name, FORECASTER_PRESETS)}; choose one of {sorted(FORECASTER_PRESETS)}"
        ) from None
    return replace(config, **overrides) if overrides else config


TOKENIZER_TRAINING = TrainSettings(steps=1000, batch_size=8, lr=1e-3, optimizer="adamw", weight_decay=0.01, checkpoint_every=100)
"""The tokenizer's training defaults: AdamW (weight decay 0.01) at a constant 1e-3, 8 frames per step."""
WORLD_MODEL_TRAINING = TrainSettings(
    steps=400,
    batch_size=8,
    lr=1e-3,
    schedule="warmup-cosine",
    warmup_steps=20,
    grad_clip=1.0,
    optimizer="adamw",
    weight_decay=0.01,
    betas=(0.9, 0.95),
    checkpoint_every=50,
)
"""The forecaster's training defaults: AdamW (0.9, 0.95), 20 warm-up steps then cosine to 10 %, clipped at norm 1."""


@dataclass(frozen=True)
class MixingSettings(Config):
    """Which clips the forecaster is trained on: real ones of the dataset and counterfactual ones of the pool."""

    real_ratio: float = 0.8
    """Share of the draws that are real clips, the rest counterfactual (the paper's 0.8)."""
    no_counterfactual: bool = False
    """Train on real clips only (the real ratio becomes 1)."""

    def __post_init__(self) -> None:
        if not 0.0 <= self.real_ratio <= 1.0:
            raise ConfigError(f"MixingSettings.real_ratio must be in [0, 1], got {self.real_ratio}")
        if self.no_counterfactual and self.real_ratio != 1.0:
            object.__setattr__(self, "real_ratio", 1.0)
