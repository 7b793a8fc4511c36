"""The rigid warp O'(v') = O(T v') and its pose helpers, on hand-computable cases."""

import numpy as np
import pytest

from adr1.occupancy import (
    FREE,
    OCC3D,
    TINY,
    GridMismatchError,
    GridSpec,
    anchor_transforms,
    compose_poses,
    invert_transform,
    matrix_from_quaternion,
    matrix_to_pose,
    pose_to_matrix,
    relative_pose,
    se2_matrix,
    transform_points,
    warp_sequence,
    warp_volume,
)

# 10 x 10 x 4 voxels of 1 m; index i has centre -5 + i + 0.5 along x and y, z centre k + 0.5.
SMALL = GridSpec(shape=(10, 10, 4), voxel=(1.0, 1.0, 1.0), range_min=(-5.0, -5.0, 0.0), name="small")


def random_semantics(grid: GridSpec, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 18, size=grid.shape, dtype=np.uint8)


def test_identity_warp_returns_the_input():
    volume = random_semantics(SMALL)
    for method in ("auto", "general"):
        warped, valid = warp_volume(volume, SMALL, np.eye(4), FREE, method=method)
        assert np.array_equal(warped, volume) and valid.all()


def test_quarter_turn_moves_a_marked_voxel_to_the_hand_computed_index():
    volume = np.full(SMALL.shape, FREE, dtype=np.uint8)
    volume[7, 4, 1] = 4  # centre (2.5, -0.5, 1.5) in the input frame
    warped, valid = warp_volume(volume, SMALL, pose_to_matrix(0.0, 0.0, np.pi / 2), FREE)
    # The output frame is the input frame turned +90 deg, so the input point (2.5, -0.5)
    # sits at (y, -x) = (-0.5, -2.5) in the output frame: index (4, 2).
    assert np.argwhere(warped == 4).tolist() == [[4, 2, 1]]
    assert valid.all()


def test_whole_voxel_translation_shifts_and_marks_the_uncovered_border_invalid():
    volume = random_semantics(SMALL, seed=1)
    warped, valid = warp_volume(volume, SMALL, pose_to_matrix(2.0, 0.0, 0.0), FREE)
    # Output voxel i samples input i + 2: the last two x slices fall outside the input.
    assert np.array_equal(warped[:8], volume[2:])
    assert valid[:8].all() and not valid[8:].any()
    assert (warped[8:] == FREE).all()


def test_integer_z_translation_shifts_levels():
    volume = random_semantics(SMALL, seed=2)
    warped, valid = warp_volume(volume, SMALL, pose_to_matrix(0.0, 0.0, 0.0, z=1.0), FREE)
    assert np.array_equal(warped[:, :, :3], volume[:, :, 1:])
    assert valid[:, :, :3].all() and not valid[:, :, 3].any()


def test_round_trip_recovers_labels_wherever_valid():
    volume = random_semantics(SMALL, seed=3)
    a_to_b = pose_to_matrix(2.0, -3.0, np.pi / 2, z=1.0)
    there, valid_there = warp_volume(volume, SMALL, a_to_b, FREE)
    back, valid_back = warp_volume(there, SMALL, invert_transform(a_to_b), FREE)
    kept, _ = warp_volume(valid_there, SMALL, invert_transform(a_to_b), False)
    ok = valid_back & kept
    assert ok.sum() > 0.3 * ok.size
    assert np.array_equal(back[ok], volume[ok])


def test_planar_fast_path_and_general_path_agree():
    volume = random_semantics(OCC3D, seed=4)
    transform = pose_to_matrix(1.3, -0.7, np.deg2rad(7.0))
    fast, fast_valid = warp_volume(volume, OCC3D, transform, FREE, method="planar")
    full, full_valid = warp_volume(volume, OCC3D, transform, FREE, method="general")
    assert np.array_equal(fast, full) and np.array_equal(fast_valid, full_valid)
    assert 0 < (~fast_valid).sum() < fast_valid.size


def test_general_path_handles_a_tilt():
    volume = random_semantics(SMALL, seed=5)
    roll = np.eye(4)
    roll[1:3, 1:3] = [[0.0, -1.0], [1.0, 0.0]]  # +90 deg about x: (x, y, z) -> (x, -z, y)
    roll[2, 3] = 2.0
    with pytest.raises(ValueError, match="planar"):
        warp_volume(volume, SMALL, roll, FREE, method="planar")
    warped, valid = warp_volume(volume, SMALL, roll, FREE)
    # Output centre (0.5, -0.5, 0.5) -> input (0.5, -0.5, -0.5 + 2) = index (5, 4, 1).
    assert valid[5, 4, 0] and warped[5, 4, 0] == volume[5, 4, 1]


def test_warp_onto_another_grid_and_dtypes():
    ids = np.zeros(OCC3D.shape, dtype=np.int32)
    ids[100:102, 100:102, 2:4] = 7  # one 0.8 m cube: exactly TINY voxel (50, 50, 1)
    warped, valid = warp_volume(ids, OCC3D, np.eye(4), 0, out_grid=TINY)
    assert warped.dtype == np.int32 and warped.shape == TINY.shape and valid.all()
    assert np.argwhere(warped == 7).tolist() == [[50, 50, 1]]
    mask = ids > 0
    warped_mask, _ = warp_volume(mask, OCC3D, pose_to_matrix(0.8, 0.0, 0.0), False)
    assert warped_mask.dtype == np.bool_ and warped_mask.sum() == mask.sum()
    assert warped_mask[98:100, 100:102, 2:4].all()


def test_warp_rejects_bad_input():
    volume = random_semantics(SMALL)
    with pytest.raises(GridMismatchError):
        warp_volume(volume[:5], SMALL, np.eye(4), FREE)
    with pytest.raises(ValueError, match="4x4"):
        warp_volume(volume, SMALL, np.eye(3), FREE)
    with pytest.raises(ValueError, match="rotation"):
        warp_volume(volume, SMALL, np.diag([2.0, 1.0, 1.0, 1.0]), FREE)
    with pytest.raises(ValueError, match="NaN"):
        warp_volume(volume, SMALL, np.full((4, 4), np.nan), FREE)
    with pytest.raises(ValueError, match="fill"):
        warp_volume(volume, SMALL, np.eye(4), -1)


def test_warp_sequence_matches_per_frame_warps():
    volumes = np.stack([random_semantics(SMALL, seed=s) for s in (6, 7)])
    transforms = np.stack([np.eye(4), pose_to_matrix(1.0, 1.0, np.pi)])
    warped, valid = warp_sequence(volumes, SMALL, transforms, FREE)
    assert warped.shape == valid.shape == (2, *SMALL.shape)
    for t in range(2):
        w, v = warp_volume(volumes[t], SMALL, transforms[t], FREE)
        assert np.array_equal(warped[t], w) and np.array_equal(valid[t], v)
    with pytest.raises(ValueError, match="transforms"):
        warp_sequence(volumes, SMALL, transforms[:1], FREE)


def test_quaternion_of_a_yaw_only_rotation():
    yaw = 0.3
    m = matrix_from_quaternion([1.0, 2.0, 3.0], [np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])
    assert np.allclose(m, pose_to_matrix(1.0, 2.0, yaw, z=3.0), atol=1e-12)
    assert np.allclose(matrix_from_quaternion([0, 0, 0], [2.0, 0, 0, 0]), np.eye(4))  # normalised
    with pytest.raises(ValueError, match="invalid pose"):
        matrix_from_quaternion([0, 0, 0], [0, 0, 0, 0])


def test_pose_helpers():
    base = np.array([10.0, 5.0, np.pi / 2])
    # A point 1 m ahead of a pose facing +y lies 1 m further along +y.
    assert np.allclose(transform_points(base, np.array([1.0, 0.0])), [10.0, 6.0])
    assert np.allclose(compose_poses(base, np.array([1.0, 0.0, np.pi / 2])), [10.0, 6.0, np.pi])
    pose = np.array([12.0, 4.0, 0.1])
    assert np.allclose(compose_poses(base, relative_pose(base, pose)), pose)
    assert np.allclose(relative_pose(base, np.array([10.0, 7.0, np.pi / 2])), [2.0, 0.0, 0.0])
    assert np.allclose(matrix_to_pose(pose_to_matrix(*pose)), pose)
    assert np.allclose(matrix_to_pose(se2_matrix(pose)), pose)
    m = pose_to_matrix(1.0, 2.0, 0.7, z=0.5)
    assert np.allclose(invert_transform(m) @ m, np.eye(4))
    assert np.allclose(transform_points(m, np.array([[0.0, 0.0, 0.0]])), [[1.0, 2.0, 0.5]])
    with pytest.raises(ValueError, match="bottom row"):
        transform_points(np.array([[1.0, 2.0, 0.0], [3.0, 4.0, 0.0], [5.0, 6.0, 0.0]]), np.zeros(2))  # three poses


def test_anchor_transforms_bring_a_static_object_to_its_anchor_position():
    # Anchor ego at world (10, 0), frame k's ego at world (12, 0), both facing +x.
    world_from_ego = np.stack([pose_to_matrix(10.0, 0.0, 0.0), pose_to_matrix(12.0, 0.0, 0.0)])
    transforms = anchor_transforms(world_from_ego, anchor_index=0)
    assert np.allclose(transforms[0], np.eye(4))
    assert np.allclose(transform_points(transforms[1], np.zeros(3)), [-2.0, 0.0, 0.0])
    # A static object at world (13.5, 0.5) is at (1.5, 0.5) in frame k and (3.5, 0.5) in the anchor frame.
    frame_k = np.full(SMALL.shape, FREE, dtype=np.uint8)
    frame_k[6, 5, 0] = 1
    warped, _ = warp_volume(frame_k, SMALL, transforms[1], FREE)
    assert np.argwhere(warped == 1).tolist() == [[8, 5, 0]]
    assert np.allclose(anchor_transforms(world_from_ego, -1)[1], np.eye(4))
    with pytest.raises(ValueError, match="anchor_index"):
        anchor_transforms(world_from_ego, 2)


def test_real_frame_survives_four_quarter_turns(occ3d_sample):
    semantics = np.load(occ3d_sample)["semantics"]
    # The Occ3D grid is symmetric about the ego, so a quarter turn maps it onto itself.
    out, valid = semantics, np.ones(OCC3D.shape, dtype=bool)
    for _ in range(4):
        out, v = warp_volume(out, OCC3D, pose_to_matrix(0.0, 0.0, np.pi / 2), FREE)
        valid &= v
    assert valid.all() and np.array_equal(out, semantics)
    turned, _ = warp_volume(semantics, OCC3D, pose_to_matrix(0.0, 0.0, np.pi / 2), FREE)
    assert np.array_equal(np.bincount(turned.ravel(), minlength=18), np.bincount(semantics.ravel(), minlength=18))
