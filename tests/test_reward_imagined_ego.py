"""The collision and off-road terms read the imagined ego where a world model imagines one.

The hand grid and ego of tests/test_reward.py: x in [-5, 15), y in [-4, 4) at 0.5 m, z in [-1, 3)
at 0.4 m; the 4 m x 2 m x 1.6 m ego (rear axle 1 m from the rear) at pose (0, 0, 0) fills columns
i in [8, 16), j in [6, 10) at z levels 1..4: 128 voxels. Moved by (dx, dy) it moves by
(2 dx, 2 dy) columns.
"""

from __future__ import annotations

import numpy as np
import pytest

from adr1.occupancy import FREE, EgoSpec, GridSpec, stamp_ego
from adr1.reward import RewardConfig, compute_rewards, reference_rewards

GRID = GridSpec((40, 16, 10), (0.5, 0.5, 0.4), (-5.0, -4.0, -1.0), name="hand")
EGO = EgoSpec(length=4.0, width=2.0, height=1.6, rear_axle_to_rear=1.0, wheelbase=2.5)
CFG = RewardConfig(ego=EGO, contact_margin=0.0)
ROUTE = np.array([[-5.0, 0.0], [15.0, 0.0]])
ROAD, CAR, SIDEWALK = 11, 4, 13
STILL = np.zeros((1, 1, 3))


def road() -> np.ndarray:
    sem = np.full((1, 1, *GRID.shape), FREE, dtype=np.uint8)
    sem[..., 0] = ROAD
    return sem


def ego_at(x: float, y: float) -> np.ndarray:
    """bool[1, 1, X, Y, Z]: the ego imagined standing at (x, y) on flat ground."""
    return stamp_ego(GRID, np.array([[x, y, 0.0]]), EGO)[None]


def score(sem: np.ndarray, ego: np.ndarray | None, traj: np.ndarray = STILL, config: RewardConfig = CFG):
    """compute_rewards with the imagined ``ego``, after checking it against reference_rewards."""
    fast = compute_rewards(sem, traj, GRID, ROUTE, 2.0, config, ego=ego)
    ref = reference_rewards(sem, traj, GRID, ROUTE, 2.0, config, ego=ego)
    for name, value in fast.as_dict().items():
        np.testing.assert_allclose(value, ref.as_dict()[name], rtol=1e-12, atol=1e-15, err_msg=name)
    return fast


def test_an_imagined_ego_displaced_onto_a_car_collides_where_the_stamp_does_not():
    sem = road()
    sem[0, 0, 24:30, 6:10, 1:4] = CAR  # 72 voxels at x in [7, 10): clear of the commanded box (i < 16)
    assert score(sem, None).collision[0] == 0.0
    r = score(sem, ego_at(8.0, 0.0))  # columns i in [24, 32): the whole car is inside the imagined ego
    np.testing.assert_allclose(r.collision, [1.0 + 72 / (128 + 72 - 72)])
    np.testing.assert_array_equal(r.collision_hits, [[1]])
    assert not r.ego_fallback.any()
    np.testing.assert_allclose(r.safety_penalty, [20 * (1.0 + 72 / 128)])


def test_a_car_in_the_commanded_box_is_missed_by_an_imagined_ego_elsewhere():
    sem = road()
    sem[0, 0, 14:20, 7:9, 1:4] = CAR  # 36 voxels, 12 inside the commanded box
    np.testing.assert_allclose(score(sem, None).collision, [1.0 + 12 / (128 + 36 - 12)])
    r = score(sem, ego_at(-4.0, 0.0))  # columns i in [0, 8): the car is behind the imagined ego
    assert r.collision[0] == 0.0 and r.collision_hits[0, 0] == 0


def test_vc_iou_divides_by_the_imagined_voxels():
    sem = road()
    sem[0, 0, 8:16, 9, 1:3] = CAR  # 16 voxels, all inside the commanded box
    imagined = ego_at(0.0, 0.0)
    imagined[0, 0, :, :, 3:5] = False  # a squat imagined ego: levels 1, 2 only, 64 voxels
    np.testing.assert_allclose(score(sem, imagined).collision, [1.0 + 16 / 64])
    np.testing.assert_allclose(score(sem, None).collision, [1.0 + 16 / 128])


def test_an_imagined_ego_on_the_sidewalk_is_off_road_while_the_stamp_on_the_road_is_not():
    sem = road()
    sem[..., 10:, 0] = SIDEWALK  # y >= 1 m
    assert score(sem, None).offroad[0] == 0.0
    np.testing.assert_allclose(score(sem, ego_at(0.0, 2.0)).offroad, [1.0])  # columns j in [10, 14)
    np.testing.assert_allclose(score(sem, ego_at(0.0, 1.0)).offroad, [0.5])  # j in [8, 12): half on the sidewalk
    # and the other way round: the stamp half on the sidewalk, the imagined ego on the road
    np.testing.assert_allclose(score(sem, None, np.array([[[0.0, 1.0, 0.0]]])).offroad, [0.5])
    np.testing.assert_allclose(score(sem, ego_at(0.0, -2.0), np.array([[[0.0, 1.0, 0.0]]])).offroad, [0.0])


@pytest.mark.parametrize("config", [CFG, RewardConfig(ego=EGO)], ids=["box", "half-voxel margin"])
def test_the_commanded_stamp_as_imagined_ego_gives_the_stamped_breakdown(config):
    rng = np.random.default_rng(0)
    sem = np.repeat(road(), 3, axis=1).repeat(2, axis=0)
    sem[..., 10:, 0] = SIDEWALK
    sem[:, 1, 14:20, 7:9, 1:4] = CAR
    sem[rng.random(sem.shape) < 0.02] = CAR
    traj = np.stack(
        [np.array([[0.5, 0.0, 0.0], [1.0, 0.5, 0.1], [1.5, 1.0, 0.2]]), np.array([[0.5, 0.0, 0.0], [8.0, 2.0, 0.3], [9.0, 0.0, -0.2]])]
    )
    base = np.array([[-0.6, -0.6, -0.2], [-0.6, 0.2, -0.6]])
    stamp = np.stack([stamp_ego(GRID, poses, EGO, b) for poses, b in zip(traj, base)])
    want = compute_rewards(sem, traj, GRID, ROUTE, 2.0, config, base)
    assert want.collision.sum() > 0 and want.offroad.sum() > 0
    for got in (
        compute_rewards(sem, traj, GRID, ROUTE, 2.0, config, base, ego=stamp),
        reference_rewards(sem, traj, GRID, ROUTE, 2.0, config, base, ego=stamp),
    ):
        for name, value in want.as_dict().items():
            np.testing.assert_array_equal(getattr(got, name), value, err_msg=name)


def test_frames_with_no_imagined_ego_fall_back_to_the_stamp_and_are_reported():
    sem = np.repeat(road(), 3, axis=1)
    sem[0, :, 14:20, 7:9, 1:4] = CAR  # 12 of 36 voxels inside the commanded box, every frame
    traj = np.zeros((1, 3, 3))
    stamped = score(sem, None, traj)
    empty = score(sem, np.zeros((1, 3, *GRID.shape), dtype=bool), traj)
    np.testing.assert_array_equal(empty.ego_fallback, [[True, True, True]])
    np.testing.assert_array_equal(empty.collision_frames, stamped.collision_frames)
    np.testing.assert_array_equal(empty.total, stamped.total)
    np.testing.assert_array_equal(stamped.ego_fallback, [[False, False, False]])
    mixed = np.concatenate([ego_at(-4.0, 0.0), np.zeros((1, 1, *GRID.shape), dtype=bool), ego_at(-4.0, 0.0)], axis=1)
    r = score(sem, mixed, traj)
    np.testing.assert_array_equal(r.ego_fallback, [[False, True, False]])
    np.testing.assert_allclose(r.collision_frames, [[0.0, 1.0 + 12 / 152, 0.0]])


def test_frames_past_the_imagined_ones_read_the_stamp_without_falling_back():
    sem = np.repeat(road(), 3, axis=1)
    sem[0, :, 14:20, 7:9, 1:4] = CAR
    traj = np.zeros((1, 3, 3))
    r = score(sem, np.repeat(ego_at(-4.0, 0.0), 2, axis=1), traj)  # two imagined frames of three
    np.testing.assert_allclose(r.collision_frames, [[0.0, 0.0, 1.0 + 12 / 152]])
    assert not r.ego_fallback.any()


def test_a_malformed_imagined_ego_is_refused():
    sem = road()
    with pytest.raises(ValueError, match=r"compute_rewards: ego must be the imagined ego channel bool"):
        compute_rewards(sem, STILL, GRID, ROUTE, 2.0, CFG, ego=ego_at(0.0, 0.0).astype(np.uint8))
    with pytest.raises(ValueError, match=r"compute_rewards: ego has shape \[1, 2, 40, 16, 10\] but future_semantics has"):
        compute_rewards(sem, STILL, GRID, ROUTE, 2.0, CFG, ego=np.repeat(ego_at(0.0, 0.0), 2, axis=1))
