"""Training on real and counterfactual clips at a fixed ratio (paper: 80 real : 20 counterfactual).

The ratio is the share of *draws*, not of dataset sizes (supplementary B): each epoch of
:class:`MixedSampler` holds exactly ``round(ratio * num_samples)`` indices of real clips and
the rest of counterfactual ones, interleaved in a seeded random order. Within each source the
clips are drawn without replacement, cycling through fresh permutations, so every clip is
seen before any repeats. The default epoch length is ``ceil(len(real) / ratio)``: one pass
over the real clips, topped up with counterfactual ones (``ratio = 0`` gives one pass over
the counterfactual clips). Indices address ``ConcatDataset([real, counterfactual])``: real
clips are ``0 .. R-1``, counterfactual ones ``R .. R+C-1``.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterator

import numpy as np
from torch.utils.data import ConcatDataset, Sampler

from adr1.data.store import DatasetStore
from adr1.data.torch_dataset import ClipDataset

DEFAULT_REAL_RATIO = 0.8


class MixedSampler(Sampler[int]):
    """Indices into ``ConcatDataset([real, counterfactual])`` drawn at ``ratio`` real : ``1 - ratio`` counterfactual.

    ``real_size`` / ``cf_size`` are the two datasets' lengths; ``num_samples`` the epoch length
    (default: see the module docstring); ``seed`` and :meth:`set_epoch` fix the order, so every
    epoch is reproducible (and different from the others).
    """

    def __init__(
        self, real_size: int, cf_size: int, ratio: float = DEFAULT_REAL_RATIO, num_samples: int | None = None, seed: int = 0
    ) -> None:
        if not 0.0 <= ratio <= 1.0:
            raise ValueError(f"MixedSampler: the real ratio must be in [0, 1], got {ratio!r}")
        if real_size < 0 or cf_size < 0:
            raise ValueError(f"MixedSampler: dataset sizes must be >= 0, got {real_size} and {cf_size}")
        if num_samples is None:
            num_samples = math.ceil(real_size / ratio) if ratio > 0 else cf_size
        if num_samples < 1:
            raise ValueError(f"MixedSampler: an epoch needs at least one sample (real {real_size}, counterfactual {cf_size})")
        self.real_size, self.cf_size, self.ratio = int(real_size), int(cf_size), float(ratio)
        self.num_samples, self.seed, self.epoch = int(num_samples), int(seed), 0
        self.num_real = round(self.ratio * self.num_samples)
        self.num_cf = self.num_samples - self.num_real
        if self.num_real and not self.real_size:
            raise ValueError(f"MixedSampler: ratio {ratio} asks for {self.num_real} real clips but the real dataset is empty")
        if self.num_cf and not self.cf_size:
            raise ValueError(f"MixedSampler: ratio {ratio} asks for {self.num_cf} counterfactual clips but that dataset is empty")

    def set_epoch(self, epoch: int) -> None:
        """Use the order of epoch ``epoch`` on the next iteration."""
        self.epoch = int(epoch)

    @staticmethod
    def _cycle(rng: np.random.Generator, size: int, count: int) -> np.ndarray:
        """``count`` indices of ``0..size-1``: concatenated fresh permutations, cut to length."""
        if count == 0:
            return np.zeros(0, dtype=np.int64)
        laps = math.ceil(count / size)
        return np.concatenate([rng.permutation(size) for _ in range(laps)])[:count]

    def indices(self) -> np.ndarray:
        """This epoch's indices int64[num_samples]."""
        rng = np.random.default_rng([self.seed, self.epoch])
        real = self._cycle(rng, self.real_size, self.num_real)
        cf = self._cycle(rng, self.cf_size, self.num_cf) + self.real_size
        return rng.permutation(np.concatenate([real, cf]))

    def __iter__(self) -> Iterator[int]:
        return iter(int(i) for i in self.indices())

    def __len__(self) -> int:
        return self.num_samples


def mixed_dataset(
    real: DatasetStore | str | os.PathLike[str],
    counterfactual: DatasetStore | str | os.PathLike[str],
    ratio: float = DEFAULT_REAL_RATIO,
    seed: int = 0,
    real_split: str | None = "train",
    num_samples: int | None = None,
) -> tuple[ConcatDataset, MixedSampler]:
    """The concatenated dataset of a real store's ``real_split`` and a counterfactual pool, and its sampler.

    Pass both to ``DataLoader(dataset, sampler=sampler, collate_fn=adr1.data.collate)``.
    """
    real_ds = ClipDataset(real, split=real_split)
    cf_ds = ClipDataset(counterfactual)
    real_ds.store.grid.require_same(cf_ds.store.grid, f"counterfactual pool {cf_ds.store.root} against {real_ds.store.root}")
    sampler = MixedSampler(len(real_ds), len(cf_ds), ratio=ratio, num_samples=num_samples, seed=seed)
    return ConcatDataset([real_ds, cf_ds]), sampler
