"""Planners on the procedural fixture: inputs without leakage, expert and baseline scores, ego-mlp training, registry."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from adr1.data.store import DatasetStore
from adr1.planning import (
    ConstantVelocityPlanner,
    PDMScene,
    Planner,
    PlannerInput,
    RuleBasedPlanner,
    SequentialPlanner,
    planner_by_name,
    scene_progress,
    score_trajectories,
)
from adr1.planning.ego_mlp import EgoMLPConfig, EgoMLPPlanner, train_ego_mlp
from adr1.train import checkpoint
from adr1.train.checkpoint import CheckpointError, load_tensors, read_config, save_checkpoint
from adr1.train.run import RunMismatchError
from adr1.train.settings import TrainSettings

SMALL_MLP = EgoMLPConfig(hidden=32)


def small_training(steps: int, seed: int) -> TrainSettings:
    """Adam at 3e-3 on batches of 8, checkpoints every 5 steps."""
    return TrainSettings(steps=steps, batch_size=8, lr=3e-3, optimizer="adam", seed=seed, checkpoint_every=5)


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
    scrambled = dataclasses.replace(
        scenario,
        clip=dataclasses.replace(clip, semantics=semantics, ego_poses=poses, ego_speed=speed, agents=moved),
        expert_trajectory=scenario.expert_trajectory + 7.0,
        agent_futures=dataclasses.replace(scenario.agent_futures, center=scenario.agent_futures.center + 9.0),
    )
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


@pytest.fixture(scope="module")
def uninterrupted(tiny_dataset: DatasetStore, tmp_path_factory: pytest.TempPathFactory) -> tuple[dict, Path]:
    """An ego-mlp trained for 30 steps in one go (checkpoints every 5): its summary and folder (read only)."""
    folder = tmp_path_factory.mktemp("ego_mlp_full")
    return train_ego_mlp(tiny_dataset, folder, config=SMALL_MLP, settings=small_training(30, 3), progress=False), folder


def test_ego_mlp_trains_saves_loads_and_resumes_exactly(tiny_dataset: DatasetStore, tmp_path, uninterrupted):
    full, full_dir = uninterrupted
    losses = np.asarray(full["losses"])
    assert losses.shape == (30,) and np.isfinite(losses).all()
    assert losses[-5:].mean() < 0.5 * losses[:5].mean()
    # an interrupted run (stopped at 12 steps) resumed to 30 gives the same weights and losses
    train_ego_mlp(tiny_dataset, tmp_path / "split", config=SMALL_MLP, settings=small_training(12, 3), progress=False)
    resumed = train_ego_mlp(tiny_dataset, tmp_path / "split", config=SMALL_MLP, settings=small_training(30, 3), progress=False)
    assert resumed["resumed_from"] == 12
    np.testing.assert_array_equal(resumed["losses"], full["losses"])
    a, b = EgoMLPPlanner.from_checkpoint(full_dir), EgoMLPPlanner.from_checkpoint(tmp_path / "split")
    for name, tensor in a.model.state_dict().items():
        np.testing.assert_array_equal(tensor.numpy(), b.model.state_dict()[name].numpy())
    # the registry loads the same planner from the folder, and it plans identically
    inputs = [PlannerInput.from_scenario(tiny_dataset.load(e["id"])) for e in tiny_dataset.entries()[:4]]
    loaded = planner_by_name(str(full_dir))
    assert isinstance(loaded, EgoMLPPlanner)
    plans = loaded.plan_batch(inputs)
    assert plans.shape == (4, 8, 3) and np.isfinite(plans).all()
    np.testing.assert_array_equal(plans, a.plan_batch(inputs))
    np.testing.assert_allclose(loaded.plan(inputs[2]), plans[2], atol=1e-5)
    config = json.loads((full_dir / "config.json").read_text())
    assert config["planner"] == "ego-mlp" and config["step"] == 30 and config["training"]["seed"] == 3


def test_ego_mlp_refuses_a_checkpoint_of_other_settings(tiny_dataset: DatasetStore, tmp_path):
    train_ego_mlp(tiny_dataset, tmp_path, config=SMALL_MLP, settings=small_training(2, 0), progress=False)
    with pytest.raises(RunMismatchError, match=r"holds a checkpoint of other settings: field training.seed is 0 there, 1 now"):
        train_ego_mlp(tiny_dataset, tmp_path, config=SMALL_MLP, settings=small_training(4, 1), progress=False)


class SimulatedCrash(Exception):
    """Raised by a patched writer to stand for the process dying mid-save."""


def _folder_bytes(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


@pytest.mark.parametrize("crash_at", ["train_state-000015.safetensors", "config.json"])
def test_ego_mlp_resumes_after_a_crash_between_checkpoint_writes(
    tiny_dataset: DatasetStore, tmp_path, monkeypatch, uninterrupted, crash_at
):
    full, full_dir = uninterrupted
    real_write = checkpoint.atomic_write_bytes

    def crashing_write(path, data):
        # the save at step 15 dies just before writing crash_at; what it wrote before stays behind
        if Path(path).name == crash_at and (crash_at != "config.json" or json.loads(data)["step"] == 15):
            raise SimulatedCrash(f"killed before writing {path}")
        real_write(path, data)

    run = tmp_path / "run"
    monkeypatch.setattr(checkpoint, "atomic_write_bytes", crashing_write)
    with pytest.raises(SimulatedCrash):
        train_ego_mlp(tiny_dataset, run, config=SMALL_MLP, settings=small_training(30, 3), progress=False)
    monkeypatch.undo()
    # the folder still holds the complete step-10 checkpoint; the stray step-15 files are ignored
    assert "model-000015.safetensors" in _folder_bytes(run)
    assert read_config(run)["step"] == 10 and read_config(run)["files"]["model"] == "model-000010.safetensors"
    assert EgoMLPPlanner.from_checkpoint(run).plan_batch([]).shape == (0, 8, 3)
    resumed = train_ego_mlp(tiny_dataset, run, config=SMALL_MLP, settings=small_training(30, 3), progress=False)
    assert resumed["resumed_from"] == 10
    np.testing.assert_array_equal(resumed["losses"], full["losses"])
    # bit-identical to the uninterrupted run, leftovers cleaned: the same three files with the same bytes
    assert sorted(_folder_bytes(run)) == [
        "config.json",
        "loss_curve.png",
        "metrics.jsonl",
        "model-000030.safetensors",
        "train_state-000030.safetensors",
    ]
    assert _folder_bytes(run) == _folder_bytes(full_dir)
    # a rerun with nothing left to train rewrites the same checkpoint
    again = train_ego_mlp(tiny_dataset, run, config=SMALL_MLP, settings=small_training(30, 3), progress=False)
    assert again["resumed_from"] == 30 and again["losses"] == full["losses"]
    assert _folder_bytes(run) == _folder_bytes(full_dir)


def test_checkpoint_save_replaces_the_previous_step_and_cleans_leftovers(tmp_path):
    weights = {"w": torch.arange(4, dtype=torch.float32)}
    save_checkpoint(tmp_path, {"planner": "ego-mlp", "step": 1}, weights, {"s": torch.zeros(2)})
    (tmp_path / "model-000009.safetensors").write_bytes(b"half a file")
    (tmp_path / ".model-000009.safetensors.abc123de.tmp").write_bytes(b"killed mid-write")
    (tmp_path / "notes.txt").write_text("not ours")
    config = read_config(tmp_path)
    assert config["files"] == {"model": "model-000001.safetensors", "train_state": "train_state-000001.safetensors"}
    assert load_tensors(tmp_path, config, "model")["w"].tolist() == [0.0, 1.0, 2.0, 3.0]
    save_checkpoint(tmp_path, {"planner": "ego-mlp", "step": 2}, {"w": weights["w"] + 1})
    assert sorted(p.name for p in tmp_path.iterdir()) == ["config.json", "model-000002.safetensors", "notes.txt"]
    config = read_config(tmp_path)
    assert config["step"] == 2 and config["format"] == 2 and load_tensors(tmp_path, config, "model")["w"].tolist() == [1.0, 2.0, 3.0, 4.0]
    with pytest.raises(CheckpointError, match="names no 'train_state' file"):
        load_tensors(tmp_path, config, "train_state")
    # the committed files of a step never change under their config.json
    with pytest.raises(CheckpointError, match="step 2 is already checkpointed with other model tensors"):
        save_checkpoint(tmp_path, {"planner": "ego-mlp", "step": 2}, weights)
    assert load_tensors(tmp_path, read_config(tmp_path), "model")["w"].tolist() == [1.0, 2.0, 3.0, 4.0]


def test_ego_mlp_reports_an_inconsistent_checkpoint(tiny_dataset: DatasetStore, tmp_path):
    train_ego_mlp(tiny_dataset, tmp_path, config=SMALL_MLP, settings=small_training(2, 0), progress=False)
    config = json.loads((tmp_path / "config.json").read_text())
    (tmp_path / "config.json").write_text(json.dumps({**config, "step": 7}))
    with pytest.raises(CheckpointError, match=r"key 'files'.'model' must be 'model-000007.safetensors' \(step 7\)"):
        EgoMLPPlanner.from_checkpoint(tmp_path)
    # files renamed to match a hand-edited step: the step stored inside the file disagrees
    (tmp_path / "model-000002.safetensors").rename(tmp_path / "model-000007.safetensors")
    (tmp_path / "config.json").write_text(json.dumps({**config, "step": 7, "files": {"model": "model-000007.safetensors"}}))
    with pytest.raises(CheckpointError, match=r"model-000007\.safetensors: holds step '2' but config\.json says step 7"):
        EgoMLPPlanner.from_checkpoint(tmp_path)
    (tmp_path / "model-000007.safetensors").unlink()
    with pytest.raises(FileNotFoundError, match=r"named in .*config.json is missing"):
        EgoMLPPlanner.from_checkpoint(tmp_path)
    (tmp_path / "config.json").write_text(json.dumps({**config, "format": 1}))
    with pytest.raises(CheckpointError, match="unknown checkpoint format 1 \\(this adr1 reads 2\\)"):
        EgoMLPPlanner.from_checkpoint(tmp_path)


def test_sequential_planner_is_abstract():
    with pytest.raises(TypeError, match="abstract"):
        SequentialPlanner()

    class NoPlan(SequentialPlanner):
        name = "no-plan"

    with pytest.raises(TypeError, match="abstract"):
        NoPlan()
    assert isinstance(ConstantVelocityPlanner(), Planner)


def test_planner_registry(tmp_path):
    assert isinstance(planner_by_name("constant-velocity"), ConstantVelocityPlanner)
    assert isinstance(planner_by_name("rule-based"), RuleBasedPlanner)
    with pytest.raises(ValueError, match="pass its checkpoint folder"):
        planner_by_name("ego-mlp")
    with pytest.raises(ValueError, match="unknown planner 'teleport'"):
        planner_by_name("teleport")
    (tmp_path / "config.json").write_text(
        json.dumps({"planner": "warp-drive", "format": 2, "step": 0, "files": {"model": "model-000000.safetensors"}})
    )
    with pytest.raises(CheckpointError, match="key 'planner' is 'warp-drive'"):
        planner_by_name(str(tmp_path))
    (tmp_path / "empty").mkdir()
    with pytest.raises(FileNotFoundError, match=r"no config\.json"):
        planner_by_name(str(tmp_path / "empty"))
