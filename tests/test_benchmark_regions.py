"""V_crit (the swept, dilated ego footprint) and dilated agent boxes, counted by hand."""

from __future__ import annotations

import numpy as np
import pytest

from adr1.benchmark import (
    critical_columns,
    critical_columns_per_frame,
    critical_volume,
    dilated_box_voxels,
    footprint_columns_per_frame,
    sweep_poses,
)
from adr1.occupancy import EgoSpec, GridSpec, ego_columns
from helpers.road_clips import ROAD_GRID

GRID = GridSpec(shape=(12, 8, 4), voxel=(1.0, 1.0, 1.0), range_min=(-4.0, -4.0, -1.0), name="test12")
SMALL_EGO = EgoSpec(length=2.2, width=1.2, height=1.0, rear_axle_to_rear=0.6, wheelbase=1.0)
"""Rear axle 0.5 m behind the box centre."""
STRAIGHT = np.array([[1.0, 0.0, 0.0], [2.0, 0.0, 0.0], [3.0, 0.0, 0.0]])


def test_v_crit_of_a_straight_trajectory() -> None:
    # box centres x 0.5 .. 3.5; grown by 1 m: 4.2 x 3.2 m, so x in [-1.6, 5.6), y in [-1.6, 1.6)
    # column centres x -1.5 .. 5.5 (8 columns, indices 2..9), y -1.5 .. 1.5 (4 columns, indices 2..5)
    columns = critical_columns(GRID, STRAIGHT, spec=SMALL_EGO, margin=1.0)
    expected = np.zeros(GRID.bev_shape, bool)
    expected[2:10, 2:6] = True
    np.testing.assert_array_equal(columns, expected)
    volume = critical_volume(GRID, STRAIGHT, spec=SMALL_EGO, margin=1.0)
    assert volume.shape == GRID.shape and int(volume.sum()) == 8 * 4 * 4  # all heights
    # without the margin: x in [-0.6, 4.6), y in [-0.6, 0.6): 6 x 2 columns
    assert int(critical_columns(GRID, STRAIGHT, spec=SMALL_EGO, margin=0.0).sum()) == 12


def test_v_crit_is_swept_between_poses_and_from_the_start() -> None:
    one_jump = critical_columns(GRID, STRAIGHT[-1:], spec=SMALL_EGO)
    np.testing.assert_array_equal(one_jump, critical_columns(GRID, STRAIGHT, spec=SMALL_EGO))
    later = critical_columns(GRID, STRAIGHT[-1:], start=np.array([2.0, 0.0, 0.0]), spec=SMALL_EGO)
    assert int(later.sum()) == 6 * 4  # centres 2.5 .. 3.5: x in [0.4, 5.6)
    with pytest.raises(ValueError, match="margin"):
        critical_columns(GRID, STRAIGHT, spec=SMALL_EGO, margin=-1.0)


def test_v_crit_covers_every_ego_footprint_of_a_turning_trajectory() -> None:
    yaw = np.linspace(0.1, 0.9, 6)
    trajectory = np.stack([2.0 * np.arange(1, 7) * np.cos(yaw / 2), 2.0 * np.arange(1, 7) * np.sin(yaw / 2), yaw], axis=1)
    columns = critical_columns(ROAD_GRID, trajectory, margin=0.0)
    for pose in trajectory:
        ix, iy = ego_columns(ROAD_GRID, pose)
        assert columns[ix, iy].all()
    wider = critical_columns(ROAD_GRID, trajectory, margin=1.0)
    assert wider[columns].all() and wider.sum() > columns.sum()


def test_sweep_poses_interpolate_position_and_the_short_way_round_in_yaw() -> None:
    poses = sweep_poses(np.array([[1.0, 0.0, np.pi - 0.1], [1.0, 0.0, -np.pi + 0.1]]), np.zeros(3), spacing=0.25)
    # start, four 0.25 m steps to the first pose, one step (no distance) to the second
    np.testing.assert_allclose(poses[:, 0], [0.0, 0.25, 0.5, 0.75, 1.0, 1.0])
    np.testing.assert_allclose(poses[:5, 2], np.arange(5) * (np.pi - 0.1) / 4)
    assert poses[-1, 2] == pytest.approx(-np.pi + 0.1)  # reached through pi (+0.2 rad), not back through 0


def test_dilated_box_voxels() -> None:
    # a 2 x 2 x 1 m box at the origin, grown by 1 m: x, y in [-2, 2) (4 columns each), z in (-1.5, 1.5] (3 levels)
    ix, iy, iz = dilated_box_voxels(GRID, np.zeros(3), np.array([2.0, 2.0, 1.0]), 0.0, margin=1.0)
    assert ix.size == 4 * 4 * 3
    assert (sorted(set(ix.tolist())), sorted(set(iy.tolist())), sorted(set(iz.tolist()))) == ([2, 3, 4, 5], [2, 3, 4, 5], [0, 1, 2])


def test_v_crit_and_footprints_per_frame_move_with_the_ego_frame() -> None:
    anchor = critical_columns_per_frame(GRID, STRAIGHT, spec=SMALL_EGO, margin=1.0)
    assert anchor.shape == (3, *GRID.bev_shape) and (anchor == critical_columns(GRID, STRAIGHT, spec=SMALL_EGO)).all()
    ego = critical_columns_per_frame(GRID, STRAIGHT, frame="ego", spec=SMALL_EGO, margin=1.0)
    # frame k (ego at x = k + 1 m) sees the same region k + 1 columns further back: x indices 2..9 become 1..8, ..
    for k in range(3):
        expected = np.zeros(GRID.bev_shape, bool)
        expected[max(2 - (k + 1), 0) : 10 - (k + 1), 2:6] = True
        np.testing.assert_array_equal(ego[k], expected)
    # the footprint at the commanded pose, and ego-centred always at the origin
    feet = footprint_columns_per_frame(GRID, STRAIGHT, spec=SMALL_EGO)
    for k in range(3):
        ix, iy = ego_columns(GRID, STRAIGHT[k], SMALL_EGO)
        expected = np.zeros(GRID.bev_shape, bool)
        expected[ix, iy] = True
        np.testing.assert_array_equal(feet[k], expected)
    origin = footprint_columns_per_frame(GRID, STRAIGHT, frame="ego", spec=SMALL_EGO)
    ix, iy = ego_columns(GRID, np.zeros(3), SMALL_EGO)
    assert all(origin[k, ix, iy].all() and origin[k].sum() == ix.size for k in range(3))
