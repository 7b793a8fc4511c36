"""DatasetStore: adding, resuming, idempotent re-adds, verification and clear errors."""

from __future__ import annotations

import hashlib
import json
import warnings
from pathlib import Path

import numpy as np
import pytest

from adr1.data import Clip, DatasetStore, Failure, Scenario, StoreError, save_clip
from adr1.occupancy import GridMismatchError, GridSpec
from helpers.data_clips import GRID, make_clip, make_scenario

CONFIG = {"seed": 3, "preset": "test"}


def _store(tmp_path: Path) -> DatasetStore:
    return DatasetStore.create(tmp_path / "ds", GRID, "unit", CONFIG)


def _manifest_lines(store: DatasetStore) -> list[dict]:
    return [json.loads(line) for line in (store.root / "manifest.jsonl").read_text().splitlines()]


def test_create_add_and_query(tmp_path: Path) -> None:
    store = _store(tmp_path)
    store.add(make_clip("a"), "train", extra={"log": "log-1"})
    store.add(make_clip("b", failure=Failure("offroad", 6, (3.0, 3.0))), "train")
    store.add(make_clip("c"), "val")
    store.add(make_scenario("s"), "test")
    assert store.splits() == {"train": 2, "val": 1, "test": 1}
    assert [e["id"] for e in store.entries(split="train")] == ["a", "b"]
    assert [e["id"] for e in store.entries(failure="offroad")] == ["b"]
    assert [e["id"] for e in store.entries(split="train", failure="none")] == ["a"]
    assert store.has("a") and not store.has("zzz")
    lines = _manifest_lines(store)
    assert [line["id"] for line in lines] == ["a", "b", "c", "s"]
    first = lines[0]
    assert first["file"] == "clips/a.npz" and first["kind"] == "clip" and first["log"] == "log-1"
    assert first["split"] == "train" and first["source"] == "test" and first["failure"] == "none"
    assert first["tags"] == ["town", "night"]
    assert first["sha256"] == hashlib.sha256((store.root / "clips/a.npz").read_bytes()).hexdigest()
    assert lines[3]["file"] == "scenarios/s.npz" and lines[3]["kind"] == "scenario"
    assert isinstance(store.load("a"), Clip) and isinstance(store.load("s"), Scenario)
    assert store.load("b").failure == Failure("offroad", 6, (3.0, 3.0))
    assert store.load_clip("s").id == "s"
    assert store.load_scenario("s").clip.id == "s"
    with pytest.raises(StoreError, match=r"item 'a' is a clip, not a scenario"):
        store.load_scenario("a")
    assert store.verify() == []
    info = json.loads((store.root / "dataset.json").read_text())
    assert info["schema_version"] == 1 and info["name"] == "unit" and info["config"] == CONFIG
    assert GridSpec.from_dict(info["grid"]) == GRID


def test_reopen_and_idempotent_re_add(tmp_path: Path) -> None:
    store = _store(tmp_path)
    store.add(make_clip("a"), "train")
    before = (store.root / "clips/a.npz").stat().st_mtime_ns
    again = DatasetStore.create(tmp_path / "ds", GRID, "unit", CONFIG)  # a resumed run
    assert again.has("a")
    entry = again.add(make_clip("a"), "val")  # skipped: already stored
    assert entry["split"] == "train"
    again.add(make_clip("b"), "train")
    assert len(_manifest_lines(again)) == 2
    assert (store.root / "clips/a.npz").stat().st_mtime_ns == before
    assert DatasetStore.open(tmp_path / "ds").splits() == {"train": 2, "val": 0, "test": 0}
    with pytest.warns(UserWarning, match="different name or config"):
        kept = DatasetStore.create(tmp_path / "ds", GRID, "unit", {"seed": 4})
    assert kept.config == CONFIG


def test_orphan_file_from_an_interrupted_add_is_rewritten(tmp_path: Path) -> None:
    store = _store(tmp_path)
    store.add(make_clip("a"), "train")
    orphan = store.root / "clips/b.npz"
    orphan.write_bytes(b"half a file")  # crashed after writing, before the manifest line
    store = DatasetStore.open(store.root, writable=True)
    assert not store.has("b")
    store.add(make_clip("b"), "train")
    assert store.verify() == []
    assert store.load("b").id == "b"


def test_truncated_last_manifest_line_is_dropped(tmp_path: Path) -> None:
    store = _store(tmp_path)
    store.add(make_clip("a"), "train")
    store.add(make_clip("b"), "train")
    manifest = store.root / "manifest.jsonl"
    data = manifest.read_bytes()
    cut = data[: data.rindex(b"\n", 0, len(data) - 1) + 1 + 25]  # line 2 cut after 25 bytes
    manifest.write_bytes(cut)
    with pytest.warns(UserWarning, match=r"manifest\.jsonl: dropping a partial last line \(line 2"):
        store = DatasetStore.open(store.root, writable=True)
    assert [e["id"] for e in store.entries()] == ["a"]
    store.add(make_clip("b"), "train")  # the resumed run adds it again
    store.add(make_clip("c"), "val")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        reopened = DatasetStore.open(store.root)
    assert [e["id"] for e in reopened.entries()] == ["a", "b", "c"]
    assert reopened.verify() == []


def test_malformed_manifest_line_names_the_line(tmp_path: Path) -> None:
    store = _store(tmp_path)
    store.add(make_clip("a"), "train")
    store.add(make_clip("b"), "train")
    manifest = store.root / "manifest.jsonl"
    lines = manifest.read_text().splitlines()
    manifest.write_text(lines[0] + "\n{not json\n" + lines[1] + "\n")
    with pytest.raises(StoreError, match=r"manifest\.jsonl line 2: not valid JSON"):
        DatasetStore.open(store.root)
    entry = json.loads(lines[1])
    del entry["sha256"]
    manifest.write_text(lines[0] + "\n" + json.dumps(entry) + "\n")
    with pytest.raises(StoreError, match=r"line 2: missing keys \['sha256'\]"):
        DatasetStore.open(store.root)
    manifest.write_text(lines[0] + "\n" + lines[0] + "\n")
    with pytest.raises(StoreError, match="line 2: id 'a' already listed on line 1"):
        DatasetStore.open(store.root)
    entry = json.loads(lines[1]) | {"split": "dev"}
    manifest.write_text(json.dumps(entry) + "\n")
    with pytest.raises(StoreError, match=r"line 1: key 'split' must be one of"):
        DatasetStore.open(store.root)


def test_verify_detects_tampered_and_missing_files(tmp_path: Path) -> None:
    store = _store(tmp_path)
    for name in "abc":
        store.add(make_clip(name), "train")
    path = store.root / "clips/b.npz"
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))
    (store.root / "clips/c.npz").unlink()
    problems = store.verify()
    assert len(problems) == 2
    assert "b:" in problems[0] and "sha256" in problems[0]
    assert "c:" in problems[1] and "missing" in problems[1]


def test_grid_mismatch(tmp_path: Path) -> None:
    store = _store(tmp_path)
    other = GridSpec(shape=(8, 8, 4), voxel=(0.5, 0.5, 0.5), range_min=(-2.0, -2.0, -1.0))
    with pytest.raises(GridMismatchError, match=r"clip 'x'.*does not match"):
        store.add(make_clip("x", grid=other), "train")
    assert not (store.root / "clips/x.npz").exists() and not store.has("x")
    with pytest.raises(GridMismatchError, match=r"dataset\.json"):
        DatasetStore.create(tmp_path / "ds", other, "unit", CONFIG)


def test_open_errors(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match=r"dataset\.json"):
        DatasetStore.open(tmp_path / "none")
    store = _store(tmp_path)
    info = json.loads((store.root / "dataset.json").read_text())
    (store.root / "dataset.json").write_text(json.dumps(info | {"schema_version": 7}))
    with pytest.raises(StoreError, match=r"dataset\.json: unknown schema_version 7"):
        DatasetStore.open(store.root)
    (store.root / "dataset.json").write_text("{")
    with pytest.raises(StoreError, match=r"dataset\.json: not valid JSON"):
        DatasetStore.open(store.root)
    (tmp_path / "busy").mkdir()
    (tmp_path / "busy" / "notes.txt").write_text("mine")
    with pytest.raises(StoreError, match="refusing"):
        DatasetStore.create(tmp_path / "busy", GRID, "unit", CONFIG)


def test_add_argument_errors(tmp_path: Path) -> None:
    store = _store(tmp_path)
    with pytest.raises(ValueError, match="split 'dev'"):
        store.add(make_clip("a"), "dev")
    with pytest.raises(ValueError, match="file name"):
        store.add(make_clip("../evil"), "train")
    with pytest.raises(ValueError, match="reserved"):
        store.add(make_clip("a"), "train", extra={"sha256": "x"})
    bad = make_clip("bad")
    bad.ego_poses[:] = np.nan
    with pytest.raises(ValueError, match="ego_poses"):
        store.add(bad, "train")
    assert _manifest_lines(store) == [] and not (store.root / "clips/bad.npz").exists()


def test_load_checks_the_grid_of_the_file(tmp_path: Path) -> None:
    store = _store(tmp_path)
    store.add(make_clip("a"), "train")
    other = GridSpec(shape=(8, 8, 4), voxel=(2.0, 2.0, 2.0), range_min=(-8.0, -8.0, -1.0))
    digest = save_clip(store.root / "clips/a.npz", make_clip("a", grid=other))  # replaced behind the store's back
    with pytest.raises(StoreError, match=r"clips/a\.npz: does not match its sha256"):
        store.load("a")
    manifest = store.root / "manifest.jsonl"
    manifest.write_text(json.dumps(_manifest_lines(store)[0] | {"sha256": digest}) + "\n")  # ... and its manifest line too
    with pytest.raises(GridMismatchError, match=r"clips/a\.npz"):
        DatasetStore.open(store.root).load("a")


def test_summary_update_is_persisted(tmp_path: Path) -> None:
    store = _store(tmp_path)
    store.update_summary({"clips": 3})
    store.update_summary({"failures": {"offroad": 1}})
    reopened = DatasetStore.open(store.root)
    assert reopened.summary == {"clips": 3, "failures": {"offroad": 1}}
    assert reopened.config == CONFIG and reopened.name == "unit" and reopened.grid == GRID
    assert sorted(p.name for p in store.root.iterdir()) == [".writer.lock", "dataset.json", "manifest.jsonl"]
