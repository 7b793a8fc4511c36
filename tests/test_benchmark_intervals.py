"""RFB log-bootstrap intervals and the paired comparison of two results, on hand-made per-clip counts."""

from __future__ import annotations

import copy
from typing import Any

import pytest

from adr1.benchmark import compare_rfb, headline_intervals


def _record(
    clip_id: str, log: str, failure_type: str, f_iou: tuple[int, int], daf: tuple[float, int] = (0.0, 0), penalty: float | None = 0.0
) -> dict[str, Any]:
    """A clip whose only counts are its f-IoU intersection / union and its DAF sum / instances."""
    return {
        "id": clip_id,
        "log": log,
        "failure_type": failure_type,
        "g_iou": {"intersection": [0] * 17, "union": [0] * 17},
        "f_iou": {"intersection": f_iou[0], "union": f_iou[1]},
        "daf": {"iou_sum": daf[0], "instances": daf[1]},
        "surface": {"intersection": [0] * 4, "union": [0] * 4},
        "safety_penalty": penalty,
    }


def _result(records: list[dict[str, Any]], model: str = "m", frame: str = "ego") -> dict[str, Any]:
    return {
        "model": model,
        "dataset": {"path": "/pool"},
        "frame": frame,
        "config": {"frame": frame, "risk_threshold": 1.0},
        "per_clip": records,
    }


RECORDS = [
    _record("a1", "log-a", "static", (1, 2), (0.5, 1), 2.0),
    _record("b1", "log-b", "static", (3, 4), (1.0, 1), 0.0),
    _record("s1", "log-a", "none", (0, 0)),
]


def test_intervals_resample_logs_and_sum_counts_before_dividing() -> None:
    out = headline_intervals(RECORDS, threshold=1.0)
    failure = out["failure"]
    assert (failure["clips"], failure["logs"]) == (2, 2)
    f = failure["f_iou"]
    # summed: 4 / 6; a resample draws log a twice (1/2), log b twice (3/4) or both (4/6)
    assert f["value"] == pytest.approx(100 * 4 / 6) and f["units"] == 2
    assert 50.0 <= f["low"] <= f["value"] <= f["high"] <= 75.0
    assert failure["daf"]["value"] == pytest.approx(75.0) and failure["risk_flagged"]["value"] == pytest.approx(50.0)
    assert failure["g_iou"] is None and failure["surface"] is None  # nothing to measure
    assert out["static"]["f_iou"] == f and out["dynamic"]["clips"] == 0 and out["dynamic"]["f_iou"] is None
    assert out["safe"]["clips"] == 1 and out["safe"]["f_iou"] is None


def test_a_paired_comparison_differences_the_metric_on_common_clips() -> None:
    worse = copy.deepcopy(RECORDS)
    worse[0]["f_iou"] = {"intersection": 0, "union": 2}
    extra = _record("c1", "log-c", "static", (9, 9))
    diff = compare_rfb(_result([*RECORDS, extra], "a"), _result(worse, "b"), labels=("A.json", "B.json"))
    assert (diff["a"], diff["b"], diff["clips"], diff["logs"], diff["frame"]) == ("A.json", "B.json", 3, 2, "ego")
    f = diff["groups"]["failure"]["f_iou"]
    # c1 is not in B, so it is left out: A 4/6, B 3/6 on the common clips
    assert f["value"] == pytest.approx(100 * (4 / 6 - 3 / 6))
    # resamples: log a twice (1/2 - 0/2), log b twice (3/4 - 3/4), both (4/6 - 3/6)
    assert 0.0 <= f["low"] <= f["value"] <= f["high"] <= 50.0
    same = compare_rfb(_result(RECORDS), _result(RECORDS))["groups"]["static"]["daf"]
    assert same["value"] == same["low"] == same["high"] == 0.0


def test_a_comparison_refuses_what_cannot_be_paired() -> None:
    other = [_record("z1", "log-z", "static", (1, 1))]
    with pytest.raises(ValueError, match=r"A\.json and B\.json: no clip in common"):
        compare_rfb(_result(RECORDS), _result(other), labels=("A.json", "B.json"))
    with pytest.raises(ValueError, match="different frames"):
        compare_rfb(_result(RECORDS), _result(RECORDS, frame="anchor"))
    changed = _result(RECORDS)
    changed["config"] = {**changed["config"], "risk_threshold": 2.0}
    with pytest.raises(ValueError, match=r"different RFB configurations \(differing keys \['risk_threshold'\]\)"):
        compare_rfb(_result(RECORDS), changed)
    moved = copy.deepcopy(RECORDS)
    moved[0]["log"] = "log-x"
    with pytest.raises(ValueError, match="clip 'a1' has log/failure type"):
        compare_rfb(_result(RECORDS), _result(moved))
    old = _result(RECORDS)
    del old["per_clip"]
    with pytest.raises(ValueError, match=r"old\.json: holds no per_clip counts"):
        compare_rfb(old, _result(RECORDS), labels=("old.json", "new.json"))
    broken = copy.deepcopy(RECORDS)
    del broken[1]["f_iou"]["union"]
    with pytest.raises(ValueError, match=r"per_clip\[1\]: field 'f_iou.union' is missing"):
        compare_rfb(_result(RECORDS), _result(broken))
