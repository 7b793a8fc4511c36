"""Typed configurations of the diffusion planners and their named presets.

:class:`DiffusionConfig` holds what both planners share: the grid the BEV encoder reads,
the encoder and transformer sizes, the DDIM schedule and sampler, the trajectory
normalisation and the imitation loss's noise draws (the training settings are a
:class:`~adr1.train.settings.TrainSettings`, defaults in :data:`adr1.planning.registry.PRETRAINING`).
Each planner's module subclasses it with its own fields and a ``PRESETS`` table (``tiny`` for this 2-core CPU, ``paper`` for a GPU);
``adr1 pretrain-policy`` takes the preset's sizes and replaces ``grid`` with the dataset's.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any, ClassVar

from adr1.config import Config, ConfigError, choices, require_at_most
from adr1.errors import did_you_mean
from adr1.occupancy.grid import TINY, GridSpec
from adr1.planning.diffusion.scheduler import BETA_SCHEDULES

MAX_TIMESTEPS = 100_000
"""Most diffusion timesteps (and DDIM steps) a config may ask for: its schedule is built on load (the presets use 1000)."""
MAX_NOISE_SAMPLES = 1024
"""Most noise draws per observation: the imitation loss allocates a batch that many times larger."""


@dataclass(frozen=True)
class DiffusionConfig(Config):
    """Settings both diffusion planners share.

    Encoder (:mod:`~adr1.planning.diffusion.encoder`): a class-and-height histogram per
    ``patch_size`` x ``patch_size`` columns, a 1x1 patch embedding to ``encoder_widths[0]``
    channels and a stride-2 conv stage per further width (the token grid is the patch grid
    halved that many times, rounding up). Normalisation: each pose coordinate's train-split
    range, widened by ``range_margin`` on both sides, maps to [-1, 1].
    """

    grid: GridSpec = TINY
    """The voxel grid the BEV encoder reads."""
    patch_size: int = 4
    """Columns per patch side of the class-and-height histogram."""
    encoder_widths: tuple[int, ...] = (32, 64)
    """Channels of the patch embedding, then of each stride-2 conv stage (multiples of 8)."""
    d_model: int = 64
    """Channels per token and in the trajectory transformer."""
    heads: int = 4
    """Attention heads of the trajectory transformer."""
    layers: int = 2
    """Blocks of the trajectory transformer."""
    diffusion_timesteps: int = 100
    """T: noise levels of the diffusion schedule (not optimiser steps)."""
    beta_schedule: str = field(default="cosine", metadata=choices(BETA_SCHEDULES))
    """The β schedule over the diffusion timesteps."""
    inference_steps: int = 10
    """DDIM steps of sampling."""
    eta: float = 1.0
    """DDIM η of stochastic sampling."""
    min_std: float = 0.04
    """Floor of each stochastic step's std (normalised units)."""
    clip_sample: float | None = 1.0
    """x̂_0 is clipped to ± this (none: no clip)."""
    range_margin: float = 0.1
    """Share of each pose coordinate's train-split range added on both sides before it maps to [-1, 1]."""
    noise_samples: int = 4
    """Independent noise draws per observation."""

    PRESETS: ClassVar[dict[str, dict[str, Any]]] = {}
    """Preset name -> field overrides (subclasses fill it)."""
    RENAMED_KEYS: ClassVar[dict[str, str]] = {"train_steps": "diffusion_timesteps"}
    """Checkpoints written before the rename store the diffusion timesteps as ``train_steps``."""
    LEGACY_KEYS: ClassVar[frozenset[str]] = frozenset({"lr", "weight_decay", "warmup_steps", "grad_clip", "batch_size", "save_every"})
    """Training settings that checkpoints written before :class:`~adr1.train.settings.TrainSettings` kept here."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "encoder_widths", tuple(int(w) for w in self.encoder_widths))
        for name in ("patch_size", "d_model", "heads", "layers", "inference_steps", "noise_samples"):
            if int(getattr(self, name)) < 1:
                raise ConfigError(f"{type(self).__name__}.{name} must be at least 1, got {getattr(self, name)}")
        require_at_most(self, MAX_TIMESTEPS, "diffusion_timesteps", "inference_steps")
        require_at_most(self, MAX_NOISE_SAMPLES, "noise_samples")
        if not self.encoder_widths or any(w < 8 or w % 8 for w in self.encoder_widths):
            raise ConfigError(
                f"{type(self).__name__}.encoder_widths must be multiples of 8 (GroupNorm of 8 groups), got {self.encoder_widths}"
            )
        if any(s % self.patch_size for s in self.grid.bev_shape):
            raise ConfigError(f"{type(self).__name__}.patch_size={self.patch_size} must divide the grid's X, Y = {self.grid.bev_shape}")
        if self.d_model % self.heads:
            raise ConfigError(f"{type(self).__name__}.d_model={self.d_model} must be divisible by heads={self.heads}")
        if self.beta_schedule not in BETA_SCHEDULES:
            raise ConfigError(f"{type(self).__name__}.beta_schedule must be one of {BETA_SCHEDULES}, got {self.beta_schedule!r}")
        if not self.min_std > 0.0:
            raise ConfigError(f"{type(self).__name__}.min_std must be positive, got {self.min_std}")
        for name in ("eta", "range_margin"):
            if not float(getattr(self, name)) >= 0.0:
                raise ConfigError(f"{type(self).__name__}.{name} must be non-negative, got {getattr(self, name)}")

    @classmethod
    def preset(cls, name: str, grid: GridSpec | None = None) -> DiffusionConfig:
        """The named preset, on ``grid`` if given (else the preset's own)."""
        if name not in cls.PRESETS:
            raise ConfigError(
                f"unknown {cls.__name__} preset {name!r}{did_you_mean(name, cls.PRESETS)}; choose one of {sorted(cls.PRESETS)}"
            )
        config = cls(**cls.PRESETS[name])
        return config if grid is None else replace(config, grid=grid)
