"""ClipDataset and collate: lengths per filter, item shapes and dtypes, batching."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from torch.utils.data import DataLoader

from adr1.data import ClipDataset, DatasetStore, Failure, collate
from helpers.data_clips import GRID, T, make_clip, make_scenario


@pytest.fixture
def store(tmp_path: Path) -> DatasetStore:
    store = DatasetStore.create(tmp_path / "ds", GRID, "torch", {})
    store.add(make_clip("a"), "train")
    store.add(make_clip("b", failure=Failure("static", 5, (1.0, -2.0))), "train")
    store.add(make_clip("c"), "val")
    store.add(make_scenario("s"), "train")
    return store


def test_lengths(store: DatasetStore) -> None:
    assert len(ClipDataset(store)) == 4
    assert len(ClipDataset(store, split="train")) == 3
    assert len(ClipDataset(store.root, split="train", failure="static")) == 1
    assert len(ClipDataset(store, split="test")) == 0


def test_item_shapes_and_values(store: DatasetStore) -> None:
    item = ClipDataset(store, failure="static")[0]
    assert item["id"] == "b"
    assert item["semantics"].dtype == torch.uint8 and item["semantics"].shape == (T, 8, 8, 4)
    assert item["ego"].dtype == torch.bool and item["valid"].dtype == torch.bool
    assert item["instances"].dtype == torch.int32
    assert item["ego_poses"].dtype == torch.float32 and item["ego_poses"].shape == (T, 3)
    assert item["ego_speed"].shape == (T,) and item["ego_accel"].shape == (T,)
    assert item["command"].item() == 0  # "left" is COMMANDS[0]
    assert item["failure"].item() == 2  # "static" is FAILURE_TYPES[2]
    assert item["failure_frame"].item() == 5
    assert item["failure_target"].tolist() == [1.0, -2.0]
    assert item["history"].item() == 4
    assert item["speed_limit"].item() == pytest.approx(8.33)
    assert item["route"].shape == (3, 2)
    assert item["agents"]["center"].shape == (2 * T, 3) and item["agents"]["cls"].dtype == torch.uint8
    assert int(item["semantics"][0, 0, 6, 1]) == 4 and int(item["semantics"][0, 0, 0, 0]) == 11
    safe = ClipDataset(store, split="val")[0]
    assert safe["failure"].item() == 0 and safe["failure_frame"].item() == -1


def test_collate_through_a_dataloader(store: DatasetStore) -> None:
    loader = DataLoader(ClipDataset(store, split="train"), batch_size=3, collate_fn=collate)
    batch = next(iter(loader))
    assert batch["semantics"].shape == (3, T, 8, 8, 4)
    assert batch["ego_poses"].shape == (3, T, 3)
    assert batch["failure"].tolist() == [0, 2, 0]
    assert batch["id"] == ["a", "b", "s"]
    assert isinstance(batch["route"], list) and len(batch["route"]) == 3
    assert isinstance(batch["agents"], list) and batch["agents"][0]["frame"].shape == (2 * T,)
