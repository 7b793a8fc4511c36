"""Extending an imagined future past its horizon: dynamic components move on, everything else holds."""

from __future__ import annotations

import numpy as np
import pytest

from adr1.occupancy import FREE, GridSpec
from adr1.world_model.horizon import displacements, extend_horizon

GRID = GridSpec((20, 10, 4), (0.5, 0.5, 0.5), (0.0, 0.0, 0.0), name="hand")
CAR, PEDESTRIAN, BARRIER, ROAD = 4, 7, 1, 11


def _frame() -> np.ndarray:
    world = np.full(GRID.shape, FREE, dtype=np.uint8)
    world[..., 0] = ROAD
    world[10, 8, 1] = BARRIER
    return world


def test_a_car_moving_two_voxels_a_frame_moves_on_and_the_rest_holds():
    previous, last = _frame(), _frame()
    previous[2:4, 2:4, 1] = CAR
    last[4:6, 2:4, 1] = CAR  # +1 m in x per frame
    out = extend_horizon(np.stack([previous, last])[None], 4, GRID)
    assert out.shape == (1, 4, *GRID.shape)
    np.testing.assert_array_equal(out[0, :2], [previous, last])
    for j, lo in ((2, 6), (3, 8)):
        want = _frame()
        want[lo : lo + 2, 2:4, 1] = CAR
        np.testing.assert_array_equal(out[0, j], want)
    labels, move = displacements(previous, last, GRID)
    np.testing.assert_allclose(move, [[1.0, 0.0]])
    assert labels.max() == 1


def test_unmatched_and_far_components_stay_and_agents_leave_the_grid():
    previous, last = _frame(), _frame()
    last[0:2, 6:8, 1] = PEDESTRIAN  # new: no match before, stays
    previous[14:16, 2:4, 1] = CAR
    last[18:20, 2:4, 1] = CAR  # +2 m a frame: leaves the grid in the next frame
    out = extend_horizon(np.stack([previous, last])[None], 3, GRID)[0, 2]
    assert (out == PEDESTRIAN).sum() == 4 and (out[0:2, 6:8, 1] == PEDESTRIAN).all()
    assert not (out == CAR).any()
    assert out[10, 8, 1] == BARRIER


def test_one_frame_is_held_and_the_horizon_can_only_grow():
    one = _frame()[None, None]
    np.testing.assert_array_equal(extend_horizon(one, 3, GRID)[0], np.repeat(one[0], 3, axis=0))
    two = np.stack([_frame(), _frame()])[None]
    assert extend_horizon(two, 1, GRID).shape[1] == 1
    with pytest.raises(ValueError, match="no imagined frame"):
        extend_horizon(np.zeros((1, 0, *GRID.shape), np.uint8), 2, GRID)


def test_identical_rollouts_share_one_extrapolation():
    previous, last = _frame(), _frame()
    previous[2:4, 2:4, 1] = CAR
    last[3:5, 2:4, 1] = CAR
    sem = np.broadcast_to(np.stack([previous, last]), (3, 2, *GRID.shape))
    out = extend_horizon(sem, 4, GRID)
    assert all(np.array_equal(out[0], out[g]) for g in (1, 2))
