"""Sampled denoising chains: what a diffusion planner's stochastic policy emits and GRPO scores."""

from __future__ import annotations

from dataclasses import dataclass

import torch

from adr1.data.clip import PLAN_POSES


@dataclass(frozen=True)
class Chains:
    """G denoising chains for each of B observations; every tensor is detached.

    ``states`` float32[B, G, S+1, 8, D]: the chain in the planner's normalised trajectory
    space (:mod:`~adr1.planning.diffusion.normalization`); index 0 is the start x_S (a
    noised anchor, or pure noise), index S the final sample x_0. ``choices`` int64[B, G]:
    the categorical choice made before the first step (DiffusionDrive's anchor index), or
    ``None`` for a planner without one. ``trajectories`` float32[B, G, 8, 3]: the final
    states decoded to metric anchor-frame poses (x, y in m; yaw in rad).
    """

    states: torch.Tensor
    choices: torch.Tensor | None
    trajectories: torch.Tensor

    def __post_init__(self) -> None:
        s = self.states
        if s.ndim != 5 or s.shape[3] != PLAN_POSES or s.shape[2] < 2:
            raise ValueError(f"Chains: states must be float[B, G, S+1 >= 2, {PLAN_POSES}, D], got {list(s.shape)}")
        b, g = s.shape[:2]
        if tuple(self.trajectories.shape) != (b, g, PLAN_POSES, 3):
            raise ValueError(f"Chains: trajectories must be float[{b}, {g}, {PLAN_POSES}, 3], got {list(self.trajectories.shape)}")
        if self.choices is not None and (self.choices.dtype != torch.int64 or tuple(self.choices.shape) != (b, g)):
            raise ValueError(f"Chains: choices must be int64[{b}, {g}] or None, got {self.choices.dtype}{list(self.choices.shape)}")
        for name in ("states", "choices", "trajectories"):
            value = getattr(self, name)
            if value is not None and value.requires_grad:
                raise ValueError(f"Chains: {name} must be detached")

    @property
    def batch(self) -> int:
        """B."""
        return int(self.states.shape[0])

    @property
    def group(self) -> int:
        """G."""
        return int(self.states.shape[1])

    @property
    def steps(self) -> int:
        """S: denoising steps (transitions) per chain."""
        return int(self.states.shape[2]) - 1
