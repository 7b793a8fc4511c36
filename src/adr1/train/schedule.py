"""The learning rate of a step under a :class:`~adr1.train.settings.TrainSettings` schedule."""

from __future__ import annotations

import math

from adr1.train.settings import TrainSettings

COSINE_FLOOR = 0.1
"""The cosine schedule decays to this share of the peak rate."""


def learning_rate(settings: TrainSettings, step: int) -> float:
    """The learning rate of 0-based ``step``.

    ``constant``: ``lr``. ``warmup``: ``lr * min(1, (step + 1) / warmup_steps)``.
    ``warmup-cosine``: ``lr * (step + 1) / warmup_steps`` during the warm-up, then
    ``lr * (f + (1 - f) / 2 * (1 + cos(pi * p)))`` with ``f`` = :data:`COSINE_FLOOR` and
    ``p`` the share of the remaining ``steps - warmup_steps`` steps done (at most 1).
    The two warm-ups round differently (``lr * (a / b)`` and ``lr * a / b``); each is kept as
    the trainer it came from computed it, so results do not change in the last bit.
    """
    lr, warmup = settings.lr, settings.warmup_steps
    if settings.schedule == "constant" or (settings.schedule == "warmup" and not warmup):
        return lr
    if settings.schedule == "warmup":
        return lr * min(1.0, (step + 1) / warmup)
    if step < warmup:
        return lr * (step + 1) / warmup
    span = max(settings.steps - warmup, 1)
    return lr * (COSINE_FLOOR + (1.0 - COSINE_FLOOR) / 2 * (1.0 + math.cos(math.pi * min((step - warmup) / span, 1.0))))
