"""Which examples a training step sees: stateless epoch orders, or draws with replacement from a saved generator.

Two kinds of batches, kept apart because they draw differently (and a run's batches must not change):

- :class:`EpochBatches`: epoch orders laid end to end; step ``s`` with batch size ``B`` takes
  positions ``s*B .. s*B + B - 1``. An epoch's order is a function of the epoch alone (the
  trainer supplies it, seeded by ``(seed, epoch)``), so any step's batch is rebuilt without
  state and a resumed run needs to save nothing (tokenizer, world model, GRPO).
- :func:`draw_with_replacement`: ``B`` uniform draws from a generator whose state the
  checkpoint saves (the ego-status MLP and the diffusion planners).
"""

from __future__ import annotations

from collections.abc import Callable
from functools import lru_cache
from typing import Any

import torch


class EpochBatches:
    """Positions of epoch orders of ``size`` items laid end to end; ``order(epoch)`` gives epoch ``epoch``'s items
    (anything indexable by position holding integers: a list, an int array, an int tensor)."""

    def __init__(self, size: int, order: Callable[[int], Any]) -> None:
        if size < 1:
            raise ValueError(f"an epoch needs at least one item, got {size}")
        self.size = int(size)
        self._order = lru_cache(maxsize=2)(order)

    def indices(self, step: int, batch_size: int) -> list[int]:
        """The items of 0-based ``step`` for batches of ``batch_size``."""
        n = self.size
        return [int(self._order(p // n)[p % n]) for p in range(step * batch_size, (step + 1) * batch_size)]


def draw_with_replacement(size: int, batch_size: int, generator: torch.Generator) -> torch.Tensor:
    """int64[batch_size]: uniform draws from ``0..size-1``, advancing ``generator``."""
    return torch.randint(size, (batch_size,), generator=generator)
