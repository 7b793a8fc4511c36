"""`adr1 generate`: determinism, resumption, manifest integrity, splits and clip contents."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

from adr1.cli import main
from adr1.data.clip import FUTURE, HISTORY
from adr1.data.store import DatasetStore
from adr1.occupancy import DYNAMIC, TINY
from adr1.world.generate import TEST_STRIDE, expected_ids, generate, log_name, log_split
from adr1.world.long_tail import FAMILIES
from adr1.world.simulate import WorldConfig, build_log

FAST = WorldConfig(duration=8.0)


def _digest(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(root.rglob("*.npz"))} | {
        "manifest": hashlib.sha256((root / "manifest.jsonl").read_bytes()).hexdigest()
    }


def test_same_seed_gives_identical_bytes_whatever_the_worker_count(tmp_path: Path) -> None:
    generate(tmp_path / "a", "tiny", logs=2, seed=5, workers=1, config=FAST, progress=False)
    generate(tmp_path / "b", "tiny", logs=2, seed=5, workers=2, config=FAST, progress=False)
    assert _digest(tmp_path / "a") == _digest(tmp_path / "b")
    generate(tmp_path / "c", "tiny", logs=2, seed=6, workers=1, config=FAST, progress=False)
    assert _digest(tmp_path / "a") != _digest(tmp_path / "c")


def test_interrupted_run_resumes_to_the_same_dataset(tmp_path: Path) -> None:
    full = tmp_path / "full"
    generate(full, "tiny", logs=2, seed=8, workers=1, config=FAST, progress=False)
    part = tmp_path / "part"
    generate(part, "tiny", logs=1, seed=8, workers=1, config=FAST, progress=False)
    lines = (part / "manifest.jsonl").read_text().splitlines(keepends=True)
    (part / "manifest.jsonl").write_text("".join(lines[:-1]) + lines[-1][:17])  # a crash mid-append
    with pytest.warns(UserWarning, match="dropping a partial last line"):
        summary = generate(part, "tiny", logs=2, seed=8, workers=1, config=FAST, progress=False)
    assert summary["new_logs"] == 2
    assert _digest(part) == _digest(full)
    again = generate(part, "tiny", logs=2, seed=8, workers=1, config=FAST, progress=False)
    assert again["new_logs"] == 0 and again["new_clips"] == 0


def test_manifest_integrity_and_splits_per_log(tiny_dataset: DatasetStore) -> None:
    assert tiny_dataset.verify() == []
    entries = tiny_dataset.entries()
    config = WorldConfig(long_tail_rate=1.0)
    assert [e["id"] for e in entries] == [x for i in range(3) for x in expected_ids(log_name(11, i), config, 4)]
    for e in entries:
        assert {"id", "split", "source", "failure", "file", "sha256", "log"} <= set(e)
        assert e["failure"] == "none" and e["source"] == "procedural" and e["kind"] == "scenario"
        assert e["split"] == log_split(11, int(e["log"].split("log")[1]))
    by_log: dict[str, set[str]] = {}
    for e in entries:
        by_log.setdefault(e["log"], set()).add(e["split"])
    assert all(len(s) == 1 for s in by_log.values())
    info = json.loads((tiny_dataset.root / "dataset.json").read_text())
    assert info["grid"]["shape"] == [100, 100, 8] and info["summary"]["clips"] == len(entries)
    assert info["summary"]["logs"] == 3 and sum(info["summary"]["topologies"].values()) == 3
    assert "seconds" not in info["summary"]


def test_clip_contents_follow_the_conventions(tiny_dataset: DatasetStore) -> None:
    for e in tiny_dataset.entries()[:8]:
        sc = tiny_dataset.load(e["id"])
        clip = sc.clip
        assert clip.semantics.shape == (HISTORY + FUTURE, *TINY.shape)
        np.testing.assert_allclose(clip.ego_poses[HISTORY - 1], 0.0, atol=1e-5)
        assert clip.valid.all()
        np.testing.assert_allclose(sc.expert_trajectory[:2, :2], clip.ego_poses[HISTORY : HISTORY + 2, :2], atol=1e-4)
        lateral = sc.expert_trajectory[-1, 1]
        assert clip.command == ("left" if lateral > 2 else "right" if lateral < -2 else "straight")
        assert sc.drivable.contains(__import__("shapely").Point(0.0, 0.0))
        for t in range(clip.num_frames):
            rows = clip.agents.at_frame(t)
            for aid, cls, c in zip(rows.id, rows.cls, rows.center):
                inside = abs(c[0]) < 38 and abs(c[1]) < 38
                if inside and int(cls) in DYNAMIC:
                    voxels = clip.instances[t] == aid
                    assert voxels.any(), f"{clip.id}: agent {aid} frame {t} has no voxels"
                    assert np.all(clip.semantics[t][voxels] == cls)
        assert set(np.unique(clip.instances)) - {0} <= set(clip.agents.id.tolist())
        assert sc.agent_futures.frame.max() <= 40


def test_every_run_of_three_logs_has_all_splits_and_extending_keeps_them() -> None:
    for seed in range(20):
        splits = [log_split(seed, i) for i in range(30)]
        for block in range(3):
            part = splits[10 * block : 10 * block + 10]
            assert part.count("train") == 8 and part.count("val") == 1 and part.count("test") == 1
        assert {"train", "val", "test"} == set(splits[:3])


def test_a_rerun_with_other_settings_is_refused(tmp_path: Path) -> None:
    generate(tmp_path, "tiny", logs=1, seed=1, workers=1, config=FAST, progress=False)
    with pytest.raises(ValueError, match=r"other settings.*seed"):
        generate(tmp_path, "tiny", logs=1, seed=2, workers=1, config=FAST, progress=False)
    with pytest.raises(ValueError, match=r"other settings.*world"):
        generate(tmp_path, "tiny", logs=1, seed=1, workers=1, config=WorldConfig(duration=9.0), progress=False)
    more = generate(tmp_path, "tiny", logs=2, seed=1, workers=1, config=FAST, progress=False)
    assert more["new_logs"] == 1 and more["logs"] == 2


def test_expected_ids_match_the_windows_of_any_duration(tmp_path: Path) -> None:
    config = WorldConfig(duration=10.3)
    first = generate(tmp_path, "tiny", logs=1, seed=3, workers=1, stride=3, config=config, progress=False)
    assert first["clips"] == len(expected_ids(log_name(3, 0), config, TEST_STRIDE if log_split(3, 0) == "test" else 3)) > 0
    again = generate(tmp_path, "tiny", logs=1, seed=3, workers=1, stride=3, config=config, progress=False)
    assert again["new_logs"] == 0 and again["new_clips"] == 0


def test_held_out_test_logs_have_windows_that_share_no_keyframe(tmp_path: Path) -> None:
    config = WorldConfig(duration=14.5)  # keyframes 0..29: test anchors 3 and 15 (windows 0..11 and 12..23)
    generate(tmp_path, "tiny", logs=1, seed=4, workers=1, config=config, progress=False, test_logs=1)
    more = generate(tmp_path, "tiny", logs=1, seed=4, workers=1, config=config, progress=False, test_logs=2)
    assert more["new_logs"] == 1 and more["logs"] == 3
    store = DatasetStore.open(tmp_path)
    held_out = [e for e in store.entries("test") if "-test" in e["log"]]
    assert [e["id"] for e in held_out] == ["s4-test00000-k003", "s4-test00000-k015", "s4-test00001-k003", "s4-test00001-k015"]
    assert more["logs_per_split"]["test"] == 2 + (log_split(4, 0) == "test")
    with pytest.raises(ValueError, match="--test-logs must be at least 0"):
        generate(tmp_path, "tiny", logs=1, seed=4, config=config, progress=False, test_logs=-1)


def test_long_tail_rate_controls_the_families() -> None:
    none = [build_log(s, WorldConfig(long_tail_rate=0.0))[5] for s in range(6)]
    assert all(f == [] for f in none)
    always = [build_log(s, WorldConfig(long_tail_rate=1.0))[5] for s in range(6)]
    assert all(len(f) == 1 and f[0] in FAMILIES for f in always)


@pytest.mark.parametrize("family", FAMILIES)
def test_every_family_can_be_placed(family: str) -> None:
    config = WorldConfig(long_tail_rate=1.0, families=(family,))
    assert any(build_log(s, config)[5] == [family] for s in range(40)), f"no seed in 0..39 could host {family}"


def test_generate_cli_prints_a_summary(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "ds"
    assert main(["generate", "--preset", "tiny", "--logs", "1", "--seed", "2", "--out", str(out), "--duration", "8", "--quiet"]) == 0
    text = capsys.readouterr().out
    assert "windows" in text and "splits:" in text and "driveable_surface" in text and f"wrote {out}" in text
    with pytest.raises(SystemExit) as exited:  # a usage error: argparse exits
        main(["generate", "--preset", "tiny", "--logs", "0", "--out", str(out)])
    assert exited.value.code == 2


def test_generate_refuses_a_store_of_another_grid(tmp_path: Path) -> None:
    generate(tmp_path, "tiny", logs=1, seed=1, workers=1, config=FAST, progress=False)
    with pytest.raises(ValueError, match="grid"):
        generate(tmp_path, "occ3d", logs=1, seed=1, workers=1, config=FAST, progress=False)
