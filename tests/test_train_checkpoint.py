"""The one checkpoint format: round trip of weights, optimiser moments and generators; the commit point."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from adr1.errors import Adr1Error
from adr1.train import checkpoint
from adr1.train.checkpoint import (
    MODEL,
    TRAIN_STATE,
    CheckpointError,
    load_tensors,
    optimizer_tensors,
    read_config,
    restore_optimizer,
    restore_rng,
    rng_tensors,
    save_checkpoint,
)


def _stepped(lr: float = 0.1) -> tuple[torch.nn.Linear, torch.optim.Optimizer]:
    torch.manual_seed(0)
    model = torch.nn.Linear(3, 2)
    optimizer = torch.optim.AdamW(model.parameters(), lr=lr)
    model(torch.ones(1, 3)).sum().backward()
    optimizer.step()
    return model, optimizer


def test_weights_moments_and_generators_round_trip(tmp_path):
    model, optimizer = _stepped()
    batches = torch.Generator().manual_seed(5)
    torch.manual_seed(9)
    state = {**optimizer_tensors(optimizer), **rng_tensors({"batches": batches})}
    assert {"optim.0.exp_avg", "optim.1.exp_avg_sq", "optim.0.step", "rng.torch", "rng.batches"} <= set(state)
    save_checkpoint(tmp_path, {"planner": "toy", "step": 1}, model.state_dict(), state)
    expected_global, expected_batches = torch.rand(3), torch.rand(3, generator=batches)

    config = read_config(tmp_path)
    assert config["step"] == 1 and config["files"] == {MODEL: "model-000001.safetensors", TRAIN_STATE: "train_state-000001.safetensors"}
    fresh = torch.nn.Linear(3, 2)
    fresh.load_state_dict(load_tensors(tmp_path, config, MODEL))
    assert all(torch.equal(a, b) for a, b in zip(fresh.state_dict().values(), model.state_dict().values()))
    other = torch.optim.AdamW(fresh.parameters(), lr=0.1)
    tensors = load_tensors(tmp_path, config, TRAIN_STATE)
    restore_optimizer(other, tensors)
    for slot in ("exp_avg", "exp_avg_sq", "step"):
        assert torch.equal(other.state_dict()["state"][0][slot], optimizer.state_dict()["state"][0][slot])
    again = torch.Generator()
    torch.manual_seed(123)
    restore_rng(tensors, {"batches": again}, "here")
    assert torch.equal(torch.rand(3), expected_global) and torch.equal(torch.rand(3, generator=again), expected_batches)


def test_a_train_state_without_a_generator_is_refused(tmp_path):
    with pytest.raises(CheckpointError, match=r"here: holds no state of the generators \['noise'\]") as caught:
        restore_rng(rng_tensors({}), {"noise": torch.Generator()}, "here")
    assert isinstance(caught.value, Adr1Error) and isinstance(caught.value, ValueError)


def test_a_save_killed_before_its_commit_leaves_the_previous_checkpoint(tmp_path, monkeypatch):
    save_checkpoint(tmp_path, {"planner": "toy", "step": 1}, {"w": torch.zeros(2)}, {"rng.torch": torch.get_rng_state()})
    real_write = checkpoint.atomic_write_bytes

    def killed_at_commit(path, data):
        if Path(path).name == "config.json":
            raise KeyboardInterrupt("killed")
        real_write(path, data)

    monkeypatch.setattr(checkpoint, "atomic_write_bytes", killed_at_commit)
    with pytest.raises(KeyboardInterrupt):
        save_checkpoint(tmp_path, {"planner": "toy", "step": 2}, {"w": torch.ones(2)}, {"rng.torch": torch.get_rng_state()})
    monkeypatch.undo()
    assert (tmp_path / "model-000002.safetensors").is_file()  # written, but not committed
    config = read_config(tmp_path)
    assert config["step"] == 1 and torch.equal(load_tensors(tmp_path, config, MODEL)["w"], torch.zeros(2))
    save_checkpoint(tmp_path, {"planner": "toy", "step": 3}, {"w": torch.full((2,), 3.0)})
    assert sorted(p.name for p in tmp_path.iterdir()) == ["config.json", "model-000003.safetensors"]
