"""The base of both diffusion planners: sampling, the chain log-probability, planning, checkpoints.

A planner is a stochastic policy whose action is a whole denoising chain (after
ReCogDrive / DPPO): from a start state x_S (a subclass's :meth:`start`: a
noised anchor, or pure noise), S DDIM steps of the shared
:class:`~adr1.planning.diffusion.scheduler.DDIMScheduler` lead to x_0, each a Gaussian
``N(μ_θ(x_s, t_s, obs), σ_s² I)`` with σ_s floored at ``config.min_std``. So

    log π_θ(chain | obs) = Σ_{s=0}^{S-1} log N(states[s+1]; μ_θ(states[s], t_s, obs), σ_s² I)
                           + log p_θ(choice | obs)     (DiffusionDrive's anchor choice only)

summed over the 8·D coordinates of every step. The start state x_S is not part of log π: its
density (the anchor's noise, or the pure-noise prior) does not depend on θ given the choice.
An :class:`Exploration` changes the behaviour policy of the stochastic chains (the anchor
temperature, the scale of the start noise, η); :meth:`sample` and :meth:`log_prob` take the same
one, so the density is the one the chains were drawn from. :meth:`log_prob` recomputes every μ_θ of a
chain in one batched pass with the same code the sampler used, so a freshly sampled chain
gets exactly the density it was drawn from. Subclasses give the network (:meth:`denoise`),
the start (:meth:`start`), the categorical choice if any, and the imitation loss.
"""

from __future__ import annotations

import math
import os
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import torch
from torch import nn

from adr1.data.clip import PLAN_POSES
from adr1.planning.diffusion.chains import Chains
from adr1.planning.diffusion.config import DiffusionConfig
from adr1.planning.diffusion.encoder import Context, ContextEncoder
from adr1.planning.diffusion.normalization import STATE_DIM, TrajectoryNormalizer
from adr1.planning.diffusion.scheduler import DDIMScheduler
from adr1.planning.interface import PlannerInput
from adr1.planning.observation import EGO_STATUS_SIZE, Observation, observations
from adr1.planning.registry import planner_by_name
from adr1.train.checkpoint import CONFIG_FILE, TRAIN_STATE, CheckpointError, load_model, load_tensors, read_config, save_checkpoint

RESERVED_KEYS = ("planner", "step", "model", "format", "files")
"""``config.json`` keys :meth:`DiffusionPlanner.save` writes itself; ``extra`` may not set them."""
_HALF_LOG_2PI = 0.5 * math.log(2 * math.pi)


@dataclass(frozen=True)
class Exploration:
    """How the stochastic chains of :meth:`DiffusionPlanner.sample` explore; the default is the planner's own policy.

    ``anchor_temperature`` τ > 0: a planner with a categorical choice draws it from
    ``softmax(logits / τ)`` and ``log_prob`` scores it with ``log_softmax(logits / τ)`` (the
    deterministic plan takes the argmax, whatever τ). ``start_noise_scale`` ≥ 0 multiplies the
    noise of the start x_S: diffusion-drive's ``x_S = sqrt(ā) anchor + sqrt(1 - ā) · scale · ε``,
    dit-ddim's ``x_S = scale · ε`` (a prior N(0, scale² I); 0 is the deterministic zero start).
    ``eta``: DDIM η of every step of the chain and of its density (``None``: the planner config's
    ``eta``); σ stays floored at ``min_std``, so the density is finite for η = 0 too.
    """

    anchor_temperature: float = 1.0
    start_noise_scale: float = 1.0
    eta: float | None = None

    def __post_init__(self) -> None:
        t, s, e = self.anchor_temperature, self.start_noise_scale, self.eta
        if not (math.isfinite(t) and t > 0):
            raise ValueError(f"Exploration.anchor_temperature must be a positive number, got {t}")
        if not (math.isfinite(s) and s >= 0):
            raise ValueError(f"Exploration.start_noise_scale must be a number >= 0, got {s}")
        if e is not None and not (math.isfinite(e) and e >= 0):
            raise ValueError(f"Exploration.eta must be None or a number >= 0, got {e}")


DEFAULT_EXPLORATION = Exploration()
"""The planner's own policy: τ = 1, unscaled start noise, the config's η."""


def gaussian(shape: Sequence[int], generator: torch.Generator | None, device: torch.device) -> torch.Tensor:
    """Standard normal float32 noise of ``shape`` on ``device``, drawn from ``generator`` (on its own device) or the global RNG."""
    if generator is None:
        return torch.randn(tuple(shape), device=device)
    return torch.randn(tuple(shape), generator=generator, device=generator.device).to(device)


def random_steps(high: int, shape: Sequence[int], generator: torch.Generator | None, device: torch.device) -> torch.Tensor:
    """int64 diffusion steps uniform in ``0 .. high-1`` of ``shape`` on ``device``, drawn like :func:`gaussian`."""
    if generator is None:
        return torch.randint(0, high, tuple(shape), device=device)
    return torch.randint(0, high, tuple(shape), generator=generator, device=generator.device).to(device)


class DiffusionPlanner(nn.Module, ABC):
    """A diffusion planner over the 8-pose trajectory; also a :class:`~adr1.planning.interface.Planner`.

    Subclasses set ``kind`` (the checkpoint's ``planner`` value), ``config_class``,
    ``prediction`` (``"epsilon"`` or ``"sample"``), ``has_choices`` (whether chains start with
    a categorical choice) and ``start_step`` (the first DDIM step).
    """

    kind: ClassVar[str]
    config_class: ClassVar[type[DiffusionConfig]]
    prediction: ClassVar[str]
    has_choices: ClassVar[bool] = False
    step_t: torch.Tensor
    step_t_prev: torch.Tensor

    def __init__(self, config: DiffusionConfig) -> None:
        super().__init__()
        if not isinstance(config, self.config_class):
            raise TypeError(f"{type(self).__name__} needs a {self.config_class.__name__}, got {type(config).__name__}")
        self.config = config
        self.name = self.kind
        self.context_encoder = ContextEncoder(config)
        self.normalizer = TrajectoryNormalizer()
        self.scheduler = DDIMScheduler(
            config.diffusion_timesteps, config.beta_schedule, self.prediction, config.eta, config.min_std, config.clip_sample
        )
        t, t_prev = self.scheduler.timesteps(config.inference_steps, self.start_step)
        self.register_buffer("step_t", t, persistent=False)
        self.register_buffer("step_t_prev", t_prev, persistent=False)

    # -- what a subclass provides ---------------------------------------------------------

    @property
    @abstractmethod
    def start_step(self) -> int:
        """The diffusion step of the chain's start x_S."""

    @abstractmethod
    def denoise(self, ctx: Context, states: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        """The network output (ε̂ or x̂_0, per ``prediction``) float[B, R, 8, D] for states [B, R, 8, D] at steps int[B, R]."""

    @abstractmethod
    def start(
        self, ctx: Context, group: int, generator: torch.Generator | None, exploration: Exploration = DEFAULT_EXPLORATION
    ) -> tuple[torch.Tensor, torch.Tensor | None]:
        """``(x_S float[B, G, 8, D], choices int64[B, G] or None)``; ``generator=None`` is the deterministic start.

        A stochastic start draws the choice at ``exploration.anchor_temperature`` and scales its
        noise by ``exploration.start_noise_scale``; the deterministic start ignores ``exploration``.
        """

    @abstractmethod
    def imitation_loss(self, obs: Observation, expert: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        """The pre-training loss float[] on expert trajectories float[B, 8, 3] (noise from ``generator`` or the global RNG)."""

    def choice_logits(self, ctx: Context) -> torch.Tensor:
        """float[B, K]: the logits of the categorical choice (planners with ``has_choices`` only)."""
        raise NotImplementedError(f"{self.kind} makes no categorical choice")

    def choice_log_prob(self, ctx: Context, choices: torch.Tensor, temperature: float = 1.0) -> torch.Tensor:
        """``log softmax(logits / temperature)`` of ``choices`` int64[B, G]: float[B, G] (planners with ``has_choices`` only)."""
        logits = self.choice_logits(ctx)
        if choices.min() < 0 or choices.max() >= logits.shape[1]:
            raise ValueError(f"{self.kind}: choices must be indices 0..{logits.shape[1] - 1}")
        return (logits / temperature).log_softmax(-1).gather(1, choices)

    def choice_entropy(self, obs: Observation, temperature: float = 1.0) -> torch.Tensor:
        """float[B]: the entropy (nats) of ``softmax(logits / temperature)``, differentiable (planners with ``has_choices`` only)."""
        log_p = (self.choice_logits(self.encode(obs)) / temperature).log_softmax(-1)
        return -(log_p.exp() * log_p).sum(-1)

    # -- shared machinery -----------------------------------------------------------------

    @property
    def device(self) -> torch.device:
        """The device of the parameters."""
        return next(self.parameters()).device

    @property
    def num_steps(self) -> int:
        """S: DDIM steps per chain."""
        return int(self.step_t.numel())

    def encode(self, obs: Observation) -> Context:
        """The :class:`Context` of ``obs`` (moved to the planner's device); the grid must be the planner's."""
        self.config.grid.require_same(obs.grid, f"{self.kind}: observation")
        if obs.ego_status.shape[1] != EGO_STATUS_SIZE:
            raise ValueError(f"{self.kind}: ego_status must have {EGO_STATUS_SIZE} values per row, got {obs.ego_status.shape[1]}")
        return self.context_encoder(obs.to(self.device))

    def checked_expert(self, expert: torch.Tensor, batch: int) -> torch.Tensor:
        """Expert trajectories as float32[B, 8, 3] on the planner's device; wrong shapes and NaN are errors."""
        if tuple(expert.shape) != (batch, PLAN_POSES, 3):
            raise ValueError(f"{self.kind}: expert must be float[{batch}, {PLAN_POSES}, 3] poses, got {list(expert.shape)}")
        bad = ~torch.isfinite(expert)
        if bool(bad.any()):
            b, k, c = (int(i) for i in bad.nonzero()[0])
            raise ValueError(f"{self.kind}: expert trajectory {b} pose {k} field {'xy'[c] if c < 2 else 'yaw'} is NaN or infinite")
        return expert.to(device=self.device, dtype=torch.float32)

    @torch.no_grad()
    def sample(
        self,
        obs: Observation,
        group: int,
        generator: torch.Generator | None = None,
        stochastic: bool = True,
        exploration: Exploration | None = None,
    ) -> Chains:
        """G = ``group`` chains per observation; ``stochastic=False`` is the deterministic plan (η = 0, no noise, G copies).

        Stochastic sampling draws every random number from ``generator`` (required), so the
        same generator state gives the same chains, under ``exploration`` (``None``: the
        planner's own policy; the deterministic plan ignores it).
        """
        if group < 1:
            raise ValueError(f"{self.kind}: group must be at least 1, got {group}")
        if stochastic and generator is None:
            raise ValueError(f"{self.kind}: stochastic sampling needs a torch.Generator")
        explore = DEFAULT_EXPLORATION if exploration is None else exploration
        ctx = self.encode(obs)
        chains = group if stochastic else 1
        x, choices = self.start(ctx, chains, generator if stochastic else None, explore)
        states = [x]
        shape = (len(obs), chains)
        for t, t_prev in zip(self.step_t.tolist(), self.step_t_prev.tolist()):
            tt, tt_prev = torch.full(shape, t, device=x.device), torch.full(shape, t_prev, device=x.device)
            noise = gaussian(x.shape, generator, x.device) if stochastic else None
            x = self.scheduler.step(self.denoise(ctx, x, tt), x, tt, tt_prev, noise, explore.eta)
            states.append(x)
        stacked = torch.stack(states, 2)
        if not stochastic:
            stacked = stacked.expand(-1, group, -1, -1, -1)
            choices = None if choices is None else choices.expand(-1, group)
        stacked = stacked.contiguous()
        return Chains(stacked, None if choices is None else choices.contiguous(), self.normalizer.decode(stacked[:, :, -1]))

    def log_prob(self, obs: Observation, chains: Chains, exploration: Exploration | None = None) -> torch.Tensor:
        """float[B, G]: ``log π_θ`` of each chain (module docstring) under ``exploration`` (``None``: the planner's own
        policy), differentiable in the parameters. ``start_noise_scale`` does not enter: x_S is not part of log π."""
        b, g, s = chains.batch, chains.group, chains.steps
        if b != len(obs):
            raise ValueError(f"{self.kind}: chains hold {b} observations, obs has {len(obs)}")
        if s != self.num_steps or chains.states.shape[-1] != STATE_DIM:
            raise ValueError(
                f"{self.kind}: chains must have {self.num_steps} steps of {STATE_DIM} values per pose, "
                f"got states {list(chains.states.shape)}"
            )
        if (chains.choices is not None) != self.has_choices:
            raise ValueError(
                f"{self.kind}: chains of this planner must carry their choices"
                if self.has_choices
                else f"{self.kind}: this planner makes no categorical choice, so chains must have choices=None"
            )
        explore = DEFAULT_EXPLORATION if exploration is None else exploration
        ctx = self.encode(obs)
        states = chains.states.to(self.device)
        x_in = states[:, :, :-1].reshape(b, g * s, PLAN_POSES, STATE_DIM)
        x_out = states[:, :, 1:].reshape(b, g * s, PLAN_POSES, STATE_DIM)
        t, t_prev = self.step_t.repeat(g).expand(b, -1), self.step_t_prev.repeat(g).expand(b, -1)
        mean, std = self.scheduler.transition(self.denoise(ctx, x_in, t), x_in, t, t_prev, True, explore.eta)
        std = std[..., None, None]
        density = -0.5 * ((x_out - mean) / std) ** 2 - std.log() - _HALF_LOG_2PI
        total = density.sum((-2, -1)).view(b, g, s).sum(-1)
        if chains.choices is not None:
            total = total + self.choice_log_prob(ctx, chains.choices.to(self.device), explore.anchor_temperature)
        return total

    @torch.no_grad()
    def plan_batch(self, inputs: Sequence[PlannerInput]) -> np.ndarray:
        """float64[B, 8, 3]: the deterministic plans (anchor frame, m, rad)."""
        if not inputs:
            return np.zeros((0, PLAN_POSES, 3))
        chains = self.sample(observations(inputs, self.device), 1, stochastic=False)
        return chains.trajectories[:, 0].double().cpu().numpy()

    def plan(self, inp: PlannerInput) -> np.ndarray:
        """float64[8, 3]: the deterministic plan of one input."""
        return self.plan_batch([inp])[0]

    # -- checkpoints ----------------------------------------------------------------------

    def save(
        self,
        folder: str | os.PathLike[str],
        step: int,
        train_state: dict[str, torch.Tensor] | None = None,
        extra: dict[str, Any] | None = None,
    ) -> None:
        """Write a planner checkpoint (:mod:`adr1.train.checkpoint`): config.json holds ``planner``, ``step``,
        ``model`` (the config) and the ``extra`` keys; the weights include the normaliser (and anchors)."""
        extra = dict(extra or {})
        clash = sorted(set(extra) & set(RESERVED_KEYS))
        if clash:
            raise ValueError(f"{self.kind}.save: extra may not set the keys {clash}")
        weights = {k: v.detach().cpu() for k, v in self.state_dict().items()}
        state = None if train_state is None else {k: torch.as_tensor(v).detach().cpu() for k, v in train_state.items()}
        save_checkpoint(folder, {**extra, "planner": self.kind, "step": int(step), "model": self.config.to_dict()}, weights, state)

    @classmethod
    def from_checkpoint(cls, folder: str | os.PathLike[str]) -> DiffusionPlanner:
        """The planner saved in ``folder`` (on the CPU, eval mode); on the base class, of whichever kind it holds."""
        meta = read_config(folder)
        where = Path(folder) / CONFIG_FILE
        if cls is DiffusionPlanner:
            planner = planner_by_name(str(Path(folder)))
            if not isinstance(planner, DiffusionPlanner):
                raise CheckpointError(f"{where}: key 'planner' is {meta['planner']!r}, not a diffusion planner")
            return planner
        if meta["planner"] != cls.kind:
            raise CheckpointError(f"{where}: key 'planner' is {meta['planner']!r}, not {cls.kind!r}")
        config = cls.config_class.from_dict(meta.get("model"), f"{where}: key 'model'")
        return load_model(folder, meta, lambda: cls(config)).eval()

    @staticmethod
    def load_train_state(folder: str | os.PathLike[str]) -> dict[str, torch.Tensor] | None:
        """The ``train_state`` tensors saved with the checkpoint in ``folder`` (``None`` if it holds none)."""
        meta = read_config(folder)
        return load_tensors(folder, meta, TRAIN_STATE) if TRAIN_STATE in meta["files"] else None
