"""Configurations of the scene tokenizer (DESIGN.md §4 "World model", §8 "The CPU budget").

Two presets:

- ``tiny``: the :data:`~adr1.occupancy.grid.TINY` grid (100x100x8 at 0.8 m) on a 2-core CPU.
  Class embedding 8, encoder widths 32 → 64, two stride-2 stages (4x: a 25x25 latent),
  codebook 512 x 128 as in the paper (supplementary A.1).
- ``paper``: the :data:`~adr1.occupancy.grid.OCC3D` grid (200x200x16 at 0.4 m), I²-World-like
  widths 128 → 256, the same 4x downsampling (a 50x50 latent) and codebook 512 x 128.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace
from typing import Any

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
    ``class + lovasz_weight * lovasz + ego_weight * ego_bce + vq_weight * vq``.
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
        for field in ("commitment_weight", "focal_gamma", "lovasz_weight", "ego_weight", "vq_weight"):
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
    def from_dict(cls, d: dict[str, Any], where: str = "tokenizer config") -> "TokenizerConfig":
        """Build from :meth:`to_dict` output; raises ``ValueError`` naming ``where`` and the bad field."""
        if not isinstance(d, dict):
            raise ValueError(f"{where}: expected a JSON object, got {type(d).__name__}")
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"{where}: unknown fields {unknown}")
        for key in ("name", "grid"):
            if key not in d:
                raise ValueError(f"{where}: missing field {key!r}")
        try:
            grid = GridSpec.from_dict(d["grid"])
        except (TypeError, ValueError) as err:
            raise ValueError(f"{where}: field 'grid': {err}") from None
        try:
            return cls(**{**d, "grid": grid})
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
