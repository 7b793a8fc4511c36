"""IoU accumulators: sums over the benchmark, classes left out, regions."""

from __future__ import annotations

import numpy as np
import pytest

from adr1.occupancy import FREE, GridSpec
from adr1.occupancy.iou import BinaryIoU, SemanticIoU, percent

GRID = GridSpec(shape=(8, 8, 4), voxel=(1.0, 1.0, 1.0), range_min=(-4.0, -4.0, -1.0), name="test8")


def _road() -> np.ndarray:
    volume = np.full(GRID.shape, FREE, np.uint8)
    volume[..., 0] = 11
    return volume


def _clip_pair(true_cars: int, predicted_cars: int) -> tuple[np.ndarray, np.ndarray]:
    """Truth with ``true_cars`` car voxels in a row at z 1; prediction with the first ``predicted_cars`` of them."""
    truth, pred = _road(), _road()
    truth[:true_cars, 0, 1] = 4
    pred[:predicted_cars, 0, 1] = 4
    return pred, truth


def test_benchmark_iou_sums_over_clips_rather_than_averaging_clips() -> None:
    clips = [_clip_pair(1, 1), _clip_pair(8, 1)]  # car IoU 1/1 and 1/8
    summed = SemanticIoU(classes=[4])
    per_clip = []
    for pred, truth in clips:
        summed.update(pred, truth)
        one = SemanticIoU(classes=[4])
        one.update(pred, truth)
        per_clip.append(one.result())
    assert per_clip == [pytest.approx(100.0), pytest.approx(12.5)]
    assert np.mean(per_clip) == pytest.approx(56.25)
    assert summed.result() == pytest.approx(100.0 * 2 / 9)  # (1 + 1) / (1 + 8)
    assert summed.intersection[4] == 2 and summed.union[4] == 9


def test_classes_absent_from_prediction_and_truth_are_left_out() -> None:
    pred, truth = _clip_pair(8, 4)
    pred[5, 5, 2] = 7  # a pedestrian only in the prediction: IoU 0, but it counts
    iou = SemanticIoU()
    iou.update(pred, truth)
    per_class = iou.per_class()
    assert per_class["car"] == pytest.approx(50.0)
    assert per_class["driveable_surface"] == pytest.approx(100.0)
    assert per_class["pedestrian"] == 0.0
    assert per_class["bus"] is None and per_class["vegetation"] is None
    assert "free" not in per_class
    assert iou.result() == pytest.approx((50.0 + 100.0 + 0.0) / 3)
    assert SemanticIoU().result() is None


def test_semantic_iou_refuses_bad_input() -> None:
    iou = SemanticIoU()
    with pytest.raises(ValueError, match="differ in shape"):
        iou.update(np.zeros((2, 3), np.uint8), np.zeros((3, 2), np.uint8))
    with pytest.raises(ValueError, match="out of range"):
        iou.update(np.full((2, 2), 18, np.uint8), np.zeros((2, 2), np.uint8))


def test_binary_iou_counts_only_inside_the_region() -> None:
    pred = np.zeros((4, 4), bool)
    truth = np.zeros((4, 4), bool)
    truth[0, :] = True
    pred[0, :2] = True
    pred[3, 3] = True  # outside the region
    region = np.zeros((4, 4), bool)
    region[:2] = True
    iou = BinaryIoU()
    iou.update(pred, truth, region)
    assert (iou.intersection, iou.union) == (2, 4)
    assert iou.result() == pytest.approx(50.0)
    iou.update(pred, truth)
    assert (iou.intersection, iou.union) == (4, 9)
    assert BinaryIoU().result() is None
    assert percent(1, 0) is None and percent(1, 4) == 25.0


def test_merged_accumulators_equal_one_that_saw_everything() -> None:
    pairs = [_clip_pair(3, 2), _clip_pair(8, 5), _clip_pair(1, 0)]
    whole, left, right = SemanticIoU(), SemanticIoU(), SemanticIoU()
    for n, (pred, truth) in enumerate(pairs):
        whole.update(pred, truth)
        (left if n < 2 else right).update(pred, truth)
    left.merge(right)
    np.testing.assert_array_equal(left.union, whole.union)
    assert left.result() == whole.result() == pytest.approx((100.0 * 7 / 12 + 100.0) / 2)
    a, b = BinaryIoU(), BinaryIoU()
    a.update(np.ones(3, bool), np.array([True, False, False]))
    b.update(np.ones(2, bool), np.ones(2, bool))
    a.merge(b)
    assert (a.intersection, a.union) == (3, 5)
