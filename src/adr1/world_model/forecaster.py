"""The trajectory-conditioned forecaster: an encoder–decoder transformer over scene tokens.

Inputs are tokenizer latents (codebook vectors) ``float[B, T, D, h, w]`` on the latent grid of
the model's frame (``ForecasterConfig.frame``: each frame ego-centred at its own pose, or all in
the anchor frame) and commanded rear-axle poses ``float[B, F, 3]`` ``(x, y, yaw)`` (m, rad, anchor
frame) at future frames 1..F. ``patch`` x ``patch`` latent cells merge into one token, so a frame is
``S = h' * w'`` tokens (``ForecasterConfig.token_shape``).

* The **encoder** reads the H history frames plus F trajectory tokens (one pose embedding per
  future step, appended to every frame's tokens). Attention is factorised: within a frame over
  its S + F tokens, then over time at each token position.
* **TAG** multiplies the encoded history features by the trajectory gate (``tag.py``).
* The **decoder** produces future frame k from the tokens of frame k - 1 (the last history
  frame for k = 1): spatial self-attention within the frame, causal temporal self-attention
  over the future frames, cross-attention to the encoded history at the same token position.
  Each decoder token also gets an embedding of a pose as seen from that token (its offset to
  the pose, in the pose's axes), so the command is spatial: in the anchor frame the commanded
  pose of step k; ego-centred, where frame k's grid is centred on the commanded pose k, the
  commanded pose of step k - 1 in frame k's coordinates (the step's motion).
* **Prior** (``ForecasterConfig.prior`` other than ``"none"``): the codes of frame k's
  motion-compensated last frame (:mod:`~adr1.world_model.priors`) enter the decoder tokens of
  frame k through their own patch projection, and the learned ``copy_logit`` is added to each
  cell's prior code, so that keeping the prior is the starting point and training learns what
  changes.
* The head gives logits over the codebook for every latent cell of every future frame,
  ``float[B, F, h, w, K]``.

Teacher forcing runs all F frames in one pass (causal in time); inference calls
:meth:`Forecaster.decode` once per future frame, with a :class:`DecoderCache` so that each call
computes the new frame only (the earlier frames' temporal keys and values and the memory's
cross-attention keys and values are kept), or without one, re-running the decoder over every
frame so far (the same logits up to float rounding, about F/2 times the decoder's work).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from adr1.attention import Attention, KeyValueCache, feed_forward
from adr1.occupancy.grid import GridSpec
from adr1.world_model.presets import ForecasterConfig
from adr1.world_model.tag import TrajectoryAwareGate, trajectory_mask


class FactorisedBlock(nn.Module):
    """Pre-norm block over ``x [B, T, S, d]``: attention within each frame, then over time per position.

    ``causal`` makes the temporal attention causal; ``cross`` adds cross-attention from each
    position to the same position of ``memory [B, Tm, S', d]`` (its first S positions).
    """

    def __init__(self, d_model: int, heads: int, mlp_ratio: int, causal: bool, cross: bool) -> None:
        super().__init__()
        self.causal = causal
        self.spatial_norm, self.spatial = nn.LayerNorm(d_model), Attention(d_model, heads)
        self.temporal_norm, self.temporal = nn.LayerNorm(d_model), Attention(d_model, heads)
        self.cross_norm = nn.LayerNorm(d_model) if cross else None
        self.cross = Attention(d_model, heads) if cross else None
        self.mlp_norm = nn.LayerNorm(d_model)
        self.mlp = feed_forward(d_model, mlp_ratio)

    @staticmethod
    def _per_position(x: torch.Tensor) -> torch.Tensor:
        b, t, s, d = x.shape
        return x.transpose(1, 2).reshape(b * s, t, d)

    def forward(
        self, x: torch.Tensor, memory: torch.Tensor | None = None, cache: tuple[KeyValueCache, KeyValueCache] | None = None
    ) -> torch.Tensor:
        """``x`` after the block; with ``cache`` (temporal, cross) ``x`` holds the newest frames (:class:`DecoderCache`)."""
        b, t, s, d = x.shape
        temporal_cache, cross_cache = (None, None) if cache is None else cache
        x = x + self.spatial(self.spatial_norm(x).reshape(b * t, s, d)).view(b, t, s, d)
        temporal = self.temporal(self._per_position(self.temporal_norm(x)), causal=self.causal, cache=temporal_cache)
        x = x + temporal.view(b, s, t, d).transpose(1, 2)
        if self.cross is not None and self.cross_norm is not None:
            if memory is None:
                raise ValueError("a cross-attending block needs the encoder memory")
            context = self._per_position(memory[:, :, :s])
            x = x + self.cross(self._per_position(self.cross_norm(x)), context, cache=cross_cache).view(b, s, t, d).transpose(1, 2)
        return x + self.mlp(self.mlp_norm(x))


class DecoderCache:
    """What :meth:`Forecaster.decode` keeps between the calls of one rollout.

    Per decoder layer the temporal self-attention's keys and values of the frames decoded so far
    and the cross-attention's keys and values of the memory; ``frames`` counts the frames fed.
    A cache belongs to one memory and one batch of poses.
    """

    def __init__(self, layers: int) -> None:
        self.layers = [(KeyValueCache(), KeyValueCache()) for _ in range(layers)]
        self.frames = 0


def _pose_features(poses: torch.Tensor, scale: float) -> torch.Tensor:
    """``(x / scale, y / scale, cos yaw, sin yaw)`` float[..., 4] of poses float[..., 3]."""
    return torch.stack([poses[..., 0] / scale, poses[..., 1] / scale, torch.cos(poses[..., 2]), torch.sin(poses[..., 2])], dim=-1)


def _mlp(d_in: int, d_model: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(d_in, d_model), nn.GELU(), nn.Linear(d_model, d_model))


@dataclass(frozen=True)
class Prior:
    """The prior of future frames: ``latents`` float[B, F', D, h, w] and ``codes`` int64[B, F', h, w]."""

    latents: torch.Tensor
    codes: torch.Tensor

    def frames(self, steps: slice) -> Prior:
        """The prior of future frames ``steps`` (0-based)."""
        return Prior(self.latents[:, steps], self.codes[:, steps])


class Forecaster(nn.Module):
    """Future codebook logits ``[B, F', h, w, K]`` from history latents, decoder inputs and commanded poses.

    ``latent_dim`` (D), ``latent_shape`` (h, w) and ``codebook_size`` (K) are the tokenizer's;
    ``grid`` is the grid the latents cover (for the token positions in metres, relative to the
    frame's ego at t (anchor) or at its own pose (ego-centred)).
    """

    token_centres: torch.Tensor

    def __init__(
        self, config: ForecasterConfig, latent_dim: int, latent_shape: tuple[int, int], codebook_size: int, grid: GridSpec
    ) -> None:
        super().__init__()
        self.config, self.grid = config, grid
        self.latent_dim, self.latent_shape, self.codebook_size = latent_dim, (latent_shape[0], latent_shape[1]), codebook_size
        p, d = config.patch, config.d_model
        self.token_shape = config.token_shape(self.latent_shape)
        tokens = self.token_shape[0] * self.token_shape[1]
        self.patch_in = nn.Linear(p * p * latent_dim, d)
        self.prior_in = nn.Linear(p * p * latent_dim, d) if config.prior != "none" else None
        self.copy_logit = nn.Parameter(torch.tensor(float(config.copy_logit))) if config.prior != "none" else None
        self.spatial_position = nn.Parameter(0.02 * torch.randn(tokens, d))
        self.history_time = nn.Parameter(0.02 * torch.randn(config.history, d))
        self.future_time = nn.Parameter(0.02 * torch.randn(config.future, d))
        self.step_embedding = nn.Parameter(0.02 * torch.randn(config.future, d))
        self.trajectory_embedding = _mlp(4, d)
        self.relative_pose_embedding = _mlp(4, d)
        self.encoder = nn.ModuleList(
            FactorisedBlock(d, config.heads, config.mlp_ratio, causal=False, cross=False) for _ in range(config.encoder_layers)
        )
        self.decoder = nn.ModuleList(
            FactorisedBlock(d, config.heads, config.mlp_ratio, causal=True, cross=True) for _ in range(config.decoder_layers)
        )
        self.gate = TrajectoryAwareGate(config.tag_channels, p) if config.tag else None
        self.head_norm = nn.LayerNorm(d)
        self.head = nn.Linear(d, p * p * codebook_size)
        self.register_buffer("token_centres", self._token_centres(), persistent=False)

    def _token_centres(self) -> torch.Tensor:
        """float32[S, 2]: centre (m, in the frame's grid: relative to the ego at t, or at the frame's own pose) of each token's
        p x p block of latent cells (padding cells extend the grid)."""
        p, axes = self.config.patch, []
        for axis, (cells, tokens) in enumerate(zip(self.latent_shape, self.token_shape)):
            size = self.grid.shape[axis] * self.grid.voxel[axis] / cells
            axes.append(self.grid.range_min[axis] + (torch.arange(tokens, dtype=torch.float32) + 0.5) * p * size)
        cx, cy = torch.meshgrid(axes[0], axes[1], indexing="ij")
        return torch.stack([cx, cy], dim=-1).reshape(-1, 2)

    def _check(self, name: str, latents: torch.Tensor) -> None:
        want = (self.latent_dim, *self.latent_shape)
        if latents.ndim != 5 or tuple(latents.shape[2:]) != want:
            raise ValueError(f"Forecaster: {name} must be [B, T, {', '.join(map(str, want))}] latents, got {list(latents.shape)}")

    def _tokens(self, latents: torch.Tensor, projection: nn.Linear | None = None) -> torch.Tensor:
        """Latents ``[B, T, D, h, w]`` → tokens ``[B, T, S, d]`` (zero-padded to whole patches; ``projection`` default ``patch_in``)."""
        b, t, dim, h, w = latents.shape
        p = self.config.patch
        th, tw = self.token_shape
        x = F.pad(latents.reshape(b * t, dim, h, w), (0, tw * p - w, 0, th * p - h))
        x = x.view(b * t, dim, th, p, tw, p).permute(0, 2, 4, 3, 5, 1).reshape(b, t, th * tw, p * p * dim)
        return (self.patch_in if projection is None else projection)(x)

    def decoder_poses(self, poses: torch.Tensor) -> torch.Tensor:
        """``[B, F, 3]``: the pose each future frame's decoder tokens are embedded against, in that frame's grid coordinates.

        Anchor frame: the commanded poses themselves. Ego-centred: the commanded pose of the step
        before (the origin, the ego at t, for step 1) seen from the commanded pose of the step.
        """
        if self.config.frame == "anchor":
            return poses
        previous = torch.cat([torch.zeros_like(poses[:, :1]), poses[:, :-1]], dim=1)
        dx, dy = previous[..., 0] - poses[..., 0], previous[..., 1] - poses[..., 1]
        cos, sin = torch.cos(poses[..., 2]), torch.sin(poses[..., 2])
        return torch.stack([cos * dx + sin * dy, cos * dy - sin * dx, previous[..., 2] - poses[..., 2]], dim=-1)

    def _relative_pose(self, poses: torch.Tensor) -> torch.Tensor:
        """``[B, F', S, d]``: each token's offset to the pose of each step (:meth:`decoder_poses`), in that pose's axes, embedded."""
        x, y, yaw = (poses[..., i, None] for i in range(3))
        dx, dy = self.token_centres[:, 0] - x, self.token_centres[:, 1] - y
        cos, sin = torch.cos(yaw), torch.sin(yaw)
        s = self.config.pose_scale
        feats = torch.stack([(cos * dx + sin * dy) / s, (cos * dy - sin * dx) / s, cos.expand_as(dx), sin.expand_as(dx)], dim=-1)
        return self.relative_pose_embedding(feats)

    def encode(self, history: torch.Tensor, poses: torch.Tensor) -> torch.Tensor:
        """Encoded (and gated) history ``[B, H, S, d]`` from latents ``[B, H, D, h, w]`` and poses ``[B, F, 3]``."""
        self._check("history", history)
        c = self.config
        if history.shape[1] != c.history or poses.shape[1:] != (c.future, 3) or poses.shape[0] != history.shape[0]:
            raise ValueError(
                f"Forecaster.encode: expected {c.history} history frames and poses [B, {c.future}, 3], "
                f"got history {list(history.shape)} and poses {list(poses.shape)}"
            )
        b, h = history.shape[:2]
        scene = self._tokens(history) + self.spatial_position + self.history_time[:, None]
        trajectory = self.trajectory_embedding(_pose_features(poses, c.pose_scale)) + self.step_embedding
        x = torch.cat([scene, trajectory[:, None].expand(b, h, -1, -1)], dim=2)
        for block in self.encoder:
            x = block(x)
        memory = x[:, :, : scene.shape[2]]
        if self.gate is not None:
            gate = self.gate(trajectory_mask(poses, self.grid, self.latent_shape))
            memory = memory * gate.reshape(b, 1, -1, 1)
        return memory

    def new_cache(self) -> DecoderCache:
        """An empty :class:`DecoderCache` for one rollout of :meth:`decode`."""
        return DecoderCache(len(self.decoder))

    def decode(
        self,
        memory: torch.Tensor,
        inputs: torch.Tensor,
        poses: torch.Tensor,
        cache: DecoderCache | None = None,
        prior: Prior | None = None,
    ) -> torch.Tensor:
        """Logits ``[B, F', h, w, K]`` of future frames 1..F' from the latents of frames 0..F'-1 ``[B, F', D, h, w]``.

        ``inputs[:, 0]`` is the last history frame; ``inputs[:, k]`` future frame k (true in
        teacher forcing, predicted in a rollout). Output frame k depends on inputs ``0..k`` only.
        With a ``cache`` (:meth:`new_cache`) that has seen frames ``0..j-1``, ``inputs`` are
        frames ``j..j+F'-1`` and the logits are those of future frames ``j+1..j+F'``.
        ``prior`` (all F future frames; required unless ``config.prior`` is ``"none"``) is the
        motion-compensated last frame of each future frame.
        """
        self._check("decoder inputs", inputs)
        start = 0 if cache is None else cache.frames
        frames = inputs.shape[1]
        if not 1 <= frames <= self.config.future - start:
            raise ValueError(f"Forecaster.decode: 1..{self.config.future - start} input frames after {start}, got {frames}")
        steps = slice(start, start + frames)
        x = self._tokens(inputs) + self.spatial_position + self.future_time[steps, None]
        x = x + self._relative_pose(self.decoder_poses(poses)[:, steps])
        if self.prior_in is not None:
            if prior is None:
                raise ValueError(f"Forecaster.decode: a forecaster with prior {self.config.prior!r} needs the prior of its future frames")
            prior = prior.frames(steps)
            x = x + self._tokens(prior.latents, self.prior_in)
        for i, block in enumerate(self.decoder):
            x = block(x, memory, None if cache is None else cache.layers[i])
        if cache is not None:
            cache.frames += frames
        b = x.shape[0]
        p, (th, tw), (h, w) = self.config.patch, self.token_shape, self.latent_shape
        logits = self.head(self.head_norm(x)).view(b, frames, th, tw, p, p, self.codebook_size)
        logits = logits.permute(0, 1, 2, 4, 3, 5, 6).reshape(b, frames, th * p, tw * p, self.codebook_size)[:, :, :h, :w]
        if self.copy_logit is None or prior is None:  # no prior configured (prior_in, copy_logit and prior come together)
            return logits
        bonus = self.copy_logit.to(logits.dtype).expand(prior.codes.shape)[..., None]
        return logits.scatter_add(-1, prior.codes[..., None], bonus)

    def forward(
        self,
        history: torch.Tensor,
        inputs: torch.Tensor,
        poses: torch.Tensor,
        resample: Callable[[torch.Tensor], torch.Tensor] | None = None,
        prior: Prior | None = None,
    ) -> torch.Tensor:
        """Teacher-forced logits ``[B, F', h, w, K]``: :meth:`encode` then :meth:`decode` in one call (what DDP wraps).

        ``resample`` (scheduled sampling) maps the code indices ``int64[B, F', h, w]`` the
        teacher-forced decoder predicts (computed without gradient) to the decoder inputs of
        the pass that is returned; both passes share one encoding of the history. ``prior`` as in :meth:`decode`.
        """
        memory = self.encode(history, poses)
        if resample is not None:
            with torch.no_grad():
                inputs = resample(self.decode(memory, inputs, poses, prior=prior).argmax(dim=-1))
        return self.decode(memory, inputs, poses, prior=prior)
