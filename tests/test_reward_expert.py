"""The expert's own drive through procedural scenarios scores no collision, off-road or clearance violation on the true future."""

from __future__ import annotations

import numpy as np

from adr1.data.clip import FUTURE
from adr1.reward import RewardConfig, compute_rewards, reference_rewards

BOX_AS_IT_IS = RewardConfig(contact_margin=0.0)
"""The expert keeps its distance, but not half a voxel from everything: the default margin would flag near passes."""


def test_expert_trajectories_are_safe_on_the_true_future(tiny_dataset):
    entries = tiny_dataset.entries()
    assert len(entries) >= 20
    for n, entry in enumerate(entries):
        scenario = tiny_dataset.load(entry["id"])
        clip = scenario.clip
        future = clip.semantics[None, clip.history : clip.history + FUTURE]
        expert = scenario.expert_trajectory[None, :FUTURE]
        r = compute_rewards(future, expert, clip.grid, clip.route, clip.speed_limit, BOX_AS_IT_IS)
        assert r.collision[0] == 0.0 and np.all(r.collision_hits == 0), entry["id"]
        assert r.offroad[0] == 0.0, entry["id"]
        assert 0.0 <= r.progress[0] <= 1.0 and 0.0 <= r.velocity[0] <= 1.0
        assert r.clearance[0] == 0.0, entry["id"]  # nothing manmade within 0.5 m above the roof
        if n % 6 == 0:
            ref = reference_rewards(future, expert, clip.grid, clip.route, clip.speed_limit, BOX_AS_IT_IS)
            np.testing.assert_allclose(r.total, ref.total, rtol=1e-12)
