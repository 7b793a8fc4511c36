"""The DDIM sampler of both diffusion planners, kept apart from the networks (as diffusers does).

Notation (Song et al., DDIM, 2021): a training noise schedule of T steps with cumulative
signal ``ā_t = Π_{i<=t} (1 - β_i)``, ``t = 0 .. T-1``; ``ā_{-1} = 1`` is the clean sample.
A sample at step t is ``x_t = sqrt(ā_t) x_0 + sqrt(1 - ā_t) ε``. One DDIM step from t to an
earlier step t' (``t' = -1`` for the final sample) draws
``x_t' ~ N(μ, σ² I)`` with ``x̂_0`` and ``ε̂`` from the network,

    σ_η = η · sqrt((1 - ā_t') / (1 - ā_t)) · sqrt(1 - ā_t / ā_t')
    μ   = sqrt(ā_t') x̂_0 + sqrt(1 - ā_t' - σ_η²) ε̂
    σ   = max(σ_η, min_std)   (stochastic)      σ = 0, μ with η = 0   (deterministic)

The floor on σ keeps every step of the chain a proper Gaussian (the last step has σ_η = 0),
so its log-density — the policy's log-probability for GRPO — is finite at every step.
"""

from __future__ import annotations

import math

import torch

BETA_SCHEDULES = ("linear", "cosine")
"""``linear``: DDPM's β from 1e-4 to 0.02, scaled by 1000 / T; ``cosine``: Nichol & Dhariwal (2021), β capped at 0.999."""
PREDICTIONS = ("epsilon", "sample")
"""What the network outputs: the noise ε, or the clean sample x_0."""


def alphas_cumprod(num_timesteps: int, beta_schedule: str) -> torch.Tensor:
    """float64[T]: ``ā_t`` of the named schedule over ``num_timesteps`` steps."""
    if num_timesteps < 2:
        raise ValueError(f"diffusion num_timesteps must be at least 2, got {num_timesteps}")
    if beta_schedule == "linear":
        scale = 1000.0 / num_timesteps
        betas = torch.linspace(1e-4 * scale, 0.02 * scale, num_timesteps, dtype=torch.float64)
    elif beta_schedule == "cosine":
        s = 0.008
        f = torch.cos((torch.arange(num_timesteps + 1, dtype=torch.float64) / num_timesteps + s) / (1 + s) * math.pi / 2) ** 2
        betas = (1 - f[1:] / f[:-1]).clamp(max=0.999)
    else:
        raise ValueError(f"beta_schedule must be one of {BETA_SCHEDULES}, got {beta_schedule!r}")
    return torch.cumprod(1 - betas, 0)


def _like(values: torch.Tensor, sample: torch.Tensor) -> torch.Tensor:
    """``values`` [*lead] shaped to broadcast against ``sample`` [*lead, ...], in its dtype and device."""
    values = values.to(device=sample.device, dtype=sample.dtype)
    return values.reshape(values.shape + (1,) * (sample.ndim - values.ndim))


class DDIMScheduler:
    """The noise schedule and the DDIM step (module docstring); tensors of steps are int64, -1 = clean."""

    def __init__(
        self, num_timesteps: int, beta_schedule: str, prediction: str, eta: float, min_std: float, clip_sample: float | None
    ) -> None:
        if prediction not in PREDICTIONS:
            raise ValueError(f"prediction must be one of {PREDICTIONS}, got {prediction!r}")
        if not eta >= 0.0 or not min_std > 0.0:
            raise ValueError(f"DDIM needs eta >= 0 and min_std > 0, got eta={eta}, min_std={min_std}")
        if clip_sample is not None and not clip_sample > 0.0:
            raise ValueError(f"clip_sample must be positive or None, got {clip_sample}")
        self.num_timesteps = int(num_timesteps)
        self.prediction = prediction
        self.eta = float(eta)
        self.min_std = float(min_std)
        self.clip_sample = clip_sample
        self.alphas_cumprod = alphas_cumprod(self.num_timesteps, beta_schedule)
        self._with_clean = torch.cat([self.alphas_cumprod, torch.ones(1, dtype=torch.float64)])

    def alpha_bar(self, t: torch.Tensor) -> torch.Tensor:
        """float64 ``ā_t`` for int steps ``t`` of any shape (``t = -1`` gives 1)."""
        t = t.long().cpu()
        if bool(((t < -1) | (t >= self.num_timesteps)).any()):
            raise ValueError(f"diffusion steps must lie in -1..{self.num_timesteps - 1}, got {t.unique().tolist()}")
        return self._with_clean[t]  # index -1 is the appended 1.0

    def timesteps(self, num_steps: int, start: int) -> tuple[torch.Tensor, torch.Tensor]:
        """``(t, t_prev)`` int64[num_steps]: the descending steps of a sampler from ``start``, and each step's target."""
        if not 1 <= num_steps <= start + 1 or start >= self.num_timesteps:
            raise ValueError(f"cannot take {num_steps} DDIM steps from step {start} of a {self.num_timesteps}-step schedule")
        t = torch.tensor([round(start - i * (start + 1) / num_steps) for i in range(num_steps)], dtype=torch.int64)
        return t, torch.cat([t[1:], torch.tensor([-1])])

    def add_noise(self, x0: torch.Tensor, noise: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        """``x_t = sqrt(ā_t) x0 + sqrt(1 - ā_t) noise``; ``t`` int[*lead] for ``x0`` [*lead, ...]."""
        a = _like(self.alpha_bar(t), x0)
        return a.sqrt() * x0 + (1 - a).sqrt() * noise

    def predict_x0(self, model_output: torch.Tensor, sample: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        """``x̂_0`` from the network output at steps ``t`` (clipped to ±``clip_sample`` when set)."""
        if self.prediction == "sample":
            x0 = model_output
        else:
            a = _like(self.alpha_bar(t), sample)
            x0 = (sample - (1 - a).sqrt() * model_output) / a.sqrt()
        return x0 if self.clip_sample is None else x0.clamp(-self.clip_sample, self.clip_sample)

    def transition(
        self,
        model_output: torch.Tensor,
        sample: torch.Tensor,
        t: torch.Tensor,
        t_prev: torch.Tensor,
        stochastic: bool = True,
        eta: float | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """``(μ, σ)`` of ``x_t_prev`` given ``x_t = sample``: μ like ``sample``, σ float[*lead] (0 when deterministic).

        ``eta`` overrides the scheduler's η for a stochastic step (``None``: the scheduler's own).
        """
        a_t, a_prev = self.alpha_bar(t), self.alpha_bar(t_prev)
        if self.prediction == "epsilon":
            eps = model_output  # as diffusers: clipping x̂_0 leaves the network's ε̂ as it is
        else:
            eps = (sample - _like(a_t.sqrt(), sample) * model_output) / _like((1 - a_t).sqrt(), sample)
        x0 = self.predict_x0(model_output, sample, t)
        if eta is not None and not eta >= 0.0:
            raise ValueError(f"DDIM needs eta >= 0, got eta={eta}")
        eta = (self.eta if eta is None else float(eta)) if stochastic else 0.0
        sigma_eta = eta * ((1 - a_prev) / (1 - a_t) * (1 - a_t / a_prev)).clamp(min=0).sqrt()
        direction = (1 - a_prev - sigma_eta**2).clamp(min=0).sqrt()
        mean = _like(a_prev.sqrt(), sample) * x0 + _like(direction, sample) * eps
        std = sigma_eta.clamp(min=self.min_std) if stochastic else torch.zeros_like(sigma_eta)
        return mean, std.to(device=sample.device, dtype=sample.dtype)

    def step(
        self,
        model_output: torch.Tensor,
        sample: torch.Tensor,
        t: torch.Tensor,
        t_prev: torch.Tensor,
        noise: torch.Tensor | None = None,
        eta: float | None = None,
    ) -> torch.Tensor:
        """The next sample ``x_t_prev``: ``μ + σ · noise`` (stochastic, η = ``eta`` or the scheduler's) or ``μ`` with η = 0
        when ``noise`` is None."""
        mean, std = self.transition(model_output, sample, t, t_prev, stochastic=noise is not None, eta=eta)
        return mean if noise is None else mean + _like(std, mean) * noise
