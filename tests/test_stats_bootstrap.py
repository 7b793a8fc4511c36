"""The log bootstrap on cases with known answers."""

import numpy as np
import pytest

from adr1.stats import Interval, mean_interval, paired_mean_difference, ratio_interval, unit_index, unit_weights


def test_weights_draw_every_unit_count_once_per_resample():
    w = unit_weights(5, resamples=300, seed=1)
    assert w.shape == (300, 5)
    np.testing.assert_array_equal(w.sum(axis=1), 5)
    assert w.min() >= 0


def test_two_logs_zero_and_one_give_the_whole_range():
    # Resampled means are 0, 1/2, 1 with probabilities 1/4, 1/2, 1/4: the 95 % interval is [0, 1].
    iv = mean_interval([0.0, 1.0], ["a", "b"])
    assert (iv.value, iv.low, iv.high, iv.units) == (0.5, 0.0, 1.0, 2)


def test_identical_logs_give_a_zero_width_interval():
    iv = mean_interval([0.7] * 12, [f"log{i // 3}" for i in range(12)])
    assert iv.value == pytest.approx(0.7) and iv.low == pytest.approx(0.7) and iv.high == pytest.approx(0.7)
    assert iv.units == 4


def test_items_of_one_log_move_together():
    # Two logs of 100 identical items each: resampling items would give a tiny interval, resampling logs [0, 1].
    values = [0.0] * 100 + [1.0] * 100
    iv = mean_interval(values, ["a"] * 100 + ["b"] * 100)
    assert (iv.low, iv.high) == (0.0, 1.0)


def test_width_of_a_mean_of_many_independent_logs_matches_the_normal_theory():
    values = np.random.default_rng(0).normal(size=400)
    iv = mean_interval(values, [str(i) for i in range(400)], resamples=4000)
    assert iv.high - iv.low == pytest.approx(2 * 1.96 / np.sqrt(400), rel=0.1)
    assert iv.low < iv.value < iv.high


def test_ratio_interval_sums_before_dividing():
    iv = ratio_interval(np.array([1.0, 3.0]), np.array([2.0, 6.0]))
    assert iv.value == pytest.approx(0.5) and iv.low == pytest.approx(0.5) and iv.high == pytest.approx(0.5)


def test_ratio_leaves_out_resamples_with_nothing_to_divide():
    iv = ratio_interval(np.array([1.0, 0.0]), np.array([1.0, 0.0]))
    assert (iv.value, iv.low, iv.high) == (1.0, 1.0, 1.0)


def test_paired_difference_of_a_constant_shift_is_exact():
    a = np.linspace(0.0, 1.0, 30)
    iv = paired_mean_difference(a + 0.1, a, [f"log{i % 6}" for i in range(30)])
    assert iv.value == pytest.approx(0.1) and iv.low == pytest.approx(0.1) and iv.high == pytest.approx(0.1)
    assert iv.excludes_zero()


def test_round_trip_and_scaling():
    iv = Interval(0.5, 0.25, 0.75, 3)
    assert Interval.from_dict(iv.to_dict()) == iv
    assert iv.scaled(100).to_dict()["high"] == 75.0
    with pytest.raises(ValueError, match=r"pdm\.json: not an interval"):
        Interval.from_dict({"value": 1.0}, "pdm.json")


def test_unit_index_is_order_free_and_bad_input_is_refused():
    index, names = unit_index(["b", "a", "b"])
    assert names == ["a", "b"] and index.tolist() == [1, 0, 1]
    with pytest.raises(ValueError, match="one unit per value"):
        mean_interval([1.0, 2.0], ["a"])
    with pytest.raises(ValueError, match="finite"):
        mean_interval([float("nan")], ["a"])
    with pytest.raises(ValueError, match="at least one unit"):
        unit_weights(0)


def test_one_log_gives_no_bounds():
    # Every resample of one log is that log again: no statement about another log can be made.
    iv = mean_interval([0.2, 0.4], ["only", "only"])
    assert iv.value == pytest.approx(0.3) and np.isnan(iv.low) and np.isnan(iv.high) and not iv.excludes_zero()
    d = iv.to_dict()
    assert d["low"] is None and d["high"] is None
    assert np.isnan(Interval.from_dict(d).high)
