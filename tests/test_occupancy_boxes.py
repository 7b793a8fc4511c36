"""Box rasterisation and the ego channel, against voxel counts computed by hand."""

import numpy as np
import pytest

from adr1.occupancy import OCC3D, TINY, box_columns, box_voxels, box_z_range, rasterise_boxes, stamp_ego

# OCC3D: column centres at odd multiples of 0.2 m (..., -0.2, 0.2, 0.6, ...), index i has centre
# -40 + (i + 0.5) * 0.4, so 0.2 m is index 100; z level k has centre -1 + (k + 0.5) * 0.4.


def test_box_centred_on_a_voxel_centre_covers_whole_voxels():
    # x in [-0.8, 1.2]: centres -0.6..1.0 (5); y in [-0.4, 0.8]: -0.2, 0.2, 0.6 (3);
    # z in (-0.6, 0.4]: centres -0.4, 0.0, 0.4 (levels 1, 2, 3).
    ix, iy, iz = box_voxels(OCC3D, np.array([0.2, 0.2, -0.1]), np.array([2.0, 1.2, 1.0]), 0.0)
    assert ix.size == 5 * 3 * 3
    assert set(ix.tolist()) == {98, 99, 100, 101, 102}
    assert set(iy.tolist()) == {99, 100, 101}
    assert set(iz.tolist()) == {1, 2, 3}


def test_box_centred_on_a_voxel_boundary_covers_exactly_its_size():
    # Centred at the voxel corner (0, 0): the edges x = +-1.0 and y = +-0.6 pass through
    # column centres; the footprint test is half-open (-L/2 <= along < L/2), so x has
    # centres -1.0..0.6 (5 columns, 97..101) and y -0.6..0.2 (3 columns, 98..100): exactly
    # 2.0 m x 1.2 m of columns; z as above (3 levels).
    ix, iy, iz = box_voxels(OCC3D, np.array([0.0, 0.0, -0.1]), np.array([2.0, 1.2, 1.0]), 0.0)
    assert ix.size == 5 * 3 * 3 == 45
    assert set(ix.tolist()) == set(range(97, 102))
    assert set(iy.tolist()) == set(range(98, 101))


def test_boxes_touching_along_column_centres_share_no_voxel():
    a = set(zip(*box_columns(OCC3D, -1.0, 0.0, 0.0, 2.0, 1.2)))
    b = set(zip(*box_columns(OCC3D, 1.0, 0.0, 0.0, 2.0, 1.2)))
    assert len(a) == len(b) == 15
    assert not a & b


def test_rotated_box_has_the_transposed_footprint():
    ix, iy = box_columns(OCC3D, 0.2, 0.2, 0.0, 2.0, 1.2)
    rx, ry = box_columns(OCC3D, 0.2, 0.2, np.pi / 2, 2.0, 1.2)
    assert sorted(zip(rx.tolist(), ry.tolist())) == sorted(zip(iy.tolist(), ix.tolist()))
    assert set(rx.tolist()) == {99, 100, 101} and set(ry.tolist()) == {98, 99, 100, 101, 102}


def test_box_outside_the_grid_covers_nothing():
    ix, _, _ = box_voxels(OCC3D, np.array([100.0, 0.0, 0.0]), np.array([4.0, 2.0, 1.5]), 0.3)
    assert ix.size == 0
    ix, _, _ = box_voxels(OCC3D, np.array([0.0, 0.0, 20.0]), np.array([4.0, 2.0, 1.5]), 0.0)
    assert ix.size == 0
    volume = np.zeros(OCC3D.shape, dtype=np.uint8)
    rasterise_boxes(volume, OCC3D, np.array([[100.0, 0.0, 0.0]]), np.array([[4.0, 2.0, 1.5]]), np.array([0.0]), 4)
    assert not volume.any()


@pytest.mark.parametrize(
    ("bottom", "top", "expected"),
    [
        (-0.6, 0.2, (1, 3)),  # centres -0.4 and 0.0; the bottom bound is exclusive, the top inclusive
        (-0.6, 0.4, (1, 4)),  # 0.4 is a centre and the top is inclusive
        (-0.6, -0.5, (1, 2)),  # thinner than a voxel: the level holding the middle, -0.55 m
        (5.0, 8.0, (15, 16)),  # clipped at the top: only the centre 5.2 m
        (10.0, 11.0, (0, 0)),  # above the grid
        (-5.0, -3.0, (0, 0)),  # below the grid
    ],
)
def test_box_z_range_boundaries(bottom, top, expected):
    assert box_z_range(OCC3D, bottom, top) == expected


def test_navsim_ego_at_the_origin_on_occ3d():
    ego = stamp_ego(OCC3D, np.zeros((1, 3)))[0]
    levels = np.nonzero(ego.any(axis=(0, 1)))[0]
    # Body from -0.6 to 1.177 m: centres -0.4, 0.0, 0.4, 0.8 (levels 1..4); never level 0.
    assert levels.tolist() == [1, 2, 3, 4]
    # x in [-1.127, 4.049]: centres -1.0..3.8 (13 columns); y in +-1.1485: +-0.2, +-0.6, +-1.0 (6).
    assert ego.sum() == 13 * 6 * 4


def test_navsim_ego_at_the_origin_on_tiny():
    ego = stamp_ego(TINY, np.zeros((1, 3)))[0]
    # TINY centres -0.6, 0.2, 1.0, 1.8 m: (-0.6, 1.177] holds 0.2 and 1.0 (levels 1, 2).
    assert np.nonzero(ego.any(axis=(0, 1)))[0].tolist() == [1, 2]
    assert not ego[:, :, 0].any()


def test_stamp_ego_rejects_bad_poses():
    with pytest.raises(ValueError, match="NaN"):
        stamp_ego(OCC3D, np.array([[0.0, np.nan, 0.0]]))
    with pytest.raises(ValueError, match="shape"):
        stamp_ego(OCC3D, np.zeros(3))
    with pytest.raises(ValueError, match="shape"):
        stamp_ego(OCC3D, np.zeros((2, 2)))


def test_stamp_ego_follows_the_pose():
    ego = stamp_ego(OCC3D, np.array([[0.0, 0.0, 0.0], [4.0, 0.0, 0.0]]))
    # A 4 m move along x is exactly 10 columns.
    assert np.array_equal(ego[1, 10:], ego[0, :-10])
