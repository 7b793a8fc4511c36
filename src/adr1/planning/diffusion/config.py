"""Typed configurations of the diffusion planners and their named presets.

:class:`DiffusionConfig` holds what both planners share: the grid the BEV encoder reads,
the encoder and transformer sizes, the DDIM schedule and sampler, the trajectory
normalisation and the imitation-training settings. Each planner's module subclasses it with
its own fields and a ``PRESETS`` table (``tiny`` for this 2-core CPU, ``paper`` for a GPU);
``adr1 pretrain-policy`` takes the preset's sizes and replaces ``grid`` with the dataset's.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace
from typing import Any, ClassVar

from adr1.occupancy.grid import TINY, GridSpec
from adr1.planning.checkpoint import CheckpointError
from adr1.planning.diffusion.scheduler import BETA_SCHEDULES


@dataclass(frozen=True)
class DiffusionConfig:
    """Settings both diffusion planners share.

    Encoder (:mod:`~adr1.planning.diffusion.encoder`): a class-and-height histogram per
    ``patch_size`` x ``patch_size`` columns, a 1x1 patch embedding to ``encoder_widths[0]``
    channels and a stride-2 conv stage per further width (the token grid is the patch grid
    halved that many times, rounding up); ``d_model`` channels per token and in the
    trajectory transformer of ``layers`` blocks with ``heads`` heads.
    Diffusion: a ``beta_schedule`` of ``train_steps`` steps; sampling takes
    ``inference_steps`` DDIM steps with ``eta`` when stochastic, each step's std floored at
    ``min_std`` (normalised units); ``x̂_0`` clipped to ±``clip_sample`` (``None``: no clip).
    Normalisation: each pose coordinate's train-split range, widened by ``range_margin``
    on both sides, maps to [-1, 1].
    Training: AdamW (``lr``, ``weight_decay``), linear warm-up over ``warmup_steps``,
    gradients clipped to norm ``grad_clip``, ``batch_size`` observations per step, each with
    ``noise_samples`` independent noise draws, a checkpoint every ``save_every`` steps.
    """

    grid: GridSpec = TINY
    patch_size: int = 4
    encoder_widths: tuple[int, ...] = (32, 64)
    d_model: int = 64
    heads: int = 4
    layers: int = 2
    train_steps: int = 100
    beta_schedule: str = "cosine"
    inference_steps: int = 10
    eta: float = 1.0
    min_std: float = 0.04
    clip_sample: float | None = 1.0
    range_margin: float = 0.1
    lr: float = 1e-3
    weight_decay: float = 1e-4
    warmup_steps: int = 50
    grad_clip: float = 1.0
    batch_size: int = 32
    noise_samples: int = 4
    save_every: int = 200

    PRESETS: ClassVar[dict[str, dict[str, Any]]] = {}
    """Preset name -> field overrides (subclasses fill it)."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "encoder_widths", tuple(int(w) for w in self.encoder_widths))
        for name in ("patch_size", "d_model", "heads", "layers", "inference_steps", "batch_size", "noise_samples",
                     "save_every"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{type(self).__name__}.{name} must be at least 1, got {getattr(self, name)}")
        if not self.encoder_widths or any(w < 8 or w % 8 for w in self.encoder_widths):
            raise ValueError(f"{type(self).__name__}.encoder_widths must be multiples of 8 (GroupNorm of 8 groups), "
                             f"got {self.encoder_widths}")
        if any(s % self.patch_size for s in self.grid.bev_shape):
            raise ValueError(f"{type(self).__name__}.patch_size={self.patch_size} must divide the grid's X, Y = {self.grid.bev_shape}")
        if self.d_model % self.heads:
            raise ValueError(f"{type(self).__name__}.d_model={self.d_model} must be divisible by heads={self.heads}")
        if self.beta_schedule not in BETA_SCHEDULES:
            raise ValueError(f"{type(self).__name__}.beta_schedule must be one of {BETA_SCHEDULES}, got {self.beta_schedule!r}")
        for name in ("lr", "min_std"):
            if not float(getattr(self, name)) > 0.0:
                raise ValueError(f"{type(self).__name__}.{name} must be positive, got {getattr(self, name)}")
        for name in ("eta", "range_margin", "weight_decay", "warmup_steps", "grad_clip"):
            if not float(getattr(self, name)) >= 0.0:
                raise ValueError(f"{type(self).__name__}.{name} must be non-negative, got {getattr(self, name)}")

    @classmethod
    def preset(cls, name: str, grid: GridSpec | None = None) -> DiffusionConfig:
        """The named preset, on ``grid`` if given (else the preset's own)."""
        if name not in cls.PRESETS:
            raise ValueError(f"unknown {cls.__name__} preset {name!r}; choose one of {sorted(cls.PRESETS)}")
        config = cls(**cls.PRESETS[name])
        return config if grid is None else replace(config, grid=grid)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form; :meth:`from_dict` inverts it."""
        d = asdict(self)
        d["grid"] = self.grid.to_dict()
        d["encoder_widths"] = list(self.encoder_widths)
        return d

    @classmethod
    def from_dict(cls, d: Any, where: str) -> DiffusionConfig:
        """Rebuild from :meth:`to_dict` output; missing, unknown or bad fields are a :class:`CheckpointError` naming ``where``."""
        names = {f.name for f in fields(cls)}
        if not isinstance(d, dict) or set(d) != names:
            got = sorted(d) if isinstance(d, dict) else d
            raise CheckpointError(f"{where}: key 'model' must hold exactly the fields {sorted(names)}, got {got!r}")
        try:
            return cls(**{**d, "grid": GridSpec.from_dict(d["grid"])})
        except (TypeError, ValueError) as err:
            raise CheckpointError(f"{where}: key 'model': {err}") from None
