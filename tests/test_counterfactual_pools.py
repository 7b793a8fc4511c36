"""``adr1 synthesize`` on the procedural fixture: both stores, summaries, disjoint logs, resume, errors."""

from __future__ import annotations

import contextlib
import io
import json
import shutil
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest

from adr1.cli import main
from adr1.counterfactual import FAILURE_MODES, SynthesisConfig, failure_frames, judge, synthesize
from adr1.counterfactual.gallery import future_gif, gallery_figure, pool_examples
from adr1.data import DatasetStore, StoreError
from adr1.data.store_lock import LOCK_FILE
from adr1.occupancy import GridMismatchError
from adr1.viz import save_figure_png

TRAIN, RFB = 6, 2


@pytest.fixture(scope="module")
def pools(tiny_dataset, tmp_path_factory):
    """The CLI run: 6 training clips (2 / 2 / 2) and 2 RFB clips (quota 1 dynamic, 1 static) from the fixture."""
    out = tmp_path_factory.mktemp("cf_pools")
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = main(
            [
                "synthesize",
                "--data",
                str(tiny_dataset.root),
                "--out",
                str(out),
                "--train-clips",
                str(TRAIN),
                "--rfb-clips",
                str(RFB),
                "--seed",
                "3",
                "--quiet",
            ]
        )
    assert code == 0
    return out, buf.getvalue()


def test_cli_writes_both_stores_with_summaries(pools) -> None:
    out, printed = pools
    train, rfb = DatasetStore.open(out / "train"), DatasetStore.open(out / "rfb")
    assert train.verify() == [] and rfb.verify() == []
    s = train.summary
    assert s["accepted"] == {"dynamic": 2, "static": 2, "offroad": 2} and s["accepted_total"] == TRAIN
    assert s["mix"] == pytest.approx({"dynamic": 1 / 3, "static": 1 / 3, "offroad": 1 / 3}, abs=1e-3)
    assert set(s["rejected"]) == {"no_target", "limits", "leaves_grid", "not_reached", "wrong_failure_first"}
    assert s["candidates_tried"] >= TRAIN and "step_share" not in s and "seconds" not in s  # one run's timings are printed, not stored
    assert "time share: load" in printed
    assert len(train.entries()) == TRAIN and train.splits()["train"] == TRAIN
    assert [e for e in train.entries() if e["failure"] == "none"] == []
    assert "pool train" in printed and "pool rfb" in printed and "rejected candidates" in printed
    assert f"wrote {out / 'train'}, {out / 'rfb'}" in printed
    assert rfb.summary["accepted_total"] >= 1
    assert train.config["settings"]["seed"] == 3


def test_rfb_holds_failures_and_their_safe_sources(pools, tiny_dataset) -> None:
    out, _ = pools
    rfb = DatasetStore.open(out / "rfb")
    failures = [e for e in rfb.entries() if e["failure"] != "none"]
    safe = {e["id"] for e in rfb.entries(failure="none")}
    assert failures and {e["source_id"] for e in failures} == safe
    for entry in rfb.entries(failure="none"):
        assert failure_frames(rfb.load_clip(entry["id"]), SynthesisConfig().offroad_threshold).safe
        assert entry["split"] in ("val", "test") and entry["role"] == "safe"
    s = rfb.summary
    # The fixture's only held-out log (an intersection with a slow ego) offers no static penetration.
    assert s["accepted_total"] + sum(s["shortfall"].values()) == RFB
    assert s["safe_clips"] == len(safe)


def test_pools_come_from_disjoint_logs(pools, tiny_dataset) -> None:
    out, _ = pools
    logs = {e["id"]: e["log"] for e in tiny_dataset.entries()}
    split_of = {e["log"]: e["split"] for e in tiny_dataset.entries()}
    train_logs = {e["log"] for e in DatasetStore.open(out / "train").entries()}
    rfb_logs = {e["log"] for e in DatasetStore.open(out / "rfb").entries()}
    assert train_logs and rfb_logs and not train_logs & rfb_logs
    assert {split_of[log] for log in train_logs} == {"train"}
    assert {split_of[log] for log in rfb_logs} <= {"val", "test"}
    for e in DatasetStore.open(out / "train").entries():
        assert logs[e["source_id"]] == e["log"]


def test_every_stored_failure_verifies(pools) -> None:
    out, _ = pools
    for pool in ("train", "rfb"):
        store = DatasetStore.open(out / pool)
        for entry in store.entries():
            clip = store.load_clip(entry["id"])
            if clip.failure is None:
                continue
            frames = failure_frames(clip, SynthesisConfig().offroad_threshold)
            assert frames.of(clip.failure.type) == clip.failure.frame and judge(clip.failure.type, frames) is None
            assert entry["failure"] == clip.failure.type and "counterfactual" in entry["tags"]


def _files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file() and p.name != LOCK_FILE}


def test_same_seed_same_bytes_and_resume(tiny_dataset, tmp_path) -> None:
    a, b = tmp_path / "a", tmp_path / "b"
    synthesize(tiny_dataset.root, a, train_clips=3, rfb_clips=0, seed=9, progress=False)
    synthesize(tiny_dataset.root, b, train_clips=3, rfb_clips=0, seed=9, progress=False)
    assert _files(a / "train") == _files(b / "train") and len(_files(a / "train")) == 5  # 3 clips, manifest, dataset.json
    # Interrupt: lose the last manifest line and its file, then rerun with the same arguments.
    manifest = b / "train" / "manifest.jsonl"
    lines = manifest.read_text().splitlines(keepends=True)
    last = json.loads(lines[-1])
    manifest.write_text("".join(lines[:-1]))
    (b / "train" / last["file"]).unlink()
    summary = synthesize(tiny_dataset.root, b, train_clips=3, rfb_clips=0, seed=9, progress=False)["train"]
    assert _files(a / "train") == _files(b / "train")
    assert summary["new_clips"] == 1
    assert summary["rejected"] == DatasetStore.open(a / "train").summary["rejected"]
    with pytest.raises(StoreError, match="different settings"):
        synthesize(tiny_dataset.root, b, train_clips=3, rfb_clips=0, seed=10, progress=False)


def test_clear_errors(tiny_dataset, tmp_path, capsys) -> None:
    empty = DatasetStore.create(tmp_path / "empty", tiny_dataset.grid, "empty")
    with pytest.raises(StoreError, match="holds no clips"):
        synthesize(empty.root, tmp_path / "o1", progress=False)
    with pytest.raises(GridMismatchError, match="occ3d"):
        synthesize(tiny_dataset.root, tmp_path / "o2", train_clips=1, rfb_clips=0, preset="occ3d", progress=False)
    train_only = tmp_path / "train_only"
    shutil.copytree(tiny_dataset.root, train_only)
    kept = [line for line in (train_only / "manifest.jsonl").read_text().splitlines() if json.loads(line)["split"] == "train"]
    (train_only / "manifest.jsonl").write_text("\n".join(kept) + "\n")
    with pytest.raises(StoreError, match="no safe clips in splits"):
        synthesize(train_only, tmp_path / "o3", train_clips=1, rfb_clips=1, splits={"train": ("train",), "rfb": ("test",)}, progress=False)
    with pytest.raises(ValueError, match="sum to 1"):
        synthesize(tiny_dataset.root, tmp_path / "o4", mix=(0.5, 0.5, 0.5), progress=False)
    assert main(["synthesize", "--data", str(tmp_path / "missing"), "--out", str(tmp_path / "o5"), "--quiet"]) == 2
    assert "not a dataset store" in capsys.readouterr().err
    # A log in both the training and the held-out splits breaks disjointness.
    mixed = tmp_path / "mixed"
    shutil.copytree(tiny_dataset.root, mixed)
    lines = (mixed / "manifest.jsonl").read_text().splitlines()
    first_train = next(i for i, line in enumerate(lines) if json.loads(line)["split"] == "train")
    entry = json.loads(lines[first_train])
    entry["split"] = "val"
    lines[first_train] = json.dumps(entry)
    (mixed / "manifest.jsonl").write_text("\n".join(lines) + "\n")
    with pytest.raises(StoreError, match="appear in both"):
        synthesize(mixed, tmp_path / "o6", train_clips=1, rfb_clips=1, progress=False)


def test_gallery_figure(pools, tiny_dataset, tmp_path) -> None:
    out, _ = pools
    train = DatasetStore.open(out / "train")
    examples = pool_examples(train, tiny_dataset, "dynamic", 2)
    assert len(examples) == 2 and all(cf.failure.type == "dynamic" for cf, _ in examples)
    path = save_figure_png(gallery_figure(examples, "dynamic", columns=2), tmp_path / "dynamic.png")
    image = iio.imread(path)
    assert image.shape[0] > 300 and image.shape[1] > 600 and image[..., :3].std() > 10
    assert {mode for mode in FAILURE_MODES if pool_examples(train, tiny_dataset, mode, 1)} == set(FAILURE_MODES)
    gif = future_gif(*examples[0], tmp_path / "dynamic.gif")
    frames = iio.imread(gif, index=None)
    assert frames.shape[0] == 1 + examples[0][0].future and gif.stat().st_size < 500_000
    assert not np.array_equal(frames[0], frames[-1])
