"""Planners on the procedural fixture: inputs without leakage, expert and baseline scores, ego-mlp training, registry."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from adr1.data.store import DatasetStore
from adr1.planning import (
    ConstantVelocityPlanner,
    PDMScene,
    PlannerInput,
    RuleBasedPlanner,
    planner_by_name,
    scene_progress,
    score_trajectories,
)
from adr1.planning.checkpoint import CheckpointError
from adr1.planning.ego_mlp import EgoMLPConfig, EgoMLPPlanner, train_ego_mlp

SMALL_MLP = EgoMLPConfig(hidden=32, batch_size=8, save_every=5, lr=3e-3)


@pytest.fixture(scope="module")
def fixture_scores(tiny_dataset: DatasetStore) -> dict[str, dict[str, np.ndarray]]:
    """Sub-scores of the expert, constant velocity and the rule-based planner on every fixture scenario."""
    cv, rb = ConstantVelocityPlanner(), RuleBasedPlanner()
    out: dict[str, dict[str, list]] = {name: {} for name in ("expert", "constant-velocity", "rule-based")}
    for entry in tiny_dataset.entries():
        scenario = tiny_dataset.load(entry["id"])
        inp = PlannerInput.from_scenario(scenario)
        scene = PDMScene.from_scenario(scenario)
        rb_plan = rb.plan(inp)
        ref = scene_progress(scene, rb_plan)
        plans = {"expert": scenario.expert_trajectory, "constant-velocity": cv.plan(inp), "rule-based": rb_plan}
        for name, plan in plans.items():
            r = score_trajectories(scenario, plan, ref, scene=scene)
            for key in ("nc", "dac", "ttc", "comfort", "ep", "pdms"):
                out[name].setdefault(key, []).append(float(getattr(r, key)[0]))
    return {name: {k: np.asarray(v) for k, v in d.items()} for name, d in out.items()}


def test_planner_input_sees_nothing_of_the_future(tiny_dataset: DatasetStore):
    scenario = tiny_dataset.load(tiny_dataset.entries()[0]["id"])
    clip = scenario.clip
    now = clip.history - 1
    inp = PlannerInput.from_scenario(scenario)
    assert inp.occupancy.shape == clip.grid.shape and inp.occupancy.dtype == np.uint8
    np.testing.assert_array_equal(inp.occupancy, clip.semantics[now])
    assert inp.ego_speed == pytest.approx(float(clip.ego_speed[now]))
    assert inp.history_poses.shape == (clip.history, 3)
    np.testing.assert_allclose(inp.history_poses[-1], 0.0, atol=1e-6)
    assert (inp.agents.frame == now).all() and len(inp.agents) == len(clip.agents.at_frame(now))
    # scramble everything after t: the planner's input must not change
    future = slice(clip.history, None)
    semantics, poses, speed, agents = clip.semantics.copy(), clip.ego_poses.copy(), clip.ego_speed.copy(), clip.agents
    semantics[future] = 0
    poses[future] += 100.0
    speed[future] = 99.0
    moved = dataclasses.replace(agents, center=np.where((agents.frame > now)[:, None], agents.center + 50.0, agents.center))
    scrambled = dataclasses.replace(scenario, clip=dataclasses.replace(clip, semantics=semantics, ego_poses=poses, ego_speed=speed,
                                                                       agents=moved),
                                    expert_trajectory=scenario.expert_trajectory + 7.0,
                                    agent_futures=dataclasses.replace(scenario.agent_futures, center=scenario.agent_futures.center + 9.0))
    again = PlannerInput.from_scenario(scrambled)
    np.testing.assert_array_equal(again.occupancy, inp.occupancy)
    np.testing.assert_array_equal(again.history_poses, inp.history_poses)
    np.testing.assert_array_equal(again.agents.center, inp.agents.center)
    assert again.ego_speed == inp.ego_speed
    for planner in (ConstantVelocityPlanner(), RuleBasedPlanner()):
        np.testing.assert_array_equal(planner.plan(again), planner.plan(inp))


def test_expert_scores_near_the_top(fixture_scores):
    expert = fixture_scores["expert"]
    assert (expert["nc"] == 1.0).all()
    assert (expert["dac"] == 1.0).all()
    assert expert["pdms"].mean() >= 0.8


def test_constant_velocity_scores_below_the_expert(fixture_scores):
    assert fixture_scores["constant-velocity"]["pdms"].mean() < fixture_scores["expert"]["pdms"].mean()


def test_rule_based_scores_at_least_constant_velocity(fixture_scores):
    assert fixture_scores["rule-based"]["pdms"].mean() >= fixture_scores["constant-velocity"]["pdms"].mean()


def test_plan_batch_matches_plan(tiny_dataset: DatasetStore):
    inputs = [PlannerInput.from_scenario(tiny_dataset.load(e["id"])) for e in tiny_dataset.entries()[:3]]
    for planner in (ConstantVelocityPlanner(), RuleBasedPlanner()):
        batch = planner.plan_batch(inputs)
        assert batch.shape == (3, 8, 3)
        np.testing.assert_allclose(batch[1], planner.plan(inputs[1]))


def test_ego_mlp_trains_saves_loads_and_resumes_exactly(tiny_dataset: DatasetStore, tmp_path):
    full = train_ego_mlp(tiny_dataset, tmp_path / "full", steps=30, seed=3, config=SMALL_MLP, progress=False)
    losses = np.asarray(full["losses"])
    assert losses.shape == (30,) and np.isfinite(losses).all()
    assert losses[-5:].mean() < 0.5 * losses[:5].mean()
    # an interrupted run (stopped at 12 steps) resumed to 30 gives the same weights and losses
    train_ego_mlp(tiny_dataset, tmp_path / "split", steps=12, seed=3, config=SMALL_MLP, progress=False)
    resumed = train_ego_mlp(tiny_dataset, tmp_path / "split", steps=30, seed=3, config=SMALL_MLP, progress=False)
    assert resumed["resumed_from"] == 12
    np.testing.assert_array_equal(resumed["losses"], full["losses"])
    a, b = EgoMLPPlanner.from_checkpoint(tmp_path / "full"), EgoMLPPlanner.from_checkpoint(tmp_path / "split")
    for name, tensor in a.model.state_dict().items():
        np.testing.assert_array_equal(tensor.numpy(), b.model.state_dict()[name].numpy())
    # the registry loads the same planner from the folder, and it plans identically
    inputs = [PlannerInput.from_scenario(tiny_dataset.load(e["id"])) for e in tiny_dataset.entries()[:4]]
    loaded = planner_by_name(str(tmp_path / "full"))
    assert isinstance(loaded, EgoMLPPlanner)
    plans = loaded.plan_batch(inputs)
    assert plans.shape == (4, 8, 3) and np.isfinite(plans).all()
    np.testing.assert_array_equal(plans, a.plan_batch(inputs))
    np.testing.assert_allclose(loaded.plan(inputs[2]), plans[2], atol=1e-5)
    config = json.loads((tmp_path / "full" / "config.json").read_text())
    assert config["planner"] == "ego-mlp" and config["step"] == 30 and config["seed"] == 3


def test_ego_mlp_refuses_a_checkpoint_of_other_settings(tiny_dataset: DatasetStore, tmp_path):
    train_ego_mlp(tiny_dataset, tmp_path, steps=2, seed=0, config=SMALL_MLP, progress=False)
    with pytest.raises(CheckpointError, match="other settings"):
        train_ego_mlp(tiny_dataset, tmp_path, steps=4, seed=1, config=SMALL_MLP, progress=False)


def test_ego_mlp_reports_a_half_written_checkpoint(tiny_dataset: DatasetStore, tmp_path):
    train_ego_mlp(tiny_dataset, tmp_path, steps=2, seed=0, config=SMALL_MLP, progress=False)
    config = json.loads((tmp_path / "config.json").read_text())
    config["step"] = 7
    (tmp_path / "config.json").write_text(json.dumps(config))
    with pytest.raises(CheckpointError, match="model.safetensors: holds step '2' but config.json says step 7"):
        EgoMLPPlanner.from_checkpoint(tmp_path)


def test_planner_registry(tmp_path):
    assert isinstance(planner_by_name("constant-velocity"), ConstantVelocityPlanner)
    assert isinstance(planner_by_name("rule-based"), RuleBasedPlanner)
    with pytest.raises(ValueError, match="pass its checkpoint folder"):
        planner_by_name("ego-mlp")
    with pytest.raises(ValueError, match="unknown planner 'teleport'"):
        planner_by_name("teleport")
    (tmp_path / "config.json").write_text(json.dumps({"planner": "warp-drive", "format": 1, "step": 0}))
    with pytest.raises(CheckpointError, match="key 'planner' is 'warp-drive'"):
        planner_by_name(str(tmp_path))
    (tmp_path / "empty").mkdir()
    with pytest.raises(FileNotFoundError, match="no config.json"):
        planner_by_name(str(tmp_path / "empty"))
