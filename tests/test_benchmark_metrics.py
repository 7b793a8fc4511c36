"""f-IoU, DAF, the forecasting horizons, risk detection and the bundled RFB metrics, by hand."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from adr1.benchmark import DynamicAgentFidelity, FailureIoU, ForecastIoU, RFBConfig, RFBMetrics, RiskDetection
from adr1.data import AgentTable, Clip
from adr1.data.frames import FrameWindow
from adr1.occupancy import FREE
from helpers.road_clips import HISTORY, ROAD_GRID, Actor, T, car_track, crash_clip, make_road_clip, passing_clip, stop_clip

FUTURE_FRAMES = list(range(HISTORY, T))
ANCHOR = RFBConfig(frame="anchor")
"""The tests below hand the metrics anchor-frame volumes."""


def _truth(clip: Clip) -> np.ndarray:
    return clip.semantics[HISTORY:].copy()


def _f_iou(clip: Clip, prediction: np.ndarray) -> float | None:
    metric = FailureIoU()
    metric.update(prediction, _truth(clip), clip.grid, clip.ego_poses[HISTORY:], clip.ego_poses[HISTORY - 1])
    return metric.result()


def _daf(clip: Clip, prediction: np.ndarray, agents: AgentTable | None = None) -> DynamicAgentFidelity:
    metric = DynamicAgentFidelity()
    metric.update(prediction, clip.instances[HISTORY:], clip.agents if agents is None else agents, FUTURE_FRAMES, clip.grid)
    return metric


def test_f_iou_counts_obstacles_only_inside_v_crit() -> None:
    clip = crash_clip()  # V_crit spans y centres -1.5 .. 1.5 and holds the parked car (16 voxels a frame)
    truth = _truth(clip)
    assert _f_iou(clip, truth) == pytest.approx(100.0)
    outside = truth.copy()
    outside[:, 13, 0, 1] = 15  # manmade at (5.5, -5.5): outside V_crit
    assert _f_iou(clip, outside) == pytest.approx(100.0)
    ground = truth.copy()
    ground[:, :, :, 0] = 13  # sidewalk instead of road: ground is not "occupied"
    assert _f_iou(clip, ground) == pytest.approx(100.0)
    inside = truth.copy()
    inside[:, 13, 7, 1] = 15  # manmade at (5.5, 1.5): inside V_crit, in all 6 frames
    assert _f_iou(clip, inside) == pytest.approx(100.0 * 96 / 102)
    vanished = truth.copy()
    vanished[1][vanished[1] == 4] = FREE  # the car is missing in one frame
    assert _f_iou(clip, vanished) == pytest.approx(100.0 * 80 / 96)
    assert _f_iou(stop_clip(), _truth(stop_clip())) is None  # its V_crit ends at x 8.05, short of the car: nothing to measure


def test_daf_is_100_for_an_exact_prediction_and_0_for_a_vanished_agent() -> None:
    clip = passing_clip()
    exact = _daf(clip, _truth(clip))
    assert exact.result() == pytest.approx(100.0) and exact.count == 1
    ghost = _truth(clip)
    ghost[ghost == 4] = FREE
    assert _daf(clip, ghost).result() == 0.0
    assert DynamicAgentFidelity().result() is None


def test_daf_of_a_car_left_standing() -> None:
    clip = passing_clip()
    standing = np.broadcast_to(clip.semantics[HISTORY - 1], (6, *ROAD_GRID.shape)).copy()
    # the car stays at x [-5, -1) while its box moves on 1 m a frame: per future frame k the predicted
    # voxels inside the box grown by 1 m are 16, 12, 8, 4, 0, 0 and the overlap 12, 8, 4, 0, 0, 0
    assert _daf(clip, standing).result() == pytest.approx(100.0 * 24 / 112)


def test_daf_does_not_charge_an_agent_for_its_neighbour() -> None:
    left, right = Actor(1, 4, car_track(-6.0, 3.0, 2.0)), Actor(2, 10, car_track(-6.0, 5.0, 2.0))  # touching, side by side
    clip = make_road_clip("pair", [0.0] * T, [left, right])
    metric = _daf(clip, _truth(clip))
    assert metric.count == 2 and metric.scores == [1.0, 1.0]
    swapped = _truth(clip)
    swapped[swapped == 10] = 4  # classes do not matter, only "dynamic"
    assert _daf(clip, swapped).result() == pytest.approx(100.0)


def test_daf_needs_the_agent_table() -> None:
    clip = passing_clip()
    with pytest.raises(ValueError, match="instance 7 has voxels at frame 4 but no row in the agent table"):
        _daf(clip, _truth(clip), agents=clip.agents.select(clip.agents.frame < HISTORY))


def test_forecast_numbers_are_per_horizon_frame() -> None:
    clip = crash_clip()
    truth = _truth(clip)
    pred = truth.copy()
    pred[3][pred[3] == 4] = FREE  # future frame 4 (2 s): the car is gone
    metric = ForecastIoU(RFBConfig().horizon_frames)
    assert metric.horizons == {"1s": 2, "2s": 4, "3s": 6}
    metric.update(pred, truth)
    result = metric.result()
    assert result["miou"] == {"1s": pytest.approx(100.0), "2s": pytest.approx(50.0), "3s": pytest.approx(100.0)}
    assert result["iou"]["2s"] == pytest.approx(100.0 * 288 / 304)  # road 24 x 12, car 16
    short = ForecastIoU({"1s": 2, "3s": 6})
    short.update(pred[:4], truth[:4])
    assert short.result()["miou"]["3s"] is None


def test_risk_detection_rates_and_auroc() -> None:
    risk = RiskDetection(threshold=1.0)
    for penalty, failure in ((0.0, False), (5.0, False), (2.0, True), (30.0, True)):
        risk.update(penalty, failure)
    result = risk.result()
    assert result["recall"] == 100.0 and result["false_alarm"] == 50.0
    assert result["auroc"] == pytest.approx(75.0)  # 3 of the 4 (failure, safe) pairs ranked right
    assert (result["failure_clips"], result["safe_clips"], result["threshold"]) == (2, 2, 1.0)
    safe_only = RiskDetection(threshold=1.0)
    safe_only.update(0.5, False)
    assert safe_only.result()["recall"] is None and safe_only.result()["auroc"] is None
    assert safe_only.result()["false_alarm"] == 0.0
    with pytest.raises(ValueError, match="finite and >= 0"):
        safe_only.update(float("nan"), True)


def test_rfb_metrics_break_down_by_failure_type() -> None:
    crash, stop = crash_clip(), stop_clip()
    metrics = RFBMetrics(ANCHOR)
    metrics.update(crash, _truth(crash), crash.ego_poses[HISTORY:], safety_penalty=40.0)
    ghost = _truth(stop)
    ghost[ghost == 4] = FREE
    metrics.update(stop, ghost, stop.ego_poses[HISTORY:], safety_penalty=0.0)
    result = metrics.result()
    # the headline is the failure clip alone; the safe clip is reported apart
    assert result["clips"] == 2 and (result["failure_clips"], result["safe_clips"]) == (1, 1)
    assert result["daf_instances"] == 1 and result["daf"] == pytest.approx(100.0)
    assert result["safe"]["daf"] == 0.0 and result["safe"]["count"] == 1 and result["safe"]["g_iou_per_class"]["car"] == 0.0
    dynamic, none = result["per_failure_type"]["dynamic"], result["per_failure_type"]["none"]
    assert (dynamic["count"], dynamic["daf"], dynamic["f_iou"], dynamic["risk_flagged"]) == (1, 100.0, 100.0, 100.0)
    assert (none["count"], none["daf"], none["risk_flagged"]) == (1, 0.0, 0.0)
    assert result["per_failure_type"]["offroad"] == {
        "g_iou": None,
        "f_iou": None,
        "daf": None,
        "surface": None,
        "count": 0,
        "daf_instances": 0,
        "risk_flagged": None,
    }
    assert result["risk"]["recall"] == 100.0 and result["risk"]["false_alarm"] == 0.0 and result["risk"]["auroc"] == 100.0
    assert result["g_iou_per_class"]["car"] == pytest.approx(100.0)
    assert result["frame"] == "anchor" and result["logs"] == 2 and [r["id"] for r in result["per_clip"]] == ["crash", "stop"]
    assert result["intervals"]["failure"]["daf"]["value"] == pytest.approx(100.0)
    assert result["intervals"]["offroad"]["g_iou"] is None and result["intervals"]["safe"]["clips"] == 1
    with pytest.raises(ValueError, match="7 predicted frames"):
        metrics.update(replace(crash, id="crash-2"), np.concatenate([_truth(crash), _truth(crash)[:1]]), crash.ego_poses[HISTORY:])
    with pytest.raises(ValueError, match="already counted"):
        metrics.update(crash, _truth(crash), crash.ego_poses[HISTORY:])
    flagged = RFBMetrics(replace(ANCHOR, risk_threshold=50.0))
    flagged.update(crash, _truth(crash), crash.ego_poses[HISTORY:], safety_penalty=40.0)
    assert flagged.result()["risk"]["recall"] == 0.0


def test_voxels_outside_the_valid_mask_are_not_counted() -> None:
    clip = crash_clip()
    valid = clip.valid.copy()
    valid[HISTORY:, :, :, 3] = False  # the top level of every future frame is unknown
    car = clip.instances[HISTORY] == 1
    valid[HISTORY][car] = False  # and so is the car in the first future frame
    masked = replace(clip, valid=valid)
    pred = _truth(clip)
    pred[:, :, :, 3] = 15  # manmade everywhere in the unknown level
    pred[0][car] = FREE  # and the car missing where it is unknown
    metrics = RFBMetrics(ANCHOR)
    metrics.update(masked, pred, clip.ego_poses[HISTORY:])
    result = metrics.result()
    assert result["g_iou"] == pytest.approx(100.0) and result["f_iou"] == pytest.approx(100.0)
    assert result["daf"] == pytest.approx(100.0)
    assert result["forecast"]["miou"]["1s"] == pytest.approx(100.0) and result["forecast"]["iou"]["3s"] == pytest.approx(100.0)
    unmasked = RFBMetrics(ANCHOR)
    unmasked.update(clip, pred, clip.ego_poses[HISTORY:])
    assert unmasked.result()["g_iou"] < 100.0 and unmasked.result()["daf"] < 100.0


def test_clips_whose_commanded_path_leaves_the_grid_are_counted() -> None:
    clip = crash_clip()
    metrics = RFBMetrics(ANCHOR)
    metrics.update(clip, _truth(clip), clip.ego_poses[HISTORY:])
    far = clip.ego_poses[HISTORY:] + np.array([5.0, 0.0, 0.0], np.float32)  # the last pose at x = 17 m, beyond 16
    metrics.update(replace(clip, id="far"), _truth(clip), far)
    assert metrics.result()["clips_leaving_grid"] == 1


def test_ego_centred_scoring_moves_the_truth_with_the_commanded_poses() -> None:
    clip = crash_clip()  # the ego drives 2 m per frame towards a car parked at x 9..13 m
    truth = FrameWindow.of_clip(clip, HISTORY, T).in_frame("ego")
    perfect = RFBMetrics()  # ego-centred by default
    perfect.update(clip, truth.semantics, clip.ego_poses[HISTORY:])
    result = perfect.result()
    assert result["frame"] == "ego"
    assert result["g_iou"] == result["f_iou"] == result["daf"] == result["surface"] == pytest.approx(100.0)
    # the anchor-frame truth, read as ego-centred, leaves the car where it was at t: no motion compensation
    unmoved = RFBMetrics()
    unmoved.update(clip, _truth(clip), clip.ego_poses[HISTORY:])
    # Ego-centred the car truly sits 2, 4, .. 12 m closer (x 7..11 m at frame 1, 5..9 at frame 2, ..; 16 voxels
    # a frame, 96 in all). Its box grown by 1 m holds 3 of the 4 columns of the unmoved car at frame 1 (12 voxels,
    # 8 of them true) and 1 column at frame 2 (4 voxels, none true), then none: DAF = 8 / (96 + 4 + 4).
    assert unmoved.result()["daf"] == pytest.approx(100.0 * 8 / 104)
    assert unmoved.result()["f_iou"] < 100.0


def test_surface_fidelity_sees_terrain_turned_into_road() -> None:
    clip = crash_clip()
    clip.semantics[HISTORY:, :, :, 0] = 14  # the ground of the future is terrain (an off-road excursion)
    truth = _truth(clip)
    road = truth.copy()
    road[:, :, :, 0] = 11
    half = truth.copy()
    half[3:, :, :, 0] = 11
    results = []
    for prediction in (truth, road, half):
        metrics = RFBMetrics(ANCHOR)
        metrics.update(clip, prediction, clip.ego_poses[HISTORY:])
        results.append(metrics.result())
    assert results[0]["surface"] == pytest.approx(100.0)
    assert results[1]["surface"] == 0.0  # terrain never predicted, road never true: both IoUs 0
    # terrain right in 3 of 6 frames (IoU 50), road never right (IoU 0): mean 25
    assert results[2]["surface"] == pytest.approx(25.0)
    assert results[2]["surface_per_class"] == {
        "driveable_surface": 0.0,
        "other_flat": None,
        "sidewalk": None,
        "terrain": pytest.approx(50.0),
    }
    # obstacles are untouched, so the f-IoU cannot see it
    assert results[1]["f_iou"] == pytest.approx(100.0)
