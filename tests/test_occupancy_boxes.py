"""Box rasterisation and the ego channel, against voxel counts computed by hand."""

import numpy as np
import pytest

from adr1.occupancy import (
    OCC3D,
    TINY,
    GridSpec,
    box_columns,
    box_columns_batch,
    box_voxels,
    box_z_range,
    ego_body_levels,
    ego_footprints,
    rasterise_boxes,
    stamp_ego,
)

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
    ix, iy, _ = box_voxels(OCC3D, np.array([0.0, 0.0, -0.1]), np.array([2.0, 1.2, 1.0]), 0.0)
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


COARSE = GridSpec((20, 20, 4), (3.0, 3.0, 1.0), (-30.0, -30.0, -1.0), name="coarse")


@pytest.mark.parametrize("grid", [OCC3D, TINY, COARSE], ids=lambda g: g.name)
def test_box_columns_batch_equals_box_columns_box_by_box(grid):
    # Mixed sizes in one batch (the window is the largest diagonal), boxes too small for any
    # column centre, boxes across the grid's edge or wholly outside it, edges on column centres.
    rng = np.random.default_rng(5)
    n = 400
    centers = rng.uniform(-45.0, 45.0, (n, 2))
    yaws = rng.uniform(-4.0, 4.0, n)
    lengths = rng.choice([0.0, 0.3, 0.8, 2.0, 5.176, 12.0], n)
    widths = rng.choice([0.3, 0.8, 2.297], n)
    centers[:60] = np.round(centers[:60] / grid.voxel[0]) * grid.voxel[0]
    yaws[:60] = 0.0
    got = box_columns_batch(grid, centers, yaws, lengths, widths)
    for b in range(n):
        want = box_columns(grid, *centers[b], yaws[b], lengths[b], widths[b])
        for g, w in zip(got.columns(b), want):
            np.testing.assert_array_equal(g, w)
    np.testing.assert_array_equal(got.box, np.repeat(np.arange(n), got.counts))
    assert got.counts.min() == 0 and (got.counts == 1).any()  # some boxes fall off the grid, some take their centre column


def test_box_too_small_for_a_column_centre_takes_the_column_holding_its_centre():
    # TINY column centres are 0.4 m off the multiples of 0.8 m: a 0.3 m box at (0.1, 0.1) holds
    # none and takes column floor(40.1 / 0.8) = 50 in x and y; the same box outside the grid
    # takes nothing; a 1.6 m x 0.8 m box at (0.4, 0.4) holds centres x in {-0.4, 0.4}, y = 0.4.
    cols = box_columns_batch(TINY, np.array([[0.1, 0.1], [50.0, 0.0], [0.4, 0.4]]), np.zeros(3), [0.3, 0.3, 1.6], [0.3, 0.3, 0.8])
    assert cols.counts.tolist() == [1, 0, 2]
    assert [c.tolist() for c in cols.columns(0)] == [[50], [50]]
    assert [c.tolist() for c in cols.columns(2)] == [[49, 50], [50, 50]]


def test_box_columns_batch_gathers_and_sums_per_box():
    volumes = np.arange(2 * 100 * 100 * 8).reshape(2, 100, 100, 8)
    cols = box_columns_batch(TINY, np.array([[0.4, 0.4], [0.4, 0.4]]), np.zeros(2), 1.6, 0.8)
    columns = cols.gather(volumes)  # box b reads frame b
    assert columns.shape == (4, 8)
    np.testing.assert_array_equal(columns[2], volumes[1, 49, 50])
    np.testing.assert_array_equal(cols.per_box(np.array([1.0, 2.0, 3.0, 4.0])), [3.0, 7.0])


def test_box_columns_batch_rejects_bad_boxes():
    with pytest.raises(ValueError, match="finite"):
        box_columns_batch(TINY, np.array([[0.0, np.nan]]), np.zeros(1), 1.0, 1.0)
    with pytest.raises(ValueError, match="lengths"):
        box_columns_batch(TINY, np.zeros((2, 2)), np.zeros(2), np.ones(3), 1.0)


def test_ego_footprints_and_body_levels_make_the_stamp():
    poses = np.array([[0.0, 0.0, 0.0], [4.0, 0.0, 0.0], [-3.0, 2.0, 0.7]])
    base = np.array([-0.6, -0.2, 0.3])
    fp = ego_footprints(OCC3D, poses)
    assert fp.counts[:2].tolist() == [13 * 6, 13 * 6]  # as in test_navsim_ego_at_the_origin_on_occ3d
    body = ego_body_levels(OCC3D, base)
    assert np.nonzero(body[0])[0].tolist() == [1, 2, 3, 4]
    ego = stamp_ego(OCC3D, poses, base_z=base)
    for t in range(3):
        ix, iy = fp.columns(t)
        want = np.zeros(OCC3D.shape, dtype=bool)
        want[ix[:, None], iy[:, None], np.nonzero(body[t])[0][None, :]] = True
        np.testing.assert_array_equal(ego[t], want)
