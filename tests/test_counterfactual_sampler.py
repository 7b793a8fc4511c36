"""The mixed real : counterfactual sampler."""

from __future__ import annotations

import numpy as np
import pytest

from adr1.counterfactual import synthesize
from adr1.counterfactual.sampler import MixedSampler, mixed_dataset


def test_default_epoch_is_one_pass_over_real_clips_at_80_20() -> None:
    sampler = MixedSampler(real_size=100, cf_size=10, ratio=0.8, seed=1)
    idx = sampler.indices()
    assert len(sampler) == len(idx) == 125
    real, cf = idx[idx < 100], idx[idx >= 100]
    assert len(real) == 100 and np.array_equal(np.sort(real), np.arange(100))
    assert len(cf) == 25 and set(cf.tolist()) == set(range(100, 110))
    assert np.bincount(cf - 100).min() >= 2  # cycled through whole permutations before repeating
    assert not np.array_equal(idx, np.sort(idx))


@pytest.mark.parametrize("ratio", [0.5, 0.8, 0.9, 1.0])
def test_empirical_ratio_matches(ratio: float) -> None:
    sampler = MixedSampler(real_size=37, cf_size=11, ratio=ratio, num_samples=1000, seed=4)
    share = float((sampler.indices() < 37).mean())
    assert abs(share - ratio) <= 1 / 1000
    # Every prefix of a batch's worth is mixed too (interleaved, not blocked).
    if 0 < ratio < 1:
        first = sampler.indices()[:200]
        assert abs(float((first < 37).mean()) - ratio) < 0.1


def test_seeded_and_epoch_dependent() -> None:
    a, b = MixedSampler(20, 5, seed=7), MixedSampler(20, 5, seed=7)
    assert list(a) == list(b)
    b.set_epoch(1)
    assert list(a) != list(b)
    assert sorted(MixedSampler(20, 5, ratio=0.0)) == list(range(20, 25))


def test_bad_arguments() -> None:
    with pytest.raises(ValueError, match="ratio"):
        MixedSampler(10, 10, ratio=1.5)
    with pytest.raises(ValueError, match=r"counterfactual dataset is empty|that dataset is empty"):
        MixedSampler(10, 0, ratio=0.8)
    with pytest.raises(ValueError, match="real dataset is empty"):
        MixedSampler(0, 10, ratio=0.8, num_samples=10)


def test_mixed_dataset_over_stores(tiny_dataset, tmp_path) -> None:
    synthesize(tiny_dataset.root, tmp_path, train_clips=3, rfb_clips=0, seed=2, progress=False)
    dataset, sampler = mixed_dataset(tiny_dataset.root, tmp_path / "train", ratio=0.8, seed=0)
    real = tiny_dataset.splits()["train"]
    assert len(dataset) == real + 3 and len(sampler) == int(np.ceil(real / 0.8))
    picks = sampler.indices()
    cf_index = int(picks[picks >= real][0])
    assert int(dataset[cf_index]["failure"]) > 0
    assert int(dataset[int(picks[picks < real][0])]["failure"]) == 0
