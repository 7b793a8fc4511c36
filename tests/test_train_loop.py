"""The training loop with a toy trainer: exact resume, refusal naming the field, metrics, the DDP context's shards."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import pytest
import torch

from adr1.train.checkpoint import read_config
from adr1.train.distributed import DistributedContext
from adr1.train.loop import apply_update, fit
from adr1.train.metrics import METRICS_FILE
from adr1.train.run import RunMismatchError
from adr1.train.settings import TrainSettings


class Toy:
    """A line fitted to y = 2x by batches drawn from a saved generator, with a noise draw from torch's global one."""

    kind_key, kind, name = "planner", "toy", "toy"

    def __init__(self, width: int = 1) -> None:
        torch.manual_seed(0)
        self.model = torch.nn.Linear(width, 1)
        self.width = width
        self.generators = {"batches": torch.Generator().manual_seed(1)}
        self.x = torch.linspace(-1, 1, 16).view(-1, 1).expand(-1, width)
        self.plotted: list[int] = []

    def parameters(self) -> Any:
        return self.model.parameters()

    def fingerprint(self) -> dict[str, Any]:
        return {"model": {"width": self.width}}

    def begin(self, start: int) -> None:
        self.start = start

    def train_step(self, step: int, optimizer: torch.optim.Optimizer) -> dict[str, Any]:
        idx = torch.randint(16, (4,), generator=self.generators["batches"])
        x = self.x[idx] + 0.01 * torch.randn(4, self.width)
        loss = ((self.model(x) - 2 * x[:, :1]) ** 2).mean()
        norm = apply_update(loss, optimizer, list(self.model.parameters()), grad_clip=10.0)
        return {"loss": float(loss.detach()), "lr": optimizer.param_groups[0]["lr"], "grad_norm": norm}

    def checkpoint_extra(self, step: int, record: dict[str, Any], final: bool) -> dict[str, Any]:
        return {"final": final}

    def postfix(self, record: dict[str, Any]) -> dict[str, str]:
        return {}

    def plot(self, records: Sequence[dict[str, Any]], out: Path) -> None:
        self.plotted.append(len(records))


SETTINGS = TrainSettings(steps=6, batch_size=4, lr=0.1, schedule="warmup", warmup_steps=2, seed=0, checkpoint_every=2)


def _files(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


def test_a_resumed_run_ends_where_an_uninterrupted_one_ends(tmp_path):
    whole = fit(Toy(), tmp_path / "whole", SETTINGS, progress=False)
    assert whole.resumed_from == 0 and whole.step == 6 and [r["step"] for r in whole.records] == [1, 2, 3, 4, 5, 6]
    assert [r["lr"] for r in whole.records] == [0.05, 0.1, 0.1, 0.1, 0.1, 0.1]
    assert whole.config["final"] is True and whole.config["model"] == {"width": 1} and whole.config["planner"] == "toy"
    first = fit(Toy(), tmp_path / "split", SETTINGS, stop=3, progress=False)
    assert first.step == 3 and read_config(tmp_path / "split")["final"] is True  # the stop is a final checkpoint
    toy = Toy()
    rest = fit(toy, tmp_path / "split", SETTINGS, progress=False)
    assert toy.start == 3 and rest.resumed_from == 3 and rest.records == whole.records and toy.plotted == [6]
    assert _files(tmp_path / "split") == _files(tmp_path / "whole")
    lines = (tmp_path / "whole" / METRICS_FILE).read_text().splitlines()
    assert [json.loads(line) for line in lines] == whole.records


def test_a_checkpoint_of_another_fingerprint_or_kind_is_refused(tmp_path):
    fit(Toy(), tmp_path, SETTINGS, stop=1, progress=False)
    with pytest.raises(RunMismatchError, match=r"holds a checkpoint of other settings: field model.width is 1 there, 2 now"):
        fit(Toy(width=2), tmp_path, SETTINGS, progress=False)
    other = Toy()
    other.kind = "other"
    with pytest.raises(RunMismatchError, match="field planner is 'toy' there, 'other' now"):
        fit(other, tmp_path, SETTINGS, progress=False)


def test_the_shards_of_a_batch_cover_it_once():
    assert DistributedContext().shard(5) == range(5)
    shards = [DistributedContext(rank=r, world=2).shard(5) for r in range(2)]
    assert shards == [range(2), range(2, 5)]
    assert DistributedContext().mean({"a": 1.5}, torch.device("cpu")) == {"a": 1.5}
