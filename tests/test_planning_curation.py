"""NAVSIM's curation rule on hand-built scenarios, ``curation.json``, and ``adr1 evaluate`` on curated splits.

The scenarios are test_planning_pdm's two-lane straight road (ego lane y in [-1.75, 1.75],
left lane y in [1.75, 5.25], speed limit 10 m/s, the ego at the origin driving +x). A car is
4.5 m long, so one whose centre is at x = 25 m has its rear at 22.75 m; the ego's front bumper
is 4.049 m ahead of its rear axle.
"""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from adr1.cli import main
from adr1.data.clip import Scenario
from adr1.data.store import DatasetStore
from adr1.occupancy.grid import TINY
from adr1.planning.curate import curate
from adr1.planning.curation import CURATION_FILE, CurationError, CurationRule, parse_split
from adr1.planning.evaluate import evaluate
from helpers.pdm_scenarios import Track, constant_velocity, poses_from, road_scenario

BRAKE = poses_from(lambda t: 8.0 * t - t**2)
"""From 8 m/s at -2 m/s² to a stop at 4 s after 16 m: front bumper at 20.05 m, 2.7 m short of the stopped cars."""


def _named(scenario: Scenario, name: str, expert: np.ndarray) -> Scenario:
    return replace(scenario, clip=replace(scenario.clip, id=name), expert_trajectory=expert.astype(np.float32))


def hand_built() -> dict[str, Scenario]:
    """Four scenarios, one per verdict (the expected reasons are in the name)."""
    empty = road_scenario(10.0)
    # both lanes blocked by stopped cars, so no planner can pass them
    blocked = road_scenario(8.0, [Track(1, xy=(25.0, 0.0)), Track(2, xy=(25.0, 3.5))])
    swerve_off_road = poses_from(lambda t: 10.0 * t, lambda t: -1.5 * t)  # the right corners leave the road by 1 s
    return {
        "extrapolable": _named(empty, "straight-road", constant_velocity(10.0)),
        "kept": _named(blocked, "brakes-for-stopped-cars", BRAKE),
        "expert_fails": _named(blocked, "expert-crashes-too", constant_velocity(8.0)),
        "both": _named(empty, "expert-leaves-the-road", swerve_off_road),
    }


@pytest.fixture
def store(tmp_path) -> DatasetStore:
    s = DatasetStore.create(tmp_path / "data", TINY, "hand-built")
    for k, scenario in enumerate(hand_built().values()):
        s.add(scenario, "test", {"log": f"log{k}"})
    return s


def test_the_rule_at_its_thresholds():
    rule = CurationRule()
    assert rule.reasons(0.79, 0.8) == []
    assert rule.reasons(0.8, 0.8) == ["extrapolable"]
    assert rule.reasons(0.0, 0.79) == ["expert_fails"]
    assert rule.reasons(1.0, 0.0) == ["extrapolable", "expert_fails"]
    assert parse_split("test") == ("test", True) and parse_split("val-uncurated") == ("val", False)
    with pytest.raises(ValueError, match="unknown evaluation split 'tests'"):
        parse_split("tests")


def test_curation_keeps_only_the_scenario_constant_velocity_cannot_extrapolate(store: DatasetStore):
    doc = curate(store, ("test",), progress=False, announce=lambda _: None)
    rows = doc["scenarios"]
    assert rows["straight-road"]["reasons"] == ["extrapolable"]
    assert rows["brakes-for-stopped-cars"]["reasons"] == []
    assert rows["expert-crashes-too"]["reasons"] == ["expert_fails"]
    assert rows["expert-leaves-the-road"]["reasons"] == ["extrapolable", "expert_fails"]
    # constant velocity drives into the stopped car: NC 0, PDMS 0; the expert stops safely
    assert rows["brakes-for-stopped-cars"]["constant_velocity"]["nc"] == 0.0
    assert rows["brakes-for-stopped-cars"]["constant_velocity"]["pdms"] == 0.0
    assert rows["brakes-for-stopped-cars"]["expert"]["pdms"] >= 0.8
    assert rows["expert-leaves-the-road"]["expert"]["dac"] == 0.0
    test = doc["splits"]["test"]
    assert (test["windows"], test["kept"], test["dropped"], test["dropped_for_both"]) == (4, 1, 3, 1)
    assert test["dropped_by_reason"] == {"extrapolable": 2, "expert_fails": 2}
    assert test["kept_ids"] == ["brakes-for-stopped-cars"] and (test["logs"], test["kept_logs"]) == (4, 1)
    assert json.loads((store.root / CURATION_FILE).read_text()) == doc
    said: list[str] = []
    assert curate(store, ("test",), progress=False, announce=said.append) == doc
    assert said == [f"{store.root / CURATION_FILE} is up to date"]


def test_evaluate_scores_the_curated_split_by_default_and_the_uncurated_one_by_name(store: DatasetStore, tmp_path):
    curate(store, ("test",), progress=False, announce=lambda _: None)
    curated = evaluate("constant-velocity", store, tmp_path / "cv", progress=False, announce=lambda _: None)
    assert curated["curated"] is True and curated["split"] == "test" and curated["requested_split"] == "test"
    assert list(curated["per_scenario"]) == ["brakes-for-stopped-cars"] and curated["pdms"] == 0.0
    assert curated["curation"]["kept"] == 1 and curated["curation"]["windows"] == 4
    assert curated["curation"]["dropped_by_reason"] == {"extrapolable": 2, "expert_fails": 2}
    everything = evaluate("constant-velocity", store, tmp_path / "all", split="test-uncurated", progress=False, announce=lambda _: None)
    assert everything["curated"] is False and everything["scenarios"] == 4 and everything["requested_split"] == "test-uncurated"
    # the curated row's per-scenario score is the one the curation saw
    assert everything["per_scenario"]["brakes-for-stopped-cars"] == curated["per_scenario"]["brakes-for-stopped-cars"]


def test_without_a_curation_or_with_nothing_kept_evaluate_says_so_and_scores_every_window(tmp_path):
    store = DatasetStore.create(tmp_path / "data", TINY, "hand-built")
    store.add(hand_built()["extrapolable"], "test", {"log": "log0"})
    said: list[str] = []
    result = evaluate("constant-velocity", store, tmp_path / "a", progress=False, announce=said.append)
    assert result["curated"] is False and result["scenarios"] == 1
    assert (
        f"note: dataset {store.root} has no {CURATION_FILE} (make one with: adr1 curate --data {store.root}); "
        "evaluating the uncurated test split instead" in said
    )
    doc = curate(store, ("test",), progress=False, announce=lambda _: None)
    assert doc["splits"]["test"]["kept"] == 0
    said.clear()
    result = evaluate("constant-velocity", store, tmp_path / "b", progress=False, announce=said.append)
    assert result["curated"] is False and result["scenarios"] == 1
    assert any("keeps none of the 1 test scenarios; evaluating the uncurated test split instead" in line for line in said)


def test_a_curation_older_than_its_split_or_its_scorer_is_refused(store: DatasetStore, tmp_path, capsys):
    doc = curate(store, ("test",), progress=False, announce=lambda _: None)
    other = json.loads(json.dumps(doc))
    other["scoring"]["scorer"]["ttc_weight"] = 4.0
    (store.root / CURATION_FILE).write_text(json.dumps(other))
    with pytest.raises(CurationError, match="scored with other scorer or reference-planner settings; rerun: adr1 curate"):
        evaluate("constant-velocity", store, tmp_path / "ev", progress=False, announce=lambda _: None)
    (store.root / CURATION_FILE).write_text(json.dumps(doc))
    store.add(_named(road_scenario(10.0), "added-later", constant_velocity(10.0)), "test", {"log": "log9"})
    with pytest.raises(CurationError, match=r"cannot be used for split 'test': split 'test' changed since \(1 scenarios not curated"):
        evaluate("constant-velocity", store, tmp_path / "ev", progress=False, announce=lambda _: None)
    assert main(["curate", "--data", str(store.root), "--splits", "test", "--quiet"]) == 0
    assert "test: kept 1 of 5 windows (1 of 5 logs); dropped 4 (extrapolable 3, expert_fails 2; both 1)" in capsys.readouterr().out


def test_a_malformed_curation_file_is_named(store: DatasetStore, tmp_path):
    (store.root / CURATION_FILE).write_text(json.dumps({"schema_version": 1, "rule": {}, "scoring": {}, "splits": [], "scenarios": {}}))
    with pytest.raises(CurationError, match=f"{CURATION_FILE}: key 'splits' must be a JSON object"):
        evaluate("constant-velocity", store, tmp_path / "ev", progress=False, announce=lambda _: None)
