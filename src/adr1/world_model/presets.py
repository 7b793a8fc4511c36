"""Configurations of the scene tokenizer and the forecaster (DESIGN.md §4 "World model", §8 "The CPU budget").

Two presets of each:

- ``tiny``: the :data:`~adr1.occupancy.grid.TINY` grid (100x100x8 at 0.8 m) on a 2-core CPU.
  Class embedding 8, encoder widths 32 → 64, two stride-2 stages (4x: a 25x25 latent),
  codebook 512 x 128 as in the paper (supplementary A.1).
- ``paper``: the :data:`~adr1.occupancy.grid.OCC3D` grid (200x200x16 at 0.4 m), I²-World-like
  widths 128 → 256, the same 4x downsampling (a 50x50 latent) and codebook 512 x 128.

The forecaster presets (:class:`ForecasterConfig`) merge 2x2 latent cells into one transformer
token (``tiny``: 13x13 tokens per frame, ``paper``: 25x25) and factorise attention into space
(within a frame) and time (across frames at one token position), which is what makes the
``tiny`` preset trainable on two CPU cores (§8). ``paper`` has the paper's 24 layers (12 encoder
+ 12 decoder), 16 heads and d = 1024.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace
from typing import Any, TypeVar

from adr1.occupancy.grid import OCC3D, TINY, GridSpec

CLASS_LOSSES: tuple[str, ...] = ("focal", "cross_entropy")
"""Per-voxel class losses :func:`adr1.world_model.losses.tokenizer_loss` knows."""


@dataclass(frozen=True)
class TokenizerConfig:
    """Architecture and loss settings of a :class:`~adr1.world_model.tokenizer.SceneTokenizer`.

    Architecture: ``class_embed_dim`` channels per voxel for its class (plus one for ego),
    folded over the grid's Z into BEV channels; ``widths[i]`` channels after encoder stage ``i``
    (each stage halves X and Y, so the latent is ``(X, Y) / 2**len(widths)``); ``latent_dim``
    channels per latent cell = the codebook dimension; ``norm_groups`` groups of every GroupNorm.

    Vector quantisation (``vector_quantize_pytorch.VectorQuantize``): ``codebook_size`` codes,
    EMA codebook with ``vq_decay``, ``commitment_weight`` on the commitment loss, k-means
    initialisation from the first batch when ``vq_kmeans_init`` (``vq_kmeans_iters`` rounds),
    codes whose EMA cluster size falls below ``vq_dead_code_ratio`` x the mean are re-seeded
    from the batch, Euclidean distance unless ``vq_cosine_sim``.

    Loss (:func:`~adr1.world_model.losses.tokenizer_loss`): ``class_loss`` is ``"focal"``
    (with ``focal_gamma``) or ``"cross_entropy"``; ``class_weights`` (one per class, or
    ``None`` for uniform) weights either; the total is
    ``class + lovasz_weight * lovasz + ego_weight * ego_bce + vq_weight * vq``, the ego BCE weighing
    ego voxels ``ego_pos_weight`` times (the ego is about 40 of a ``tiny`` frame's 80,000 voxels;
    at 20 the decoder still drew no ego after 150 steps).
    """

    name: str
    grid: GridSpec
    class_embed_dim: int = 8
    widths: tuple[int, ...] = (32, 64)
    latent_dim: int = 128
    norm_groups: int = 8
    codebook_size: int = 512
    vq_decay: float = 0.99
    commitment_weight: float = 0.25
    vq_kmeans_init: bool = True
    vq_kmeans_iters: int = 10
    vq_dead_code_ratio: float = 0.05
    vq_cosine_sim: bool = False
    class_loss: str = "focal"
    focal_gamma: float = 2.0
    class_weights: tuple[float, ...] | None = None
    lovasz_weight: float = 1.0
    ego_weight: float = 1.0
    ego_pos_weight: float = 100.0
    vq_weight: float = 1.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "widths", tuple(int(w) for w in self.widths))
        if self.class_weights is not None:
            object.__setattr__(self, "class_weights", tuple(float(w) for w in self.class_weights))
        if not self.widths or any(w <= 0 or w % self.norm_groups for w in self.widths):
            raise ValueError(f"TokenizerConfig.widths must be positive multiples of norm_groups={self.norm_groups}, got {self.widths}")
        for field in ("class_embed_dim", "latent_dim", "codebook_size", "vq_kmeans_iters", "norm_groups"):
            if int(getattr(self, field)) <= 0:
                raise ValueError(f"TokenizerConfig.{field} must be positive, got {getattr(self, field)}")
        factor = self.downsample
        if any(s % factor for s in self.grid.bev_shape):
            raise ValueError(f"TokenizerConfig.grid: X, Y = {self.grid.bev_shape} must be divisible by the downsampling {factor}")
        if not 0.0 < self.vq_decay < 1.0:
            raise ValueError(f"TokenizerConfig.vq_decay must be in (0, 1), got {self.vq_decay}")
        if not 0.0 <= self.vq_dead_code_ratio < 1.0:
            raise ValueError(f"TokenizerConfig.vq_dead_code_ratio must be in [0, 1), got {self.vq_dead_code_ratio}")
        if self.class_loss not in CLASS_LOSSES:
            raise ValueError(f"TokenizerConfig.class_loss must be one of {CLASS_LOSSES}, got {self.class_loss!r}")
        for field in ("commitment_weight", "focal_gamma", "lovasz_weight", "ego_weight", "ego_pos_weight", "vq_weight"):
            if not float(getattr(self, field)) >= 0.0:
                raise ValueError(f"TokenizerConfig.{field} must be non-negative, got {getattr(self, field)}")

    @property
    def downsample(self) -> int:
        """How many grid cells along X (and Y) one latent cell covers."""
        return 2 ** len(self.widths)

    @property
    def latent_shape(self) -> tuple[int, int]:
        """``(h, w)``: the latent (token) grid of one frame."""
        x, y = self.grid.bev_shape
        return x // self.downsample, y // self.downsample

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form; :meth:`from_dict` inverts it."""
        d = asdict(self)
        d["grid"] = self.grid.to_dict()
        d["widths"] = list(self.widths)
        d["class_weights"] = None if self.class_weights is None else list(self.class_weights)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any], where: str = "tokenizer config") -> TokenizerConfig:
        """Build from :meth:`to_dict` output; raises ``ValueError`` naming ``where`` and the bad field."""
        _check_fields(cls, d, where, required=("name", "grid"))
        try:
            grid = GridSpec.from_dict(d["grid"])
        except (TypeError, ValueError) as err:
            raise ValueError(f"{where}: field 'grid': {err}") from None
        return _build(cls, {**d, "grid": grid}, where)


_Config = TypeVar("_Config")


def _check_fields(cls: type, d: Any, where: str, required: tuple[str, ...]) -> None:
    """Raise ``ValueError`` naming ``where`` unless ``d`` is a JSON object of ``cls``'s fields holding ``required``."""
    if not isinstance(d, dict):
        raise ValueError(f"{where}: expected a JSON object, got {type(d).__name__}")
    unknown = sorted(set(d) - {f.name for f in fields(cls)})
    if unknown:
        raise ValueError(f"{where}: unknown fields {unknown}")
    for key in required:
        if key not in d:
            raise ValueError(f"{where}: missing field {key!r}")


def _build(cls: type[_Config], d: dict[str, Any], where: str) -> _Config:
    try:
        return cls(**d)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{where}: {err}") from None


TOKENIZER_PRESETS: dict[str, TokenizerConfig] = {
    "tiny": TokenizerConfig(name="tiny", grid=TINY, class_embed_dim=8, widths=(32, 64)),
    "paper": TokenizerConfig(name="paper", grid=OCC3D, class_embed_dim=16, widths=(128, 256), norm_groups=32),
}


def tokenizer_preset(name: str, **overrides: Any) -> TokenizerConfig:
    """The preset ``name`` (``tiny`` or ``paper``), with any field replaced by ``overrides``."""
    try:
        config = TOKENIZER_PRESETS[name]
    except KeyError:
        raise ValueError(f"unknown tokenizer preset {name!r}; choose one of {sorted(TOKENIZER_PRESETS)}") from None
    return replace(config, **overrides) if overrides else config


@dataclass(frozen=True)
class ForecasterConfig:
    """Architecture of the trajectory-conditioned forecaster and the switches of the IWM.

    Tokens: ``patch`` x ``patch`` latent cells of the tokenizer become one transformer token of
    width ``d_model``; ``heads`` attention heads; ``encoder_layers`` blocks read the H history
    frames (with the F commanded poses as extra tokens), ``decoder_layers`` blocks produce the F
    future frames; ``mlp_ratio`` widens each block's MLP. Poses enter divided by ``pose_scale``
    metres. ``tag`` switches Trajectory-Aware Gating on (``tag_channels`` in its CNN);
    ``fidelity_weight`` is λ of the ego-trajectory fidelity loss (0 switches it off), reached by a
    linear ramp from 0 over the first ``fidelity_ramp`` share of training (the untrained
    forecaster's expected codes decode to no ego at all, and its first fidelity terms of about
    1,000 m² would otherwise swamp the token loss), and ``fidelity_frames`` how many of each
    sample's F future frames are decoded for it per step (0 = all F; the tokenizer decoder is
    the costly part on a CPU). λ = 0.001 because the fidelity gradient is 10 to 8,000 times the
    token loss's per unit λ (measured at ``tiny``): at 0.02 it set the direction of every clipped
    step and the token accuracy fell from 0.63 to 0.34 after 300 steps. Scheduled sampling feeds a
    future frame the model's own prediction of the previous one with a probability that grows
    linearly from 0 to ``scheduled_sampling_max`` over the first ``scheduled_sampling_ramp``
    share of training.
    """

    name: str
    history: int = 4
    future: int = 6
    patch: int = 2
    d_model: int = 128
    heads: int = 4
    encoder_layers: int = 2
    decoder_layers: int = 2
    mlp_ratio: int = 4
    pose_scale: float = 20.0
    tag: bool = True
    tag_channels: int = 16
    fidelity_weight: float = 0.001
    fidelity_frames: int = 1
    fidelity_ramp: float = 0.5
    scheduled_sampling_max: float = 0.5
    scheduled_sampling_ramp: float = 0.5

    def __post_init__(self) -> None:
        for field in ("history", "future", "patch", "d_model", "heads", "encoder_layers", "decoder_layers", "mlp_ratio",
                      "tag_channels"):
            if int(getattr(self, field)) <= 0:
                raise ValueError(f"ForecasterConfig.{field} must be positive, got {getattr(self, field)}")
        if self.d_model % self.heads:
            raise ValueError(f"ForecasterConfig.d_model={self.d_model} must be divisible by heads={self.heads}")
        if not (math.isfinite(self.pose_scale) and self.pose_scale > 0):
            raise ValueError(f"ForecasterConfig.pose_scale must be a positive number of metres, got {self.pose_scale}")
        if not (math.isfinite(self.fidelity_weight) and self.fidelity_weight >= 0):
            raise ValueError(f"ForecasterConfig.fidelity_weight must be >= 0, got {self.fidelity_weight}")
        if not 0 <= self.fidelity_frames <= self.future:
            raise ValueError(f"ForecasterConfig.fidelity_frames must be in 0..future={self.future}, got {self.fidelity_frames}")
        if not 0.0 < self.fidelity_ramp <= 1.0:
            raise ValueError(f"ForecasterConfig.fidelity_ramp must be in (0, 1], got {self.fidelity_ramp}")
        if not 0.0 <= self.scheduled_sampling_max <= 1.0 or not 0.0 < self.scheduled_sampling_ramp <= 1.0:
            raise ValueError("ForecasterConfig: scheduled_sampling_max must be in [0, 1] and scheduled_sampling_ramp in (0, 1], "
                             f"got {self.scheduled_sampling_max}, {self.scheduled_sampling_ramp}")

    @property
    def fidelity(self) -> bool:
        """Whether the fidelity loss is on."""
        return self.fidelity_weight > 0

    def token_shape(self, latent_shape: tuple[int, int]) -> tuple[int, int]:
        """Token grid ``(h', w')`` of one frame for a tokenizer latent of ``latent_shape`` (ceil division by ``patch``)."""
        return tuple(-(-s // self.patch) for s in latent_shape)  # type: ignore[return-value]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form; :meth:`from_dict` inverts it."""
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any], where: str = "forecaster config") -> ForecasterConfig:
        """Build from :meth:`to_dict` output; raises ``ValueError`` naming ``where`` and the bad field."""
        _check_fields(cls, d, where, required=("name",))
        return _build(cls, d, where)


FORECASTER_PRESETS: dict[str, ForecasterConfig] = {
    "tiny": ForecasterConfig(name="tiny"),
    "paper": ForecasterConfig(name="paper", d_model=1024, heads=16, encoder_layers=12, decoder_layers=12,
                              tag_channels=64, fidelity_frames=0),
}


def forecaster_preset(name: str, **overrides: Any) -> ForecasterConfig:
    """The forecaster preset ``name`` (``tiny`` or ``paper``), with any field replaced by ``overrides``."""
    try:
        config = FORECASTER_PRESETS[name]
    except KeyError:
        raise ValueError(f"unknown forecaster preset {name!r}; choose one of {sorted(FORECASTER_PRESETS)}") from None
    return replace(config, **overrides) if overrides else config
