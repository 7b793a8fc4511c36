"""The scene tokenizer: a VQ-VAE over one occupancy frame (paper supp. A.1).

Every array indexes ``[x, y, z]`` of the anchor-frame grid (:class:`~adr1.occupancy.grid.GridSpec`).
A frame's class ids ``semantics[B, X, Y, Z]`` and ego body ``ego[B, X, Y, Z]`` become a
per-voxel feature (a learnt class embedding of E channels and the ego flag), height is folded
into channels (``[B, (E+1)*Z, X, Y]``, channel ``e*Z + z``), a 2D conv encoder halves X and Y
per stage, ``VectorQuantize`` snaps every latent cell to one of the codebook's codes, and the
decoder upsamples back to ``(C+1)*Z`` channels: class logits ``[B, C, X, Y, Z]`` and ego logits
``[B, X, Y, Z]``, with C = :data:`~adr1.occupancy.classes.NUM_CLASSES` = 18.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn
from vector_quantize_pytorch import VectorQuantize

from adr1.occupancy.classes import NUM_CLASSES
from adr1.world_model.presets import TokenizerConfig


class ResBlock(nn.Module):
    """``x + conv(act(norm(conv(act(norm(x))))))`` at constant width and resolution."""

    def __init__(self, width: int, groups: int) -> None:
        super().__init__()
        self.body = nn.Sequential(
            nn.GroupNorm(groups, width),
            nn.SiLU(),
            nn.Conv2d(width, width, 3, padding=1),
            nn.GroupNorm(groups, width),
            nn.SiLU(),
            nn.Conv2d(width, width, 3, padding=1),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.body(x)


def _encoder(in_channels: int, config: TokenizerConfig) -> nn.Sequential:
    """``[B, in, X, Y] -> [B, latent_dim, X / 2**S, Y / 2**S]`` for S = ``len(widths)`` stages."""
    widths, groups = config.widths, config.norm_groups
    layers: list[nn.Module] = [nn.Conv2d(in_channels, widths[0], 3, padding=1)]
    previous = widths[0]
    for width in widths:
        layers += [ResBlock(previous, groups), nn.Conv2d(previous, width, 3, stride=2, padding=1)]
        previous = width
    layers += [ResBlock(previous, groups), nn.GroupNorm(groups, previous), nn.SiLU(), nn.Conv2d(previous, config.latent_dim, 1)]
    return nn.Sequential(*layers)


def _decoder(out_channels: int, config: TokenizerConfig) -> nn.Sequential:
    """``[B, latent_dim, h, w] -> [B, out, h * 2**S, w * 2**S]``, the encoder's mirror (nearest upsampling + conv)."""
    widths, groups = config.widths[::-1], config.norm_groups
    layers: list[nn.Module] = [nn.Conv2d(config.latent_dim, widths[0], 3, padding=1), ResBlock(widths[0], groups)]
    previous = widths[0]
    for width in (*widths[1:], widths[-1]):
        layers += [nn.Upsample(scale_factor=2, mode="nearest"), nn.Conv2d(previous, width, 3, padding=1), ResBlock(width, groups)]
        previous = width
    layers += [nn.GroupNorm(groups, previous), nn.SiLU(), nn.Conv2d(previous, out_channels, 1)]
    return nn.Sequential(*layers)


class SceneTokenizer(nn.Module):
    """VQ-VAE tokenizer of one occupancy frame; ``config`` fixes grid, widths and codebook.

    A frame of X x Y x Z voxels becomes ``config.latent_shape`` = ``(X/4, Y/4)`` tokens at the
    presets' two stages; each token is one of ``config.codebook_size`` codes of
    ``config.latent_dim`` channels. With ``distributed`` (one replica per rank of a started
    ``torch.distributed`` group) the codebook's EMA statistics and k-means initialisation are summed
    over the ranks, so every replica keeps the codebook of the whole batch.
    """

    def __init__(self, config: TokenizerConfig, distributed: bool = False) -> None:
        super().__init__()
        self.config = config
        self.num_classes = NUM_CLASSES
        z = config.grid.shape[2]
        self.class_embedding = nn.Embedding(NUM_CLASSES, config.class_embed_dim)
        self.encoder = _encoder((config.class_embed_dim + 1) * z, config)
        # Every VectorQuantize default this model depends on is spelt out, so a library
        # upgrade that changes a default cannot silently change the model.
        self.quantizer = VectorQuantize(
            dim=config.latent_dim,
            codebook_size=config.codebook_size,
            codebook_dim=None,
            heads=1,
            separate_codebook_per_head=False,
            decay=config.vq_decay,
            eps=1e-5,
            freeze_codebook=False,
            kmeans_init=config.vq_kmeans_init,
            kmeans_iters=config.vq_kmeans_iters,
            sync_kmeans=True,
            use_cosine_sim=config.vq_cosine_sim,
            layernorm_after_project_in=False,
            dead_code_threshold_ratio=config.vq_dead_code_ratio,
            threshold_ema_dead_code=None,
            reset_cluster_size=None,
            channel_last=False,
            accept_image_fmap=True,
            accept_3d_fmap=False,
            commitment_weight=config.commitment_weight,
            commitment_use_cross_entropy_loss=False,
            orthogonal_reg_weight=0.0,
            codebook_diversity_loss_weight=0.0,
            stochastic_sample_codes=False,
            sample_codebook_temp=1.0,
            straight_through=False,
            rotation_trick=True,
            directional_reparam=False,
            sync_codebook=distributed,
            ema_update=True,
            learnable_codebook=False,
            manual_ema_update=False,
            affine_param=False,
            sync_update_v=0.0,
            return_zeros_for_masked_padding=True,
            route_gradients_to_input=True,
        )
        self.decoder = _decoder((NUM_CLASSES + 1) * z, config)

    def init_output_bias(self, class_frequency: torch.Tensor, ego_frequency: torch.Tensor) -> None:
        """Start the decoder at the data's prior, as Lin et al. (2017, §4.1) start focal-loss detectors.

        ``class_frequency`` float[C, Z]: the share of each class among the voxels at each height
        (columns sum to 1); ``ego_frequency`` float[Z]: the share of ego voxels at each height.
        The final convolution's bias becomes ``log p(c | z)`` for the class logits and
        ``logit p(ego | z)`` for the ego logits, so the untrained decoder already predicts the
        prior (mostly free) instead of a uniform guess, and the first steps learn structure
        rather than class frequencies. Shares are clamped to [1e-6, 1 - 1e-6].
        """
        z = self.config.grid.shape[2]
        if tuple(class_frequency.shape) != (NUM_CLASSES, z) or tuple(ego_frequency.shape) != (z,):
            raise ValueError(
                f"init_output_bias: expected class_frequency [{NUM_CLASSES}, {z}] and ego_frequency [{z}], "
                f"got {list(class_frequency.shape)} and {list(ego_frequency.shape)}"
            )
        head = self.decoder[-1]
        assert isinstance(head, nn.Conv2d) and head.bias is not None  # _decoder ends in a biased 1x1 convolution
        with torch.no_grad():
            bias = torch.cat([class_frequency.clamp(1e-6, 1.0).log().reshape(-1), torch.logit(ego_frequency.clamp(1e-6, 1.0 - 1e-6))])
            head.bias.copy_(bias.to(head.bias.dtype))

    def _check_frame(self, name: str, tensor: torch.Tensor) -> None:
        expected = self.config.grid.shape
        if tensor.ndim != 4 or tuple(tensor.shape[1:]) != expected:
            raise ValueError(
                f"SceneTokenizer: {name} must be [B, X, Y, Z] = [B, {', '.join(map(str, expected))}], got {list(tensor.shape)}"
            )

    def encode(self, semantics: torch.Tensor, ego: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Quantise frames into tokens.

        ``semantics`` int[B, X, Y, Z] class ids 0..17, ``ego`` bool/float[B, X, Y, Z] ego body.
        Returns ``(latents float[B, D, h, w], indices int64[B, h, w], vq_loss float[])``: the
        quantised latents (straight-through gradients to the encoder), each cell's code index, and
        the commitment loss (the codebook itself follows an EMA, not the gradient). In training
        mode the call updates the codebook.
        """
        self._check_frame("semantics", semantics)
        self._check_frame("ego", ego)
        b, x, y, _ = semantics.shape
        voxels = torch.cat([self.class_embedding(semantics.long()), ego.to(self.class_embedding.weight.dtype).unsqueeze(-1)], dim=-1)
        bev = voxels.permute(0, 4, 3, 1, 2).reshape(b, -1, x, y)
        quantised, indices, vq_loss = self.quantizer(self.encoder(bev))
        return quantised, indices, vq_loss

    @torch.no_grad()
    def codes(self, semantics: np.ndarray, ego: np.ndarray, batch_frames: int = 32) -> torch.Tensor:
        """Code indices int64[N, h, w] of frames uint8/bool[N, X, Y, Z], ``batch_frames`` at a time, on the tokenizer's device.

        Call it in eval mode: in training mode it moves the codebook.
        """
        device = next(self.parameters()).device
        sem, body = (torch.from_numpy(np.array(a, copy=True)).to(device) for a in (semantics, ego))
        return torch.cat([self.encode(s, e)[1] for s, e in zip(sem.split(batch_frames), body.split(batch_frames))])

    def decode(self, latents: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Decode latents float[B, D, h, w] into ``(class_logits float[B, C, X, Y, Z], ego_logits float[B, X, Y, Z])``."""
        x, y, z = self.config.grid.shape
        hidden = self.decoder[:-1](latents).flatten(2)
        head = self.decoder[-1]
        assert isinstance(head, nn.Conv2d) and head.bias is not None  # _decoder ends in a biased 1x1 convolution
        # The 1x1 head as two matrix products, its class rows and its ego rows: each output is then
        # contiguous (no slicing copy either way), and on CPUs this runs several times faster than
        # the convolution (which takes torch's slow path there).
        b, rows = hidden.shape[0], NUM_CLASSES * z
        weight, bias = head.weight.flatten(1).expand(b, -1, -1), head.bias[None, :, None]
        class_out = torch.baddbmm(bias[:, :rows], weight[:, :rows], hidden)
        ego_out = torch.baddbmm(bias[:, rows:], weight[:, rows:], hidden)
        return class_out.view(b, NUM_CLASSES, z, x, y).permute(0, 1, 3, 4, 2), ego_out.view(b, z, x, y).permute(0, 2, 3, 1)

    def lookup(self, indices: torch.Tensor) -> torch.Tensor:
        """The codes int64[B, h, w] as latents float[B, D, h, w] (what :meth:`decode` reads)."""
        return self.quantizer.get_output_from_indices(indices)

    def forward(self, semantics: torch.Tensor, ego: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """Encode and decode: ``(class_logits [B, C, X, Y, Z], ego_logits [B, X, Y, Z], indices [B, h, w], vq_loss [])``."""
        latents, indices, vq_loss = self.encode(semantics, ego)
        class_logits, ego_logits = self.decode(latents)
        return class_logits, ego_logits, indices, vq_loss


def voxel_memory_order(voxels: torch.Tensor) -> list[int]:
    """The voxel axes (2, 3, 4 of ``[B, C, X, Y, Z]``) of ``voxels`` from the slowest to the fastest in memory.

    :meth:`SceneTokenizer.decode` returns a permuted view (``[2, 3, 4]`` is ``[X, Y, Z]`` but
    memory holds ``[Z, X, Y]``): an op over C runs several times faster along this order.
    """
    return sorted(range(2, voxels.ndim), key=voxels.stride, reverse=True)


def class_ids(class_logits: torch.Tensor) -> torch.Tensor:
    """``class_logits.argmax(1)``: the most likely class int64[B, X, Y, Z] of logits float[B, C, X, Y, Z].

    Taken by ``max`` over the logits in their memory order (:func:`voxel_memory_order`), about
    3.5x faster than ``argmax`` on the decoder's permuted view; ties go to the lowest class, as
    with ``argmax``.
    """
    order = voxel_memory_order(class_logits)
    indices = class_logits.permute(0, 1, *order).max(1).indices
    return indices.permute(0, *(1 + order.index(d) for d in range(2, class_logits.ndim)))


def parameter_count(module: nn.Module) -> int:
    """Trainable parameters of ``module`` (the EMA codebook is a buffer, not counted)."""
    return sum(p.numel() for p in module.parameters() if p.requires_grad)
