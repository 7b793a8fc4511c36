"""Group-standardised advantages and the GRPO losses, on numbers worked out by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from adr1.rl import (
    RefineConfig,
    batch_advantages,
    group_advantages,
    grpo_loss,
    rl_loss,
    shuffle_advantages,
    standardise_advantages,
    step_advantages,
)


def test_advantages_standardise_each_group_separately() -> None:
    # Row 0: mean 2, population std 1/sqrt(2); row 1: mean 3, std 3; row 2: mean 2, std sqrt(3); row 3: all equal.
    rewards = np.array([[1.0, 2.0, 3.0, 2.0], [0.0, 0.0, 6.0, 6.0], [1.0, 1.0, 1.0, 5.0], [5.0, 5.0, 5.0, 5.0]])
    a = group_advantages(rewards, eps=0.0)
    r2, r3 = math.sqrt(2.0), math.sqrt(3.0)
    expected = torch.tensor([[-r2, 0.0, r2, 0.0], [-1.0, -1.0, 1.0, 1.0], [-1 / r3, -1 / r3, -1 / r3, r3], [0.0] * 4], dtype=torch.float64)
    torch.testing.assert_close(a, expected, rtol=0, atol=1e-12)


def test_eps_is_added_to_the_std() -> None:
    a = group_advantages(torch.tensor([[0.0, 4.0]]), eps=2.0)  # mean 2, std 2: (r - 2) / (2 + 2)
    torch.testing.assert_close(a, torch.tensor([[-0.5, 0.5]], dtype=torch.float64))


def test_flat_groups_give_exact_zeros_even_where_the_mean_rounds() -> None:
    # 0.1 + 0.1 + 0.1 is not 0.3 in floating point, so r - mean(r) is not exactly 0 here.
    a = group_advantages(torch.tensor([[0.1, 0.1, 0.1], [7.0, 7.0, 7.0]]))
    assert torch.equal(a, torch.zeros(2, 3, dtype=torch.float64))


def test_batch_norm_standardises_over_the_flattened_batch() -> None:
    # All four rewards: mean 3, population std sqrt(5); the groups' own means (1 and 5) do not enter.
    rewards = torch.tensor([[0.0, 2.0], [4.0, 6.0]])
    r5 = math.sqrt(5.0)
    expected = torch.tensor([[-3 / r5, -1 / r5], [1 / r5, 3 / r5]], dtype=torch.float64)
    torch.testing.assert_close(batch_advantages(rewards, eps=0.0), expected, rtol=0, atol=1e-12)
    torch.testing.assert_close(standardise_advantages(rewards, "batch", 0.0), expected, rtol=0, atol=1e-12)
    assert torch.equal(batch_advantages(torch.full((2, 3), 0.7)), torch.zeros(2, 3, dtype=torch.float64))
    with pytest.raises(ValueError, match="unknown normalisation 'rank'"):
        standardise_advantages(rewards, "rank")


def test_the_std_floor_caps_advantages_of_near_flat_groups() -> None:
    # A collision-free group whose progress differs by 0.07: std 0.035 alone would make the advantages ±1.
    rewards = torch.tensor([[1.0, 1.07], [0.0, 4.0], [2.0, 2.0]], dtype=torch.float64)
    a = group_advantages(rewards, eps=0.0, floor=0.5)
    # Row 0: ±0.035 / max(0.035, 0.5); row 1: std 2 is above the floor, ±1; row 2 is flat: exactly 0.
    torch.testing.assert_close(a, torch.tensor([[-0.07, 0.07], [-1.0, 1.0], [0.0, 0.0]], dtype=torch.float64), rtol=0, atol=1e-12)
    assert float(a[0].abs().max()) <= 0.07 / 0.5  # |A| <= (max r - min r) / floor
    b = batch_advantages(torch.tensor([[1.0, 1.07]], dtype=torch.float64), eps=0.0, floor=0.5)
    torch.testing.assert_close(b, torch.tensor([[-0.07, 0.07]], dtype=torch.float64), rtol=0, atol=1e-12)


def test_shuffled_advantages_are_one_permutation_of_the_whole_batch_per_step() -> None:
    rewards = torch.tensor([[0.0, 1.0, 3.0], [2.0, 2.5, 9.0], [1.0, 4.0, 4.0], [0.5, 0.0, 7.0]])
    config = RefineConfig(group=3, batch_size=4, seed=5)
    plain = step_advantages(rewards, config, step=2)
    torch.testing.assert_close(plain, group_advantages(rewards), rtol=0, atol=0)
    shuffled_config = RefineConfig(group=3, batch_size=4, seed=5, shuffle_advantages=True)
    shuffled = step_advantages(rewards, shuffled_config, step=2)
    assert shuffled.shape == plain.shape and not torch.equal(shuffled, plain)
    assert torch.equal(shuffled.flatten().sort().values, plain.flatten().sort().values)  # the same values, moved
    moved_across_groups = shuffled.sum(1) != plain.sum(1)
    assert bool(moved_across_groups.any())
    # Two ranks holding rows 0..0 and 1..3 each compute the full batch's tensor and take their rows: together, one permutation.
    shards = [step_advantages(rewards, shuffled_config, step=2)[rows.start : rows.stop] for rows in (range(1), range(1, 4))]
    assert torch.equal(torch.cat(shards), shuffled)
    assert not torch.equal(step_advantages(rewards, shuffled_config, step=3), shuffled)  # a new permutation each step
    g = torch.Generator().manual_seed(0)
    assert torch.equal(
        shuffle_advantages(torch.arange(6.0).view(2, 3), g),
        torch.randperm(6, generator=torch.Generator().manual_seed(0)).float().view(2, 3),
    )


def test_advantages_refuse_bad_rewards() -> None:
    with pytest.raises(ValueError, match=r"float\[B, G\]"):
        group_advantages(torch.zeros(4))
    with pytest.raises(ValueError, match="rollout 1 in group 0 is NaN"):
        group_advantages(torch.tensor([[0.0, float("nan")]]))


def test_rl_loss_is_minus_the_mean_of_log_prob_times_advantage() -> None:
    log_probs = torch.tensor([[1.0, 2.0], [3.0, -1.0]], requires_grad=True)
    advantages = torch.tensor([[-1.0, 1.0], [0.5, 2.0]], dtype=torch.float64)
    loss = rl_loss(log_probs, advantages)
    # -(1*-1 + 2*1 + 3*0.5 + -1*2) / 4 = -(0.5) / 4
    assert float(loss.detach()) == pytest.approx(-0.125)
    loss.backward()
    torch.testing.assert_close(log_probs.grad, -advantages.float() / 4)
    with pytest.raises(ValueError, match=r"must both be \[B, G\]"):
        rl_loss(torch.zeros(2, 3), torch.zeros(3, 2))


def test_total_loss_adds_the_weighted_bc_term() -> None:
    assert float(grpo_loss(torch.tensor(1.5), torch.tensor(4.0), 0.25)) == 2.5
    assert float(grpo_loss(torch.tensor(1.5), None, 0.0)) == 1.5
    with pytest.raises(ValueError, match="no L_BC"):
        grpo_loss(torch.tensor(1.5), None, 0.1)
    assert float(grpo_loss(torch.tensor(1.5), torch.tensor(4.0), 0.25, torch.tensor(2.0), 0.5)) == 1.5  # 1.5 + 1 - 0.5 * 2
    assert float(grpo_loss(torch.tensor(1.5), None, 0.0, None, 0.5)) == 1.5


def test_refine_config_names_the_bad_field() -> None:
    with pytest.raises(ValueError, match="field 'group' must be an integer >= 2"):
        RefineConfig(group=1)
    with pytest.raises(ValueError, match="field 'bc' must be one of"):
        RefineConfig(bc="kl")
    with pytest.raises(ValueError, match="field 'without' names unknown reward groups"):
        RefineConfig(without=("speed",))
    for field, value, message in (
        ("anchor_temperature", 0.0, "must be a positive number"),
        ("entropy_weight", -0.1, "must be a number >= 0"),
        ("start_noise_scale", -1.0, "must be a number >= 0"),
        ("advantage_std_floor", float("nan"), "must be a number >= 0"),
        ("eta", -0.5, "must be null"),
        ("advantage_norm", "rank", "must be one of"),
        ("shuffle_advantages", 1, "must be true or false"),
        ("include_deterministic", "yes", "must be true or false"),
    ):
        with pytest.raises(ValueError, match=f"field '{field}' {message}"):
            RefineConfig(**{field: value})
    assert RefineConfig(eta=0.0).eta == 0.0 and "shuffle_advantages" in RefineConfig().identity()
    config = RefineConfig(without=("progress", "safety"), no_4d=True)
    assert RefineConfig.from_dict(config.to_dict()) == config
    assert "steps" not in config.identity() and "lr" in config.identity()
