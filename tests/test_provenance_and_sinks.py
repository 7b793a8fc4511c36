"""adr1.provenance in checkpoints, and the optional TensorBoard sink of adr1.train.metrics."""

from __future__ import annotations

import importlib.util
import json
import re
from pathlib import Path

import pytest
import torch

import adr1
from adr1.provenance import provenance
from adr1.train.checkpoint import save_checkpoint
from adr1.train.metrics import METRICS_FILE, TENSORBOARD_DIR, TENSORBOARD_ENV, TensorBoardMissingError, append_metrics

HAS_TENSORBOARD = importlib.util.find_spec("tensorboard") is not None


def test_provenance_names_the_code_the_versions_and_the_device() -> None:
    p = provenance()
    assert set(p) == {"git_commit", "git_dirty", "adr1", "python", "torch", "numpy", "device", "platform"}
    assert p["adr1"] == adr1.__version__ and p["torch"].startswith(torch.__version__.split("+")[0])
    assert p["git_commit"] is None or re.fullmatch(r"[0-9a-f]{40}", p["git_commit"])
    assert (p["git_dirty"] is None) == (p["git_commit"] is None)
    assert p["device"].startswith(("cpu: ", "cuda: "))


def test_every_checkpoint_config_holds_the_provenance(tmp_path: Path) -> None:
    save_checkpoint(tmp_path, {"planner": "test", "step": 1}, {"w": torch.zeros(2)})
    config = json.loads((tmp_path / "config.json").read_text())
    assert config["provenance"] == json.loads(json.dumps(provenance()))


def test_the_tensorboard_sink_is_off_by_default(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(TENSORBOARD_ENV, raising=False)
    append_metrics(tmp_path, {"step": 1, "loss": 0.5})
    assert [p.name for p in tmp_path.iterdir()] == [METRICS_FILE]


@pytest.mark.skipif(HAS_TENSORBOARD, reason="the tensorboard package is installed")
def test_the_tensorboard_sink_without_the_package_is_one_clear_error(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(TENSORBOARD_ENV, "1")
    with pytest.raises(TensorBoardMissingError, match=r"pip install 'adr1\[tensorboard\]'"):
        append_metrics(tmp_path, {"step": 1, "loss": 0.5})
    assert json.loads((tmp_path / METRICS_FILE).read_text()) == {"step": 1, "loss": 0.5}  # the log itself is written first


@pytest.mark.skipif(not HAS_TENSORBOARD, reason="needs the tensorboard package (pip install 'adr1[tensorboard]')")
def test_the_tensorboard_sink_writes_every_numeric_value_as_a_scalar(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    monkeypatch.setenv(TENSORBOARD_ENV, "1")
    append_metrics(tmp_path, {"step": 1, "loss": 0.5, "name": "x", "done": True})
    append_metrics(tmp_path, {"step": 2, "loss": 0.25})
    events = EventAccumulator(str(tmp_path / TENSORBOARD_DIR))
    events.Reload()
    assert events.Tags()["scalars"] == ["loss"]
    assert [(e.step, e.value) for e in events.Scalars("loss")] == [(1, 0.5), (2, 0.25)]
