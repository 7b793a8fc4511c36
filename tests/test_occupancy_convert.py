"""Grid conversion: class-priority pooling, masks, instances and mismatch errors."""

import numpy as np
import pytest

from adr1.occupancy import (
    FREE,
    OCC3D,
    TINY,
    GridMismatchError,
    GridSpec,
    conversion_factors,
    convert_instances,
    convert_mask,
    convert_semantics,
)

CAR, BUS, TRUCK, ROAD, SIDEWALK = 4, 3, 10, 11, 13


def one_block(labels: list[int]) -> np.ndarray:
    """An OCC3D volume of free space whose 2x2x2 block at TINY voxel (0, 0, 0) holds ``labels``."""
    volume = np.full(OCC3D.shape, FREE, dtype=np.uint8)
    volume[:2, :2, :2] = np.array(labels, dtype=np.uint8).reshape(2, 2, 2)
    return volume


def pooled(labels: list[int]) -> int:
    return int(convert_semantics(one_block(labels), OCC3D, TINY)[0, 0, 0])


def test_factors_between_the_presets():
    assert conversion_factors(OCC3D, TINY) == ((2, 2, 2), (1, 1, 1))
    assert conversion_factors(TINY, OCC3D) == ((1, 1, 1), (2, 2, 2))


def test_one_car_voxel_among_road_pools_to_car():
    assert pooled([CAR] + [ROAD] * 7) == CAR


def test_ground_beats_free():
    assert pooled([ROAD] + [FREE] * 7) == ROAD


def test_majority_within_the_winning_tier_and_ties_to_the_lower_id():
    assert pooled([CAR, CAR, TRUCK] + [ROAD] * 5) == CAR
    assert pooled([TRUCK, TRUCK, CAR] + [FREE] * 5) == TRUCK
    assert pooled([SIDEWALK] * 3 + [ROAD] * 2 + [FREE] * 3) == SIDEWALK
    assert pooled([CAR, CAR, BUS, BUS] + [ROAD] * 4) == BUS
    assert pooled([FREE] * 8) == FREE


def test_round_trip_occ3d_tiny_occ3d():
    rng = np.random.default_rng(0)
    coarse = rng.integers(0, 18, size=(2, *TINY.shape), dtype=np.uint8)
    fine = convert_semantics(coarse, TINY, OCC3D)
    assert fine.shape == (2, *OCC3D.shape) and fine.dtype == np.uint8
    assert np.array_equal(fine[:, 4:6, 2:4, 6:8], np.broadcast_to(coarse[:, 2:3, 1:2, 3:4], (2, 2, 2, 2)))
    back = convert_semantics(fine, OCC3D, TINY)
    assert back.shape == (2, *TINY.shape) and np.array_equal(back, coarse)


def test_mixed_directions_and_same_grid():
    # x: 4 -> 2 voxels (pool pairs), z: 2 -> 4 voxels (repeat), y unchanged.
    src = GridSpec(shape=(4, 1, 2), voxel=(1.0, 1.0, 1.0), range_min=(0.0, 0.0, 0.0))
    dst = GridSpec(shape=(2, 1, 4), voxel=(2.0, 1.0, 0.5), range_min=(0.0, 0.0, 0.0))
    assert conversion_factors(src, dst) == ((2, 1, 1), (1, 1, 2))
    sem = np.array([[[CAR, FREE]], [[ROAD, FREE]], [[FREE, FREE]], [[SIDEWALK, BUS]]], dtype=np.uint8)
    out = convert_semantics(sem, src, dst)
    assert out[:, 0].tolist() == [[CAR, CAR, FREE, FREE], [SIDEWALK, SIDEWALK, BUS, BUS]]
    same = convert_semantics(sem, src, src)
    assert np.array_equal(same, sem) and same is not sem


def test_mask_any_and_all():
    mask = np.zeros((3, *OCC3D.shape), dtype=bool)
    mask[:, 0, 0, 0] = True
    mask[1, :2, :2, :2] = True
    any_ = convert_mask(mask, OCC3D, TINY, reduce="any")
    all_ = convert_mask(mask, OCC3D, TINY, reduce="all")
    assert any_.shape == (3, *TINY.shape)
    assert any_[:, 0, 0, 0].all() and any_.sum() == 3
    assert all_[:, 0, 0, 0].tolist() == [False, True, False] and all_.sum() == 1
    assert convert_mask(all_, TINY, OCC3D).sum() == 8
    with pytest.raises(ValueError, match="reduce"):
        convert_mask(mask, OCC3D, TINY, reduce="most")
    with pytest.raises(ValueError, match="bool"):
        convert_mask(mask.astype(np.uint8), OCC3D, TINY)


def test_instances_take_the_most_frequent_non_zero_id():
    ids = np.zeros(OCC3D.shape, dtype=np.int32)
    ids[:2, :2, :2] = np.array([0, 0, 0, 0, 9, 9, 5, 0]).reshape(2, 2, 2)
    ids[2:4, :2, :2] = np.array([0, 0, 0, 0, 0, 0, 9, 5]).reshape(2, 2, 2)
    out = convert_instances(ids, OCC3D, TINY)
    assert out.dtype == np.int32
    assert out[0, 0, 0] == 9 and out[1, 0, 0] == 5 and out.sum() == 14
    assert not convert_instances(np.zeros(OCC3D.shape, dtype=np.int32), OCC3D, TINY).any()


def test_mismatched_grids_raise():
    shifted = GridSpec(shape=(100, 100, 8), voxel=(0.8, 0.8, 0.8), range_min=(-40.0, -40.0, -2.0))
    with pytest.raises(GridMismatchError, match="lower corners"):
        convert_semantics(np.zeros(OCC3D.shape, dtype=np.uint8), OCC3D, shifted)
    third = GridSpec(shape=(300, 300, 16), voxel=(80 / 300, 80 / 300, 0.4), range_min=(-40.0, -40.0, -1.0))
    with pytest.raises(GridMismatchError, match="not an integer ratio"):
        convert_semantics(np.zeros(OCC3D.shape, dtype=np.uint8), OCC3D, third)
    with pytest.raises(GridMismatchError):
        convert_semantics(np.zeros(TINY.shape, dtype=np.uint8), OCC3D, TINY)
    with pytest.raises(ValueError, match="out of range"):
        convert_semantics(np.full(OCC3D.shape, 18, dtype=np.uint8), OCC3D, TINY)


def test_real_frame_pooling_keeps_every_object_block(occ3d_sample):
    semantics = np.load(occ3d_sample)["semantics"]
    tiny = convert_semantics(semantics, OCC3D, TINY)
    is_object = semantics < 11
    is_object |= (semantics == 15) | (semantics == 16)
    block_has_object = convert_mask(is_object, OCC3D, TINY, reduce="any")
    assert np.array_equal(block_has_object, (tiny < 11) | (tiny == 15) | (tiny == 16))
    # The road is only at z index 0 in the sample, so on TINY it is only at level 0 too.
    assert (tiny == 11).any() and not (tiny[:, :, 1:] == 11).any()
