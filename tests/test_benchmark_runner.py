"""``run_rfb`` and ``adr1 rfb``: risk detection on hand-built clips, the CLI on the procedural fixture."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from adr1.benchmark import RFBConfig, run_rfb
from adr1.benchmark.result import RFBResult
from adr1.cli import main
from adr1.data import DatasetStore
from adr1.world_model import CopyLastWorldModel, History, Imagination, load_world_model
from adr1.world_model.baselines import stamp_rollouts
from helpers.road_clips import ROAD_GRID, crash_clip, stop_clip

RESULT_KEYS = {
    "model",
    "model_frame",
    "dataset",
    "units",
    "frame",
    "headline",
    "g_iou",
    "g_iou_per_class",
    "f_iou",
    "daf",
    "daf_instances",
    "surface",
    "surface_per_class",
    "forecast",
    "safe",
    "risk",
    "per_failure_type",
    "intervals",
    "clips",
    "failure_clips",
    "safe_clips",
    "logs",
    "clips_leaving_grid",
    "per_clip",
    "config",
}


@pytest.fixture
def crash_store(tmp_path: Path) -> DatasetStore:
    """A store of two hand-built clips: the ego driving into a parked car (test split), and stopping short of it (val)."""
    store = DatasetStore.create(tmp_path / "crash", ROAD_GRID, "crash-vs-stop")
    store.add(crash_clip(), "test")
    store.add(stop_clip(), "val")
    return store


def test_oracle_flags_the_crash_and_not_the_stop(crash_store: DatasetStore) -> None:
    result = run_rfb("oracle", crash_store, progress=False)
    assert set(result) == RESULT_KEYS and result["model"] == "oracle" and result["clips"] == 2
    assert result["risk"]["recall"] == 100.0 and result["risk"]["false_alarm"] == 0.0 and result["risk"]["auroc"] == 100.0
    assert (result["risk"]["failure_clips"], result["risk"]["safe_clips"]) == (1, 1)
    per_type = result["per_failure_type"]
    assert (per_type["dynamic"]["count"], per_type["none"]["count"], per_type["static"]["count"]) == (1, 1, 0)
    assert per_type["dynamic"]["risk_flagged"] == 100.0 and per_type["none"]["risk_flagged"] == 0.0
    assert result["g_iou"] == pytest.approx(100.0) and result["daf"] == pytest.approx(100.0)
    assert result["frame"] == "ego" and result["model_frame"] == "anchor" and result["config"]["frame"] == "ego"


def test_copy_last_is_built_for_the_frame_it_is_scored_in(crash_store: DatasetStore) -> None:
    ego = run_rfb("copy-last", crash_store, progress=False)
    anchor = run_rfb("copy-last", crash_store, config=RFBConfig(frame="anchor"), progress=False)
    assert (ego["model_frame"], anchor["model_frame"]) == ("ego", "anchor")
    # the parked car and the road never move in the anchor frame: copy-last is the truth there
    assert anchor["g_iou"] == pytest.approx(100.0) and anchor["risk"]["recall"] == 100.0
    # ego-centred it leaves the car where it was at t while the ego drives 12 m towards it: of its 32 car voxels
    # still in view (4, 3 and 1 columns at frames 1..3) 8 are true, of 96 true ones; the uniform road stays right
    assert ego["g_iou_per_class"]["car"] == pytest.approx(100.0 * 8 / 120)
    assert ego["g_iou"] == pytest.approx((100.0 + 100.0 * 8 / 120) / 2) and ego["daf"] == pytest.approx(100.0 * 8 / 104)
    # its reward is computed on the anchor-frame conversion: there the world drives away with the ego
    assert ego["risk"]["recall"] == 0.0
    # warp-last (ego-centred by construction) moves the static world: right on a parked car, in both frames
    warp = run_rfb("warp-last", crash_store, progress=False)
    assert warp["model_frame"] == "ego" and warp["g_iou"] == pytest.approx(100.0) and warp["risk"]["recall"] == 100.0


def test_a_split_is_benchmarked_alone(crash_store: DatasetStore) -> None:
    result = run_rfb(CopyLastWorldModel(), crash_store.root, split="test", progress=False)
    assert result["clips"] == 1 and result["dataset"]["split"] == "test"
    assert result["risk"]["recall"] == 100.0 and result["risk"]["false_alarm"] is None and result["risk"]["auroc"] is None
    with pytest.raises(ValueError, match="holds no clips in split 'train'"):
        run_rfb("copy-last", crash_store, split="train", progress=False)
    with pytest.raises(ValueError, match="unknown split"):
        run_rfb("copy-last", crash_store, split="dev", progress=False)


class _TwoFutures:
    """A broken world model: always imagines two futures."""

    name = "two-futures"
    frame = "anchor"

    def imagine(self, history: History, trajectories: np.ndarray) -> Imagination:
        return CopyLastWorldModel().imagine(history, np.concatenate([trajectories, trajectories]))


def test_a_model_answering_the_wrong_question_is_refused(crash_store: DatasetStore) -> None:
    with pytest.raises(ValueError, match="world model 'two-futures' on clip 'crash': imagined 2 futures for G = 1"):
        run_rfb(_TwoFutures(), crash_store, progress=False)


@pytest.mark.parametrize(
    ("name", "frame"),
    [("oracle", "ego"), ("copy-last", "ego"), ("copy-last", "anchor"), ("warp-last", "ego"), ("constant-velocity", "ego")],
)
def test_models_that_stamp_the_commanded_ego_score_the_same_from_either_ego(crash_store: DatasetStore, name: str, frame: str) -> None:
    imagined = run_rfb(name, crash_store, config=RFBConfig(frame=frame), progress=False)
    commanded = run_rfb(name, crash_store, config=RFBConfig(frame=frame, ego_source="commanded"), progress=False)
    assert imagined["risk"].pop("ego_source") == "imagined" and commanded["risk"].pop("ego_source") == "commanded"
    assert imagined["risk"] == commanded["risk"] and imagined["risk"]["ego_fallback"] == 0.0
    assert [c["safety_penalty"] for c in imagined["per_clip"]] == [c["safety_penalty"] for c in commanded["per_clip"]]


class _EgoStaysHome:
    """The oracle's world with the ego imagined standing where it was at t: it never reaches the parked car."""

    name = "ego-stays-home"
    frame = "anchor"

    def __init__(self, store: DatasetStore, empty: bool = False) -> None:
        self.oracle, self.empty = load_world_model("oracle", data=store), empty

    def imagine(self, history: History, trajectories: np.ndarray) -> Imagination:
        world = self.oracle.imagine(history, trajectories)
        ego = np.zeros_like(world.ego) if self.empty else stamp_rollouts(history.grid, np.zeros_like(trajectories))
        return Imagination(world.semantics, ego)


def test_the_risk_score_reads_the_imagined_ego_or_the_commanded_one(crash_store: DatasetStore) -> None:
    home = _EgoStaysHome(crash_store)
    assert run_rfb(home, crash_store, config=RFBConfig(ego_source="commanded"), progress=False)["risk"]["recall"] == 100.0
    imagined = run_rfb(home, crash_store, progress=False)
    assert imagined["risk"]["recall"] == 0.0 and imagined["risk"]["ego_fallback"] == 0.0
    nowhere = run_rfb(_EgoStaysHome(crash_store, empty=True), crash_store, progress=False)  # no ego at all: the commanded box
    assert nowhere["risk"]["recall"] == 100.0 and nowhere["risk"]["ego_fallback"] == 100.0


def test_cli_writes_rfb_json_config_and_chart(tiny_dataset: DatasetStore, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "rfb-oracle"
    assert main(["rfb", "--world-model", "oracle", "--data", str(tiny_dataset.root), "--out", str(out), "--quiet"]) == 0
    printed = capsys.readouterr().out
    assert "safe (none)" in printed and "ego frame" in printed and f"wrote {out / 'rfb.json'}" in printed
    result = json.loads((out / "rfb.json").read_text())
    assert set(result) == RESULT_KEYS and result["clips"] == len(tiny_dataset.entries())
    assert RFBResult.from_json(out / "rfb.json").to_json(tmp_path / "again.json").read_bytes() == (out / "rfb.json").read_bytes()
    # a store of expert logs has no failure clip: no headline, the safe clips apart
    assert result["failure_clips"] == 0 and result["g_iou"] is None and result["intervals"]["failure"]["g_iou"] is None
    safe = result["safe"]
    assert safe["g_iou"] == pytest.approx(100.0) and safe["f_iou"] == pytest.approx(100.0) and safe["daf"] == pytest.approx(100.0)
    assert set(safe["forecast"]) == {"miou", "iou"} and set(safe["forecast"]["miou"]) == {"1s", "2s", "3s"}
    assert safe["forecast"]["iou"]["3s"] == pytest.approx(100.0)
    interval = result["intervals"]["safe"]["g_iou"]
    assert interval["value"] == interval["low"] == interval["high"] == pytest.approx(100.0)
    assert result["intervals"]["safe"]["logs"] == result["logs"] == len({e["log"] for e in tiny_dataset.entries()})
    assert set(result["risk"]) >= {"recall", "false_alarm", "auroc", "threshold"}
    assert result["risk"]["recall"] is None and result["risk"]["false_alarm"] == 0.0  # a store of expert logs: all safe
    assert set(result["per_failure_type"]) == {"none", "offroad", "static", "dynamic"}
    assert set(result["per_failure_type"]["none"]) >= {"g_iou", "f_iou", "daf", "count"}
    assert result["per_failure_type"]["none"]["count"] == result["clips"]
    config = json.loads((out / "config.json").read_text())
    assert config["model"] == "oracle" and config["rfb"]["risk_threshold"] == 1.0 and config["rfb"]["crit_margin_m"] == 1.0
    assert config["rfb"]["frame"] == "ego" and config["model_frame"] == "anchor"
    assert config["rfb"]["ego_source"] == "imagined" and result["risk"]["ego_source"] == "imagined"
    assert (out / "rfb_per_failure_type.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not list(out.glob(".*tmp*"))


def test_cli_reports_an_unknown_model(tiny_dataset: DatasetStore, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["rfb", "--world-model", "no-such-model", "--data", str(tiny_dataset.root), "--out", str(tmp_path / "x")]) == 2
    assert "no-such-model" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()
