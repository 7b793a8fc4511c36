"""annotations.json parsing (adr1.occ3d.layout): time order from prev/next, splits, and errors naming file and field."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from adr1.occ3d.frame import load_occ3d_labels
from adr1.occ3d.layout import (
    Occ3DFormatError,
    Occ3DScene,
    annotations_document,
    chain_samples,
    read_annotations,
    synthetic_token,
    write_annotations,
    write_labels,
    yaw_quaternion,
)


def _sample(i: int, tokens: list[str], **overrides: Any) -> dict[str, Any]:
    sample = {
        "timestamp": str(1_533_151_603_547_590 + 500_000 * i),
        "camera_sensor": {"CAM_FRONT": {"img_path": "imgs/CAM_FRONT/x.jpg", "intrinsic": [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}},
        "ego_pose": {"translation": [10.0 * i, 2.0, 0.0], "rotation": [1.0, 0.0, 0.0, 0.0]},
        "gt_path": f"gts/scene-0001/{tokens[i]}/labels.npz",
        "prev": tokens[i - 1] if i else "",
        "next": tokens[i + 1] if i + 1 < len(tokens) else "",
    }
    sample.update(overrides)
    return sample


def _doc(n: int = 4) -> dict[str, Any]:
    tokens = [f"tok{i}" for i in range(n)]
    # Stored out of time order on purpose: order comes from the chain, not from the file.
    samples = {tokens[i]: _sample(i, tokens) for i in reversed(range(n))}
    return {"train_split": ["scene-0001"], "val_split": ["scene-0002"], "scene_infos": {"scene-0001": samples}}


def _write(tmp_path: Path, doc: Any) -> Path:
    text = doc if isinstance(doc, str) else json.dumps(doc)
    (tmp_path / "annotations.json").write_text(text, encoding="utf-8")
    return tmp_path


def test_reads_scenes_in_chain_order_with_splits(tmp_path: Path) -> None:
    index = read_annotations(_write(tmp_path, _doc()))
    scene = index.scenes["scene-0001"]
    assert scene.split == "train"
    assert [s.token for s in scene.samples] == ["tok0", "tok1", "tok2", "tok3"]
    assert [s.timestamp_us for s in scene.samples] == [1_533_151_603_547_590 + 500_000 * i for i in range(4)]
    assert index.split_scenes_missing == ("scene-0002",)
    assert index.labels_path(scene.samples[2]) == tmp_path / "gts/scene-0001/tok2/labels.npz"
    np.testing.assert_allclose(scene.samples[3].world_from_ego[:3, 3], [30.0, 2.0, 0.0])


def test_gt_path_defaults_to_the_gts_layout_and_integer_timestamps_are_accepted(tmp_path: Path) -> None:
    doc = _doc(2)
    for sample in doc["scene_infos"]["scene-0001"].values():
        del sample["gt_path"]
        sample["timestamp"] = int(sample["timestamp"])
    scene = read_annotations(_write(tmp_path, doc)).scenes["scene-0001"]
    assert scene.samples[1].gt_path == "gts/scene-0001/tok1/labels.npz"


def _broken(mutate: Any) -> dict[str, Any]:
    doc = _doc()
    mutate(doc["scene_infos"]["scene-0001"], doc)
    return doc


def _set(token: str, key: str, value: Any) -> Any:
    def mutate(samples: dict[str, Any], doc: dict[str, Any]) -> None:
        samples[token][key] = value

    return mutate


def _pose(token: str, key: str, value: Any) -> Any:
    def mutate(samples: dict[str, Any], doc: dict[str, Any]) -> None:
        samples[token]["ego_pose"][key] = value

    return mutate


@pytest.mark.parametrize(
    ("doc", "message"),
    [
        ("{not json", r"not valid JSON"),
        ({"train_split": []}, r"missing field 'scene_infos'"),
        ({"scene_infos": []}, r"field 'scene_infos' must be an object"),
        (_broken(lambda s, d: s["tok1"].pop("ego_pose")), r"\['scene-0001'\]\['tok1'\] is missing 'ego_pose'"),
        (_broken(lambda s, d: s["tok1"].pop("next")), r"\['tok1'\] is missing 'next'"),
        (_broken(_pose("tok2", "rotation", [1.0, 0.0, 0.0])), r"\['tok2'\]\['ego_pose'\]\['rotation'\] must be a list of 4 numbers"),
        (_broken(_pose("tok2", "rotation", [0.0, 0.0, 0.0, 0.0])), r"\['tok2'\]\['ego_pose'\]\['rotation'\] is a zero quaternion"),
        (_broken(_pose("tok0", "translation", [1.0, math.nan, 0.0])), r"\['tok0'\]\['ego_pose'\]\['translation'\] contains NaN"),
        (_broken(_pose("tok0", "translation", "1 2 3")), r"\['translation'\] must be a list of 3 numbers"),
        (_broken(_set("tok3", "timestamp", "soon")), r"\['tok3'\]\['timestamp'\] must be a timestamp in microseconds"),
        (_broken(_set("tok3", "timestamp", "1533151603000000")), r"\['tok3'\]\['timestamp'\].*is not after"),
        (_broken(_set("tok1", "gt_path", "../elsewhere/labels.npz")), r"\['tok1'\]\['gt_path'\] must be a path relative"),
        (_broken(_set("tok0", "prev", "tok3")), r"no sample has prev ''.*cycle"),
        (_broken(lambda s, d: s["tok3"].update(next="tok1")), r"\['tok3'\]\['next'\] names 'tok1' again: .*cycle"),
        (_broken(_set("tok2", "prev", "tok0")), r"\['tok2'\]\['prev'\] is 'tok0', but 'tok1' names it as next"),
        (_broken(_set("tok1", "next", "tok9")), r"\['tok1'\]\['next'\] names 'tok9', which is not a sample"),
        (_broken(lambda s, d: s.update(stray=_sample(0, ["stray", "x"], next="", timestamp="1"))), r"2 samples have prev ''"),
        (
            _broken(lambda s, d: (s["tok3"].update(next="tok4"), s.update(tok4=_sample(4, [f"tok{i}" for i in range(5)], prev="tok2")))),
            r"\['tok4'\]\['prev'\] is 'tok2', but 'tok3' names it as next",
        ),
        (_broken(lambda s, d: d.update(val_split=["scene-0001"])), r"scene 'scene-0001' is listed in both train_split and val_split"),
        (_broken(lambda s, d: d.update(train_split="scene-0001")), r"field 'train_split' must be a list of scene names"),
        (_broken(lambda s, d: d["scene_infos"].update({"a/b": s})), r"scene name 'a/b' is not usable as a folder name"),
    ],
)
def test_malformed_annotations_name_file_and_field(tmp_path: Path, doc: Any, message: str) -> None:
    with pytest.raises(Occ3DFormatError, match=rf"annotations\.json: .*{message}"):
        read_annotations(_write(tmp_path, doc))


def test_samples_off_the_chain_are_reported(tmp_path: Path) -> None:
    doc = _doc()
    samples = doc["scene_infos"]["scene-0001"]
    samples["tok1"]["next"] = ""
    samples["tok2"]["prev"] = "tok9"
    with pytest.raises(Occ3DFormatError, match=re.escape("samples ['tok3', 'tok2'] (2 in all) are not on the prev/next chain")):
        read_annotations(_write(tmp_path, doc))


def test_missing_annotations_file(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match=r"annotations\.json"):
        read_annotations(tmp_path)


def test_written_annotations_read_back(tmp_path: Path) -> None:
    tokens = [synthetic_token("scene-a", i) for i in range(3)]
    poses = [((1.0 * i, 0.5, 0.0), yaw_quaternion(0.1 * i)) for i in range(3)]
    scenes = [
        Occ3DScene("scene-a", "val", chain_samples("scene-a", tokens, [10, 20, 30], poses)),
        Occ3DScene("scene-b", "test", chain_samples("scene-b", ["b0"], [5], poses[:1])),
    ]
    write_annotations(tmp_path, scenes)
    doc = json.loads((tmp_path / "annotations.json").read_text())
    assert doc["val_split"] == ["scene-a"] and doc["test_split"] == ["scene-b"] and doc["train_split"] == []
    assert doc["scene_infos"]["scene-a"][tokens[0]]["timestamp"] == "10"
    index = read_annotations(tmp_path)
    assert index.scenes["scene-a"].samples == scenes[0].samples
    assert index.scenes["scene-b"].split == "test"
    assert len(set(tokens)) == 3 and all(re.fullmatch(r"[0-9a-f]{32}", t) for t in tokens)
    assert "test_split" not in annotations_document(scenes[:1])


def test_write_labels_round_trips_and_refuses_bad_arrays(tmp_path: Path) -> None:
    semantics = np.full((200, 200, 16), 17, np.uint8)
    semantics[10, 20, 0] = 11
    mask = np.zeros((200, 200, 16), bool)
    mask[10, 20, :3] = True
    write_labels(tmp_path / "a" / "labels.npz", semantics, mask, mask)
    s, lidar, camera = load_occ3d_labels(tmp_path / "a" / "labels.npz")
    assert (s == semantics).all() and (lidar == mask).all() and (camera == mask).all()
    with np.load(tmp_path / "a" / "labels.npz") as raw:
        assert raw["mask_camera"].dtype == np.uint8
    with pytest.raises(ValueError, match=r"semantics must be an array of shape \(200, 200, 16\)"):
        write_labels(tmp_path / "b.npz", semantics[:, :, :8], mask, mask)
    with pytest.raises(ValueError, match=r"out of range"):
        write_labels(tmp_path / "b.npz", np.full((200, 200, 16), 18, np.uint8), mask, mask)
    assert not (tmp_path / "b.npz").exists()
