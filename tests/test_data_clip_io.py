"""save_clip / load_clip / save_scenario / load_scenario: exact round trips, stable bytes, clear errors."""

from __future__ import annotations

import dataclasses
import hashlib
import zipfile
from pathlib import Path

import numpy as np
import pytest
import shapely

from adr1.data import (
    AgentTable,
    Clip,
    ClipFileError,
    ClipValidationError,
    Failure,
    load_clip,
    load_scenario,
    save_clip,
    save_scenario,
)
from adr1.io.npz import npz_bytes
from helpers.data_clips import make_clip, make_scenario

ARRAY_FIELDS = ("semantics", "ego", "valid", "instances", "ego_poses", "ego_speed", "ego_accel", "route")
CLIP_KEYS = {
    "meta",
    "grid",
    *ARRAY_FIELDS,
    *(f"agents/{c}" for c in AgentTable.FIELDS),
}


def assert_same_array(a: np.ndarray, b: np.ndarray, what: str) -> None:
    assert a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes(), what


def assert_same_table(a: AgentTable, b: AgentTable, what: str) -> None:
    for column in AgentTable.FIELDS:
        assert_same_array(getattr(a, column), getattr(b, column), f"{what}.{column}")


def assert_same_clip(a: Clip, b: Clip) -> None:
    for name in ARRAY_FIELDS:
        assert_same_array(getattr(a, name), getattr(b, name), name)
    assert_same_table(a.agents, b.agents, "agents")
    assert a.grid == b.grid
    for name in ("id", "command", "speed_limit", "source", "history", "failure", "tags"):
        assert getattr(a, name) == getattr(b, name), name


def test_clip_round_trip_is_exact(tmp_path: Path) -> None:
    clip = make_clip(failure=Failure("dynamic", 7, (1.25, -0.5)))
    sha = save_clip(tmp_path / "c.npz", clip)
    assert sha == hashlib.sha256((tmp_path / "c.npz").read_bytes()).hexdigest()
    loaded = load_clip(tmp_path / "c.npz")
    assert_same_clip(clip, loaded)
    assert loaded.grid.name == "test8" and loaded.tags == ("town", "night")
    assert loaded.failure == Failure("dynamic", 7, (1.25, -0.5))


def test_safe_clip_round_trip_keeps_failure_none(tmp_path: Path) -> None:
    save_clip(tmp_path / "c.npz", make_clip())
    assert load_clip(tmp_path / "c.npz").failure is None


def test_on_disk_format(tmp_path: Path) -> None:
    save_clip(tmp_path / "c.npz", make_clip())
    with np.load(tmp_path / "c.npz", allow_pickle=False) as npz:
        assert set(npz.files) == CLIP_KEYS
        assert npz["semantics"].dtype == np.uint8 and npz["semantics"].shape == (10, 8, 8, 4)
        assert npz["grid"].dtype == np.float64 and npz["grid"].tolist() == [8, 8, 4, 1, 1, 1, -4, -4, -1]
        meta = npz["meta"].tobytes().decode()
    assert '"command": "left"' in meta and '"schema_version": 1' in meta and '"grid_name": "test8"' in meta


def test_same_clip_gives_identical_bytes(tmp_path: Path) -> None:
    save_clip(tmp_path / "a.npz", make_clip())
    save_clip(tmp_path / "b.npz", make_clip())
    assert (tmp_path / "a.npz").read_bytes() == (tmp_path / "b.npz").read_bytes()
    with zipfile.ZipFile(tmp_path / "a.npz") as zf:
        assert {info.date_time for info in zf.infolist()} == {(1980, 1, 1, 0, 0, 0)}
        assert all(info.compress_type == zipfile.ZIP_DEFLATED for info in zf.infolist())


def test_save_leaves_no_temp_files_and_keeps_old_file_on_error(tmp_path: Path) -> None:
    path = tmp_path / "c.npz"
    save_clip(path, make_clip())
    before = path.read_bytes()
    bad = make_clip()
    bad.ego_poses[0, 0] = np.nan
    with pytest.raises(ClipValidationError, match="ego_poses"):
        save_clip(path, bad)
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["c.npz"]


def test_scenario_round_trip(tmp_path: Path) -> None:
    scenario = make_scenario()
    save_scenario(tmp_path / "s.npz", scenario)
    loaded = load_scenario(tmp_path / "s.npz")
    assert_same_clip(scenario.clip, loaded.clip)
    assert loaded.drivable.equals_exact(scenario.drivable, 0.0) and loaded.drivable.geom_type == "Polygon"
    assert loaded.drivable.area == pytest.approx(8 * 4 + 2 * 2)
    assert len(loaded.lanes) == 2
    for a, b in zip(scenario.lanes, loaded.lanes):
        assert shapely.to_wkb(a) == shapely.to_wkb(b)
    assert [line.tolist() for line in loaded.lane_centerlines] == [line.tolist() for line in scenario.lane_centerlines]
    assert_same_table(scenario.agent_futures, loaded.agent_futures, "agent_futures")
    assert_same_table(scenario.static_objects, loaded.static_objects, "static_objects")
    assert_same_array(scenario.expert_trajectory, loaded.expert_trajectory, "expert_trajectory")
    save_scenario(tmp_path / "s2.npz", scenario)
    assert (tmp_path / "s.npz").read_bytes() == (tmp_path / "s2.npz").read_bytes()


def test_scenario_without_lanes_round_trips(tmp_path: Path) -> None:
    scenario = dataclasses.replace(make_scenario(), lanes=[], lane_centerlines=[], drivable=shapely.Polygon())
    save_scenario(tmp_path / "s.npz", scenario)
    loaded = load_scenario(tmp_path / "s.npz")
    assert loaded.lanes == [] and loaded.lane_centerlines == [] and loaded.drivable.is_empty


def test_clip_and_scenario_files_are_told_apart(tmp_path: Path) -> None:
    save_clip(tmp_path / "c.npz", make_clip())
    save_scenario(tmp_path / "s.npz", make_scenario("scn-9"))
    with pytest.raises(ClipFileError, match=r"c\.npz.*not a scenario"):
        load_scenario(tmp_path / "c.npz")
    assert load_clip(tmp_path / "s.npz").id == "scn-9"


def test_missing_file_names_the_path(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match=r"nope\.npz"):
        load_clip(tmp_path / "nope.npz")


def test_truncated_file(tmp_path: Path) -> None:
    path = tmp_path / "c.npz"
    save_clip(path, make_clip())
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(ClipFileError, match=r"c\.npz.*truncated or corrupt"):
        load_clip(path)
    path.write_bytes(b"")
    with pytest.raises(ClipFileError, match=r"c\.npz"):
        load_clip(path)


def test_corrupt_member(tmp_path: Path) -> None:
    path = tmp_path / "c.npz"
    save_clip(path, make_clip())
    with zipfile.ZipFile(path) as zf:
        info = zf.getinfo("semantics.npy")
    data = bytearray(path.read_bytes())
    start = info.header_offset + 30 + len(info.filename)  # the local header is 30 bytes + the name
    data[start + 10 : start + 20] = bytes(10)
    path.write_bytes(bytes(data))
    with pytest.raises(ClipFileError, match=r"c\.npz: field 'semantics'"):
        load_clip(path)


def _arrays_of(path: Path) -> dict[str, np.ndarray]:
    with np.load(path, allow_pickle=False) as npz:
        return {k: npz[k] for k in npz.files}


def test_missing_field(tmp_path: Path) -> None:
    path = tmp_path / "c.npz"
    save_clip(path, make_clip())
    arrays = _arrays_of(path)
    del arrays["ego_poses"]
    path.write_bytes(npz_bytes(arrays))
    with pytest.raises(ClipFileError, match=r"c\.npz: missing field 'ego_poses'"):
        load_clip(path)


def test_bad_content_in_file_is_caught_on_load(tmp_path: Path) -> None:
    path = tmp_path / "c.npz"
    save_clip(path, make_clip())
    arrays = _arrays_of(path)
    arrays["semantics"][0, 0, 0, 0] = 18
    path.write_bytes(npz_bytes(arrays))
    with pytest.raises(ClipValidationError, match=r"file .*c\.npz: field 'semantics'.*\[18\]"):
        load_clip(path)
    arrays["semantics"][0, 0, 0, 0] = 17
    arrays["grid"] = np.zeros(4)
    path.write_bytes(npz_bytes(arrays))
    with pytest.raises(ClipFileError, match=r"c\.npz: field 'grid'"):
        load_clip(path)


def test_unknown_schema_version(tmp_path: Path) -> None:
    path = tmp_path / "c.npz"
    save_clip(path, make_clip())
    arrays = _arrays_of(path)
    arrays["meta"] = np.frombuffer(arrays["meta"].tobytes().replace(b'"schema_version": 1', b'"schema_version": 99'), np.uint8)
    path.write_bytes(npz_bytes(arrays))
    with pytest.raises(ClipFileError, match="schema_version 99"):
        load_clip(path)


def test_pickled_arrays_are_refused(tmp_path: Path) -> None:
    path = tmp_path / "c.npz"
    save_clip(path, make_clip())
    arrays = _arrays_of(path)
    arrays["route"] = np.array([{"x": 1}], dtype=object)
    np.savez(path, **arrays)  # numpy pickles the object array
    with pytest.raises(ClipFileError, match=r"c\.npz: field 'route'"):
        load_clip(path)
    with pytest.raises(TypeError, match="object arrays"):
        npz_bytes({"x": np.array([None])})


def test_plain_npy_is_not_a_clip(tmp_path: Path) -> None:
    path = tmp_path / "c.npz"
    with open(path, "wb") as f:
        np.save(f, np.zeros(3))
    with pytest.raises(ClipFileError, match="single array"):
        load_clip(path)
