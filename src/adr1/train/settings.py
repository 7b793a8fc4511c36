"""The optimisation settings every trainer shares, apart from any model's architecture config."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from adr1.config import Config, choices
from adr1.errors import Adr1Error

SCHEDULES = ("constant", "warmup", "warmup-cosine")
"""Learning-rate schedules (:mod:`adr1.train.schedule`)."""
OPTIMIZERS = ("adam", "adamw")


class SettingsError(Adr1Error, ValueError):
    """A training setting is out of range; the message names the field."""


@dataclass(frozen=True)
class TrainSettings(Config):
    """How a model is optimised: steps, batches, optimiser, schedule, clipping, seed and checkpoints.

    Every trainer takes one beside its architecture config and has its defaults as an instance
    (``TOKENIZER_TRAINING``, ``WORLD_MODEL_TRAINING``, ...); :func:`adr1.train.loop.fit` saves it
    as ``config.json``'s ``training`` and refuses to resume a checkpoint of other :meth:`resume_key`
    values. The training commands' flags are generated from these fields.
    """

    steps: int
    """Optimiser steps in total (a resumed run continues to this step)."""
    batch_size: int
    """Examples per step, over all ranks together."""
    lr: float
    """Peak learning rate."""
    schedule: str = field(default="constant", metadata=choices(SCHEDULES))
    """constant: lr throughout; warmup: a linear warm-up to lr; warmup-cosine: the warm-up, then a cosine decay to 10 % of lr."""
    warmup_steps: int = 0
    """Steps of the linear warm-up (schedules warmup and warmup-cosine; 0: none)."""
    grad_clip: float | None = None
    """Global gradient-norm limit (None: unclipped)."""
    optimizer: str = field(default="adamw", metadata=choices(OPTIMIZERS))
    """adam, or adamw (decoupled weight decay)."""
    weight_decay: float = 0.0
    """Weight decay (for adamw decoupled from the gradient)."""
    betas: tuple[float, float] = (0.9, 0.999)
    """Adam's moment decay rates."""
    seed: int = 0
    """Seeds the initial weights and every random draw of the run."""
    checkpoint_every: int = 100
    """Steps between checkpoints; one is always written at the end."""
    bf16: bool = True
    """bfloat16 autocast of the training forward pass on a CUDA device (the CPU always computes in float32)."""

    def __post_init__(self) -> None:
        problems = []
        if self.steps < 1:
            problems.append(f"steps must be at least 1, got {self.steps}")
        if self.batch_size < 1:
            problems.append(f"batch_size must be >= 1, got {self.batch_size}")
        if not self.lr > 0:
            problems.append(f"lr must be positive, got {self.lr}")
        if self.schedule not in SCHEDULES:
            problems.append(f"schedule must be one of {SCHEDULES}, got {self.schedule!r}")
        if self.warmup_steps < 0:
            problems.append(f"warmup_steps must be >= 0, got {self.warmup_steps}")
        if self.grad_clip is not None and not self.grad_clip > 0:
            problems.append(f"grad_clip must be positive or None, got {self.grad_clip}")
        if self.optimizer not in OPTIMIZERS:
            problems.append(f"optimizer must be one of {OPTIMIZERS}, got {self.optimizer!r}")
        if not self.weight_decay >= 0:
            problems.append(f"weight_decay must be >= 0, got {self.weight_decay}")
        if len(self.betas) != 2 or not all(0 <= b < 1 for b in self.betas):
            problems.append(f"betas must be two numbers in [0, 1), got {self.betas}")
        if self.seed < 0:
            problems.append(f"seed must be >= 0, got {self.seed}")
        if self.checkpoint_every < 1:
            problems.append(f"checkpoint_every must be >= 1, got {self.checkpoint_every}")
        if problems:
            raise SettingsError("training settings: " + "; ".join(problems))

    def resume_key(self) -> dict[str, Any]:
        """What a resumed run must share: every field but ``checkpoint_every`` and ``bf16`` (a run may go on
        with another precision, and checkpoints from before the field have none), and but ``steps`` unless the
        schedule depends on it (``warmup-cosine``), so a run can be continued to more steps."""
        skip = {"checkpoint_every", "bf16"} | (set() if self.schedule == "warmup-cosine" else {"steps"})
        return {k: v for k, v in self.to_dict().items() if k not in skip}

    def make_optimizer(self, parameters: Any) -> Any:
        """The torch optimiser of these settings over ``parameters``."""
        import torch

        kind = torch.optim.Adam if self.optimizer == "adam" else torch.optim.AdamW
        return kind(parameters, lr=self.lr, betas=self.betas, weight_decay=self.weight_decay)
