"""Group-standardised advantages and the GRPO losses, on numbers worked out by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from adr1.rl import RefineConfig, group_advantages, grpo_loss, rl_loss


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


def test_refine_config_names_the_bad_field() -> None:
    with pytest.raises(ValueError, match="field 'group' must be an integer >= 2"):
        RefineConfig(group=1)
    with pytest.raises(ValueError, match="field 'bc' must be one of"):
        RefineConfig(bc="kl")
    with pytest.raises(ValueError, match="field 'without' names unknown reward groups"):
        RefineConfig(without=("speed",))
    config = RefineConfig(without=("progress", "safety"), no_4d=True)
    assert RefineConfig.from_dict(config.to_dict()) == config
    assert "steps" not in config.identity() and "lr" in config.identity()
