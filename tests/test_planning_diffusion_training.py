"""Imitation pre-training of the diffusion planners: loss, exact resume, checkpoints, the command line, presets."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
import torch

from adr1.cli import main
from adr1.data.store import DatasetStore
from adr1.occupancy.grid import OCC3D
from adr1.planning.diffusion.base import DiffusionPlanner
from adr1.planning.diffusion.data import ExpertSet
from adr1.planning.diffusion.diffusion_drive import DiffusionDriveConfig, DiffusionDrivePlanner
from adr1.planning.diffusion.dit import DiTConfig, DiTPlanner
from adr1.planning.diffusion.train import parameter_count, plan_l1, train_diffusion_planner
from adr1.planning.interface import PlannerInput
from adr1.planning.observation import EGO_STATUS_SIZE, Observation
from adr1.planning.registry import planner_by_name, pretraining
from adr1.train.checkpoint import CheckpointError
from adr1.train.run import RunMismatchError

SMALL = {
    "patch_size": 4,
    "encoder_widths": (8, 16),
    "d_model": 16,
    "heads": 2,
    "layers": 1,
}
SMALL_TRAINING = replace(pretraining("dit-ddim"), batch_size=4, checkpoint_every=3, lr=3e-3, warmup_steps=0)
CONFIGS = {
    "diffusion-drive": DiffusionDriveConfig(**SMALL, num_anchors=4),
    "dit-ddim": DiTConfig(**SMALL, inference_steps=3, noise_samples=4),
}
KINDS = sorted(CONFIGS)


def train(kind: str, store: DatasetStore, out, steps: int, seed: int = 0) -> dict:
    settings = replace(SMALL_TRAINING, steps=steps, seed=seed)
    return train_diffusion_planner(kind, store, out, CONFIGS[kind], settings, progress=False, announce=lambda _: None)


@pytest.mark.parametrize("kind", KINDS)
def test_imitation_training_decreases_the_loss(kind, tiny_dataset: DatasetStore, tmp_path):
    summary = train(kind, tiny_dataset, tmp_path, 25)
    losses = summary["losses"]
    assert summary["steps"] == 25 and summary["resumed_from"] == 0 and len(losses) == 25
    assert sum(losses[-5:]) / 5 < 0.8 * sum(losses[:5]) / 5
    assert summary["final_loss"] == losses[-1] and summary["val_l1"] > 0
    assert summary["parameters"] == parameter_count(DiffusionPlanner.from_checkpoint(tmp_path))


@pytest.mark.parametrize("kind", KINDS)
def test_training_resumes_exactly(kind, tiny_dataset: DatasetStore, tmp_path):
    whole = train(kind, tiny_dataset, tmp_path / "whole", 5)
    first = train(kind, tiny_dataset, tmp_path / "split", 3)
    resumed = train(kind, tiny_dataset, tmp_path / "split", 5)
    assert first["losses"] == whole["losses"][:3]
    assert resumed["resumed_from"] == 3 and resumed["losses"] == whole["losses"]
    for name in ("model-000005.safetensors", "train_state-000005.safetensors"):
        assert (tmp_path / "whole" / name).read_bytes() == (tmp_path / "split" / name).read_bytes()
    again = train(kind, tiny_dataset, tmp_path / "split", 5)  # nothing left to do: the same checkpoint
    assert again["resumed_from"] == 5 and again["losses"] == whole["losses"]


def test_training_refuses_a_checkpoint_of_other_settings(tiny_dataset: DatasetStore, tmp_path):
    train("dit-ddim", tiny_dataset, tmp_path, 2)
    with pytest.raises(RunMismatchError, match=r"holds a checkpoint of other settings: field training\.seed is 0 there, 1 now"):
        train("dit-ddim", tiny_dataset, tmp_path, 3, seed=1)
    with pytest.raises(RunMismatchError, match="field planner is 'dit-ddim' there, 'diffusion-drive' now"):
        train("diffusion-drive", tiny_dataset, tmp_path, 3)


def test_anchor_count_falls_to_the_distinct_trajectories(tiny_dataset: DatasetStore, tmp_path):
    said: list[str] = []
    config = DiffusionDriveConfig(**SMALL, num_anchors=50)
    settings = replace(SMALL_TRAINING, steps=1)
    train_diffusion_planner("diffusion-drive", tiny_dataset, tmp_path, config, settings, progress=False, announce=said.append)
    n = len(tiny_dataset.entries("train"))
    assert said == [f"note: the train split of {tiny_dataset.root} has {n} distinct expert trajectories; using {n} anchors instead of 50"]
    assert DiffusionDrivePlanner.from_checkpoint(tmp_path).anchors.shape == (n, 8, 3)


@pytest.mark.parametrize("kind", KINDS)
def test_checkpoint_round_trip(kind, tiny_dataset: DatasetStore, tmp_path):
    train(kind, tiny_dataset, tmp_path / "run", 3)
    cls = DiffusionDrivePlanner if kind == "diffusion-drive" else DiTPlanner
    loaded = cls.from_checkpoint(tmp_path / "run")
    by_base, by_name = DiffusionPlanner.from_checkpoint(tmp_path / "run"), planner_by_name(str(tmp_path / "run"))
    assert type(by_base) is cls and type(by_name) is cls and loaded.kind == kind and loaded.name == kind
    state = loaded.state_dict()
    assert "normalizer.modes" in state and ("anchors" in state) == (kind == "diffusion-drive")
    for key, value in by_base.state_dict().items():
        assert torch.equal(value, state[key]), key
    inputs = [PlannerInput.from_scenario(tiny_dataset.load(e["id"])) for e in tiny_dataset.entries("val")[:3]]
    plans = loaded.plan_batch(inputs)
    assert plans.shape == (3, 8, 3) and plans.dtype.name == "float64"
    assert (plans == by_name.plan_batch(inputs)).all()
    np.testing.assert_allclose(loaded.plan(inputs[1]), plans[1], rtol=1e-5, atol=1e-4)  # batch of 1 vs 3: float rounding only
    assert loaded.plan_batch([]).shape == (0, 8, 3)
    val = ExpertSet.load(tiny_dataset, "val", progress=False)
    meta = json.loads((tmp_path / "run" / "config.json").read_text())
    assert meta["planner"] == kind and meta["step"] == 3 and meta["val_l1"] == pytest.approx(plan_l1(loaded, val))
    train_state = cls.load_train_state(tmp_path / "run")
    assert {"rng.batches", "rng.noise", "rng.torch"} <= set(train_state)
    assert [json.loads(line)["step"] for line in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()] == [1, 2, 3]
    # A refined policy saved by someone else (GRPO): extra keys, no train state, loadable by evaluate.
    loaded.save(tmp_path / "refined", 10, extra={"refined_from": str(tmp_path / "run")})
    again = planner_by_name(str(tmp_path / "refined"))
    assert (again.plan_batch(inputs) == plans).all() and cls.load_train_state(tmp_path / "refined") is None
    assert json.loads((tmp_path / "refined" / "config.json").read_text())["refined_from"] == str(tmp_path / "run")
    with pytest.raises(ValueError, match="extra may not set the keys \\['step'\\]"):
        loaded.save(tmp_path / "bad", 1, extra={"step": 5})
    other = DiTPlanner if cls is DiffusionDrivePlanner else DiffusionDrivePlanner
    with pytest.raises(CheckpointError, match=f"key 'planner' is '{kind}', not '{other.kind}'"):
        other.from_checkpoint(tmp_path / "run")


def test_base_loader_refuses_a_non_diffusion_checkpoint(tiny_dataset: DatasetStore, tmp_path):
    assert (
        main(
            ["pretrain-policy", "--planner", "ego-mlp", "--data", str(tiny_dataset.root), "--out", str(tmp_path), "--steps", "1", "--quiet"]
        )
        == 0
    )
    with pytest.raises(CheckpointError, match="not a diffusion planner"):
        DiffusionPlanner.from_checkpoint(tmp_path)


@pytest.mark.parametrize("kind", KINDS)
def test_pretrain_policy_then_evaluate_through_the_cli(kind, tiny_dataset: DatasetStore, tmp_path, capsys):
    ckpt = tmp_path / kind
    assert (
        main(
            [
                "pretrain-policy",
                "--planner",
                kind,
                "--data",
                str(tiny_dataset.root),
                "--out",
                str(ckpt),
                "--steps",
                "2",
                "--seed",
                "1",
                "--preset",
                "tiny",
                "--quiet",
            ]
        )
        == 0
    )
    printed = capsys.readouterr().out
    assert f"{kind}: 2 steps (resumed from 0)" in printed and f"wrote checkpoint {ckpt}" in printed
    meta = json.loads((ckpt / "config.json").read_text())
    assert meta["preset"] == "tiny" and meta["training"]["seed"] == 1 and meta["model"]["d_model"] == 64
    assert (
        main(
            [
                "evaluate",
                "--planner",
                str(ckpt),
                "--data",
                str(tiny_dataset.root),
                "--out",
                str(tmp_path / "ev"),
                "--split",
                "val",
                "--quiet",
            ]
        )
        == 0
    )
    result = json.loads((tmp_path / "ev" / "pdm.json").read_text())
    assert result["planner"] == str(ckpt) and len(result["per_scenario"]) == len(tiny_dataset.entries("val"))
    assert result["planner_class"].endswith("DiffusionDrivePlanner" if kind == "diffusion-drive" else "DiTPlanner")
    assert 0.0 <= result["pdms"] <= 1.0


def test_pretrain_policy_option_errors(tiny_dataset: DatasetStore, tmp_path, capsys):
    assert (
        main(
            [
                "pretrain-policy",
                "--planner",
                "ego-mlp",
                "--data",
                str(tiny_dataset.root),
                "--out",
                str(tmp_path),
                "--steps",
                "1",
                "--preset",
                "tiny",
            ]
        )
        == 2
    )
    assert "planner ego-mlp takes no --preset" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["pretrain-policy", "--planner", "dit-ddim", "--data", str(tiny_dataset.root), "--out", str(tmp_path), "--preset", "huge"])
    assert (
        main(["pretrain-policy", "--planner", "dit-ddim", "--data", str(tiny_dataset.root), "--out", str(tmp_path / "z"), "--steps", "0"])
        == 2
    )
    assert "--steps must be at least 1" in capsys.readouterr().err


@pytest.mark.parametrize("cls", [DiffusionDrivePlanner, DiTPlanner])
def test_paper_preset_builds_and_takes_one_step_on_the_cpu(cls):
    config = cls.config_class.preset("paper")
    assert config.grid == OCC3D and config.d_model >= 256
    torch.manual_seed(0)
    planner = cls(config)
    assert parameter_count(planner) > 3_000_000
    obs = Observation(torch.randint(0, 18, (1, *OCC3D.shape)), torch.zeros(1, EGO_STATUS_SIZE), torch.ones(1, dtype=torch.int64), OCC3D)
    expert = torch.zeros(1, 8, 3)
    expert[0, :, 0] = 5.0 * 0.5 * torch.arange(1, 9)
    planner.normalizer.fit(expert, config.range_margin)
    optimizer = pretraining(cls.kind, "paper").make_optimizer(planner.parameters())
    loss = planner.imitation_loss(obs, expert, torch.Generator().manual_seed(0))
    loss.backward()
    optimizer.step()
    assert torch.isfinite(loss)
    assert planner.sample(obs, 2, torch.Generator().manual_seed(0)).trajectories.shape == (1, 2, 8, 3)
