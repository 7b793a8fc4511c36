"""The ``adr1 import-occ3d`` / ``adr1 export-occ3d`` commands end to end on a small Occ3D root."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

from adr1.cli import main
from adr1.data import DatasetStore
from adr1.occ3d.layout import read_annotations
from helpers.occ3d import occ3d_root, straight_poses


def test_import_then_export(tmp_path: Path, capsys: pytest.CaptureFixture[str], occ3d_sample: Path) -> None:
    root = occ3d_root(tmp_path / "occ3d", {"scene-0103": (straight_poses(10), "val")}, occ3d_sample)
    assert (
        main(
            [
                "import-occ3d",
                "--root",
                str(root),
                "--out",
                str(tmp_path / "store"),
                "--preset",
                "tiny",
                "--test-fraction",
                "1.0",
                "--workers",
                "1",
                "--quiet",
            ]
        )
        == 0
    )
    out = capsys.readouterr().out
    assert "1 clips (1 new" in out and "splits: train 0, val 0, test 1" in out and out.rstrip().endswith(f"wrote {tmp_path / 'store'}")
    store = DatasetStore.open(tmp_path / "store")
    assert store.grid.name == "tiny" and store.config["test_fraction"] == 1.0
    assert main(["export-occ3d", "--data", str(tmp_path / "store"), "--out", str(tmp_path / "again"), "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "1 scenes, 10 frames from 1 clips" in out and out.rstrip().endswith(f"wrote {tmp_path / 'again'}")
    assert read_annotations(tmp_path / "again").scenes["scene-0103"].split == "test"


def test_errors_exit_2_naming_the_problem(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "annotations.json").write_text('{"train_split": []}')
    assert main(["import-occ3d", "--root", str(tmp_path / "bad"), "--out", str(tmp_path / "store")]) == 2
    assert "annotations.json: missing field 'scene_infos'" in capsys.readouterr().err
    assert main(["export-occ3d", "--data", str(tmp_path / "nothing"), "--out", str(tmp_path / "o")]) == 2
    assert "not a dataset store" in capsys.readouterr().err


@pytest.mark.skipif(importlib.util.find_spec("nuscenes") is not None, reason="nuscenes-devkit is installed here")
def test_nuscenes_without_the_extra(tmp_path: Path, capsys: pytest.CaptureFixture[str], occ3d_sample: Path) -> None:
    root = occ3d_root(tmp_path / "occ3d", {"scene-0001": (straight_poses(10), "train")}, occ3d_sample)
    code = main(["import-occ3d", "--root", str(root), "--out", str(tmp_path / "store"), "--nuscenes", str(tmp_path / "nusc")])
    assert code == 2 and "pip install 'adr1[nuscenes]'" in capsys.readouterr().err
    assert not (tmp_path / "store").exists()
