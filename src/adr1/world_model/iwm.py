"""The Impartial World Model: a frozen scene tokenizer plus the trajectory-conditioned forecaster.

:class:`ImpartialWorldModel` is a :class:`~adr1.world_model.protocol.WorldModel`: ``imagine``
tokenizes the H history frames, rolls the forecaster out frame by frame for each of the G
commanded trajectories (anchor-frame rear-axle poses at future frames 1..F) and decodes the
predicted tokens into class ids and the ego channel. It reads and imagines in
``ForecasterConfig.frame`` (ego-centred by default). With a prior (``ForecasterConfig.prior``)
it also builds each future frame's motion-compensated last frame (:mod:`~adr1.world_model.priors`)
and tokenizes it; with ``prior = "voxels"`` every latent cell whose predicted code is the prior's
keeps the prior's voxels (world and ego, the cell's ``downsample`` x ``downsample`` columns at all
heights) and only the other cells are decoded: the model says what changes, the prior supplies the rest.
:meth:`ImpartialWorldModel.training_losses` is the training objective: cross-entropy on the
future tokens (the baseline objective of I²-World) plus λ times the ego-trajectory fidelity loss,
with scheduled sampling. Ego-centred, the commanded pose of future frame k in its own frame is the
origin, so the fidelity loss pulls the decoded ego to the grid centre (the commanded stamp).
"""

from __future__ import annotations

from functools import partial

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from adr1.data.clip import FUTURE
from adr1.world_model.fidelity import fidelity_loss
from adr1.world_model.forecaster import Forecaster, Prior
from adr1.world_model.presets import ForecasterConfig
from adr1.world_model.priors import motion_compensated_last
from adr1.world_model.protocol import History, Imagination, check_trajectories
from adr1.world_model.tokenizer import SceneTokenizer, class_ids


class ImpartialWorldModel(nn.Module):
    """Tokenizer (frozen, eval mode) + :class:`Forecaster`; ``name`` labels it in benchmark tables.

    It is trained and imagines in ``frame`` (``config.frame``); a caller working in another frame
    converts its history and imagination (:mod:`adr1.world_model.frames`).

    ``rollout_batch`` bounds how many rollouts are forecast at once and ``decode_batch`` how
    many frames the tokenizer decodes at once in :meth:`imagine` (memory and speed, not results:
    on a 2-core CPU 4 frames at a time decode faster than 16, whose activations overflow the caches;
    ``benchmarks/world_model_speed.py`` times both).
    ``cached_rollout`` (default) decodes each imagined frame once, keeping the decoder's keys and
    values (:class:`~adr1.world_model.forecaster.DecoderCache`); ``False`` re-runs the decoder
    over every earlier frame at each step (the reference: logits equal up to float rounding, so
    the same tokens unless two codes tie within it; about F/2 times the decoder's work).
    """

    def __init__(
        self,
        tokenizer: SceneTokenizer,
        config: ForecasterConfig,
        name: str = "iwm",
        rollout_batch: int = 16,
        decode_batch: int = 4,
        cached_rollout: bool = True,
    ) -> None:
        super().__init__()
        if config.future != FUTURE:
            raise ValueError(f"ForecasterConfig.future is {config.future}; clips hold F = {FUTURE} future frames")
        self.name, self.config = name, config
        self.frame = config.frame
        self.rollout_batch, self.decode_batch, self.cached_rollout = rollout_batch, decode_batch, cached_rollout
        self.tokenizer = tokenizer.eval().requires_grad_(False)
        tc = tokenizer.config
        self.grid = tc.grid
        self.forecaster = Forecaster(config, tc.latent_dim, tc.latent_shape, tc.codebook_size, tc.grid)

    def prior(self, codes: torch.Tensor | None) -> Prior | None:
        """The forecaster's :class:`Prior` from prior code indices int[B, F, h, w] (``None`` for a model without a prior)."""
        if self.config.prior == "none":
            return None
        if codes is None:
            raise ValueError(f"world model {self.name!r} forecasts with prior {self.config.prior!r}: give the prior's codes")
        return Prior(self.latents(codes), codes.long())

    def train(self, mode: bool = True) -> ImpartialWorldModel:
        """Train the forecaster only: the tokenizer stays in eval mode (its EMA codebook must not move)."""
        self.training = mode
        self.forecaster.train(mode)
        return self

    def latents(self, indices: torch.Tensor) -> torch.Tensor:
        """Codebook vectors ``float[..., D, h, w]`` of code indices ``int[..., h, w]``."""
        lead, (h, w) = indices.shape[:-2], indices.shape[-2:]
        flat = self.tokenizer.lookup(indices.reshape(-1, h, w).long())
        return flat.reshape(*lead, *flat.shape[1:])

    def soft_latents(self, logits: torch.Tensor) -> torch.Tensor:
        """The expected codebook vector ``float[N, D, h, w]`` under ``softmax(logits [N, h, w, K])`` (differentiable)."""
        return torch.einsum("nhwk,kd->ndhw", logits.softmax(dim=-1), self.tokenizer.quantizer.codebook.to(logits.dtype))

    def training_losses(
        self,
        tokens: torch.Tensor,
        poses: torch.Tensor,
        scheduled_sampling: float,
        generators: list[torch.Generator],
        forecaster: nn.Module | None = None,
        fidelity_weight: float | None = None,
        prior_codes: torch.Tensor | None = None,
    ) -> dict[str, torch.Tensor]:
        """The loss of one batch and its parts.

        ``tokens`` int64[B, H + F, h, w]: the code indices of every frame of B clips;
        ``poses`` float[B, F, 3]: the ego poses of the future frames (the trajectory the clip's
        ego drove — logged or counterfactual); ``scheduled_sampling``: the probability that a
        future frame's decoder input is the model's own prediction of it rather than the truth;
        ``generators``: one per sample, for the scheduled-sampling draws and the frames decoded
        for the fidelity loss (so a sample's draws do not depend on how the batch is sharded);
        ``forecaster``: the module to call (a DDP wrapper of ``self.forecaster``; default itself);
        ``fidelity_weight``: λ of this step (default ``config.fidelity_weight``; the trainer ramps it);
        ``prior_codes`` int64[B, F, h, w]: the codes of each future frame's prior (required with a prior).
        Returns ``total``, ``tokens`` (cross-entropy), ``fidelity`` (m², 0 when off) and
        ``accuracy`` (share of future tokens predicted exactly, detached).
        """
        forecaster = self.forecaster if forecaster is None else forecaster
        c = self.config
        h = c.history
        if tokens.ndim != 4 or tokens.shape[1] != h + c.future or poses.shape != (tokens.shape[0], c.future, 3):
            raise ValueError(
                f"training_losses: tokens must be [B, {h + c.future}, h, w] and poses [B, {c.future}, 3], "
                f"got {list(tokens.shape)} and {list(poses.shape)}"
            )
        history, future = self.latents(tokens[:, :h]), tokens[:, h:]
        inputs = self.latents(tokens[:, h - 1 : h - 1 + c.future])
        resample = None
        if scheduled_sampling > 0 and c.future > 1:
            swap = torch.stack([torch.rand(c.future - 1, generator=g) < scheduled_sampling for g in generators]).to(tokens.device)
            if bool(swap.any()):  # with nothing to swap the teacher-forced pass alone gives the same logits
                resample = partial(self._swap_in, inputs, swap)
        logits = forecaster(history, inputs, poses, resample, self.prior(prior_codes))
        ce = F.cross_entropy(logits.reshape(-1, logits.shape[-1]).float(), future.reshape(-1))
        parts = {"tokens": ce, "accuracy": (logits.detach().argmax(-1) == future).float().mean()}
        if c.fidelity:
            count = c.fidelity_frames or c.future
            frames = torch.stack([torch.randperm(c.future, generator=g)[:count] for g in generators]).to(tokens.device)
            rows = torch.arange(tokens.shape[0], device=tokens.device)[:, None].expand_as(frames)
            _, ego_logits = self.tokenizer.decode(self.soft_latents(logits[rows, frames].flatten(0, 1)))
            commanded = poses[rows, frames].flatten(0, 1)
            if self.frame == "ego":
                commanded = torch.zeros_like(commanded)
            parts["fidelity"] = fidelity_loss(ego_logits.float(), commanded, self.grid)
            parts["total"] = ce + (c.fidelity_weight if fidelity_weight is None else fidelity_weight) * parts["fidelity"]
        else:
            parts["fidelity"] = torch.zeros((), device=tokens.device)
            parts["total"] = ce
        return parts

    def _swap_in(self, inputs: torch.Tensor, swap: torch.Tensor, predicted: torch.Tensor) -> torch.Tensor:
        """Decoder inputs ``[B, F, D, h, w]`` with future frame k+1 replaced by the prediction of it where ``swap[:, k]``."""
        mixed = inputs.clone()
        mixed[:, 1:][swap] = self.latents(predicted[:, :-1][swap])
        return mixed

    @torch.no_grad()
    def rollout(
        self, history: torch.Tensor, poses: torch.Tensor, cached: bool | None = None, prior_codes: torch.Tensor | None = None
    ) -> torch.Tensor:
        """Predicted code indices int64[G, F, h, w] for history indices int[G, H, h, w] and poses float[G, F, 3].

        Frame k is the argmax of the forecast made from the predictions of frames 1..k-1.
        ``cached`` (default ``cached_rollout``): decode each frame once with a decoder cache,
        rather than re-decoding frames 0..k-1 for frame k. ``prior_codes`` int[G, F, h, w]: the
        prior's codes (required with a prior).
        """
        latents = self.latents(history)
        memory = self.forecaster.encode(latents, poses)
        prior = self.prior(prior_codes)
        cache = self.forecaster.new_cache() if (self.cached_rollout if cached is None else cached) else None
        inputs = latents[:, -1:]
        predicted = []
        for _ in range(self.config.future):
            step = self.forecaster.decode(memory, inputs, poses, cache, prior)[:, -1].argmax(dim=-1)
            predicted.append(step)
            frame = self.latents(step)[:, None]
            inputs = frame if cache is not None else torch.cat([inputs, frame], dim=1)
        return torch.stack(predicted, dim=1)

    @torch.no_grad()
    def decode(self, indices: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Class ids uint8[N, X, Y, Z] and ego bool[N, X, Y, Z] decoded from code indices int[N, h, w].

        Frames of identical codes (rollouts that agree on a frame) are decoded once.
        """
        unique, inverse = torch.unique(indices.flatten(1), dim=0, return_inverse=True)
        semantics, ego = [], []
        for chunk in unique.view(-1, *indices.shape[1:]).split(self.decode_batch):
            class_logits, ego_logits = self.tokenizer.decode(self.latents(chunk))
            semantics.append(class_ids(class_logits).to(torch.uint8))
            ego.append(ego_logits > 0)
        return torch.cat(semantics)[inverse], torch.cat(ego)[inverse]

    @torch.no_grad()
    def encode_history(self, history: History) -> torch.Tensor:
        """Code indices int64[H, h, w] of the history frames (the tokenizer in eval mode: the codebook does not move)."""
        self.grid.require_same(history.grid, f"world model {self.name!r} against clip {history.clip_id!r}")
        if history.num_frames != self.config.history:
            raise ValueError(
                f"world model {self.name!r} reads {self.config.history} history frames; clip {history.clip_id!r} has {history.num_frames}"
            )
        return self.tokenizer.codes(history.semantics, history.ego, 4 * self.decode_batch)

    def keep_prior(self, decoded: tuple[np.ndarray, ...], prior: tuple[np.ndarray, ...], kept: np.ndarray) -> list[np.ndarray]:
        """Decoded ``(semantics, ego)`` [G, F, X, Y, Z] with the prior's in the latent cells where ``kept`` bool[G, F, h, w]."""
        d = self.tokenizer.config.downsample
        columns = kept.repeat(d, axis=2).repeat(d, axis=3)[..., None]
        return [np.where(columns, p, v) for v, p in zip(decoded, prior)]

    def motion_prior(self, history: History, trajectories: np.ndarray) -> tuple[Imagination, torch.Tensor] | None:
        """The prior of each future frame of trajectories float[G, F, 3] and its codes int64[G, F, h, w]; ``None`` without a prior."""
        if self.config.prior == "none":
            return None
        prior = motion_compensated_last(history, trajectories)
        shape = (-1, *self.grid.shape)
        codes = self.tokenizer.codes(prior.semantics.reshape(shape), prior.ego.reshape(shape), 4 * self.decode_batch)
        return prior, codes.view(*prior.semantics.shape[:2], *codes.shape[1:])

    def imagine(self, history: History, trajectories: np.ndarray) -> Imagination:
        """G imagined futures (class ids and ego) for trajectories float[G, F, 3]; see the module docstring."""
        poses_np = check_trajectories(trajectories, self.config.future, f"world model {self.name!r} trajectories")
        if history.frame != self.frame:
            raise ValueError(
                f"world model {self.name!r} reads {self.frame}-frame histories; clip {history.clip_id!r} came "
                f"in the {history.frame} frame (use imagine_in_frame)"
            )
        was_training = self.training
        self.eval()
        try:
            tokens = self.encode_history(history)
            prior, prior_codes = self.motion_prior(history, poses_np) or (None, None)
            poses = torch.from_numpy(poses_np).float().to(tokens.device)
            semantics, ego = [], []
            for start in range(0, len(poses), self.rollout_batch):
                chunk = slice(start, start + self.rollout_batch)
                codes = None if prior_codes is None else prior_codes[chunk]
                predicted = self.rollout(tokens[None].expand(len(poses[chunk]), -1, -1, -1), poses[chunk], prior_codes=codes)
                sem, eg = (a.view(*predicted.shape[:2], *a.shape[1:]).cpu().numpy() for a in self.decode(predicted.flatten(0, 1)))
                if self.config.prior == "voxels":
                    assert prior is not None and codes is not None  # motion_prior gives both for a model with a prior
                    sem, eg = self.keep_prior((sem, eg), (prior.semantics[chunk], prior.ego[chunk]), (predicted == codes).cpu().numpy())
                semantics.append(sem)
                ego.append(eg)
        finally:
            self.train(was_training)
        return Imagination(np.concatenate(semantics), np.concatenate(ego))
