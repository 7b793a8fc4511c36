"""The alignment diagnostic: recall, false alarms and within-group rank correlation, counted by hand."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from adr1.rl.alignment import AlignmentCounts, group_spearman
from adr1.rl.metrics import run_alignment, step_record


class _Scores(SimpleNamespace):
    """The fields of a RewardBreakdown or a PDMResult that the diagnostic reads, as float arrays of one group."""

    def __len__(self) -> int:
        return len(next(iter(vars(self).values())))


def _group(collision, offroad, total, nc, dac, pdms):
    reward = _Scores(collision=np.array(collision, float), offroad=np.array(offroad, float), total=np.array(total, float))
    return reward, _Scores(nc=np.array(nc, float), dac=np.array(dac, float), pdms=np.array(pdms, float))


def test_counts_recall_and_false_alarms_of_one_group():
    # 4 plans: PDM collides on 0 and 1, the reward sees 0 only and also flags 3; PDM leaves the road on 2, the reward sees it.
    reward, pdm = _group([1, 0, 0, 1], [0, 0, 0.5, 0], [-20, 1, -5, -19], [0, 0.5, 1, 1], [1, 1, 0, 1], [0, 0, 0, 0.9])
    counts = AlignmentCounts().add_group(reward, pdm)
    summary = counts.summary()
    assert summary["collision_recall"] == 0.5 and summary["collisions"] == 2
    assert summary["collision_false_alarms"] == 0.5  # plan 3 of the two collision-free plans 2, 3
    assert summary["offroad_recall"] == 1.0 and summary["offroad_false_alarms"] == 0.0
    # ranks of the reward (-20, 1, -5, -19) -> 1, 4, 3, 2; of PDMS (0, 0, 0, 0.9) -> 2, 2, 2, 4: Spearman by hand
    r, p = np.array([1, 4, 3, 2.0]), np.array([2, 2, 2, 4.0])
    want = np.corrcoef(r, p)[0, 1]
    assert summary["spearman"] == pytest.approx(want) and summary["ranked_groups"] == 1


def test_constant_groups_are_not_ranked_and_counts_add_up_over_steps_and_records():
    reward, pdm = _group([0, 0], [0, 0], [1, 1], [1, 1], [1, 1], [0.5, 0.9])
    flat = AlignmentCounts().add_group(reward, pdm)
    assert flat.ranked_groups == 0 and flat.summary()["spearman"] is None and flat.summary()["collision_recall"] is None
    assert group_spearman(np.array([1.0, 2.0]), np.array([3.0, 4.0])) == pytest.approx(1.0)
    reward, pdm = _group([1, 0], [0, 0], [-20, 1], [0, 1], [1, 1], [0, 1])
    seen = AlignmentCounts().add_group(reward, pdm)
    both = flat + seen
    assert both.candidates == 4 and both.collisions_seen == 1 and both.ranked_groups == 1
    assert AlignmentCounts.from_vector(both.as_vector()) == both
    # a run's records carry each step's counts; summing them gives the counts of the whole run
    records = [{f"align_{k}": v for k, v in c.summary().items()} for c in (flat, seen)]
    assert run_alignment(records) == both
    assert run_alignment([{"step": 1}]) == AlignmentCounts()  # a log from before the diagnostic counts nothing


def test_a_step_record_logs_the_judge_beside_the_critic():
    import torch

    rewards = torch.tensor([[1.0, 0.0]])
    record = step_record(
        1, 1e-5, 0.0, 0.0, None, 1.0, rewards, torch.zeros(1, 2, 9), torch.zeros(1, 2), torch.zeros(1, 2),
        pdms=torch.tensor([[0.25, 0.75, 0.5]]), alignment=AlignmentCounts(candidates=3, collisions=1, collisions_seen=1),
    )  # fmt: skip
    assert record["pdms_mean"] == 0.5 and record["deterministic_pdms"] == 0.5
    assert record["align_collision_recall"] == 1.0 and record["align_candidates"] == 3
