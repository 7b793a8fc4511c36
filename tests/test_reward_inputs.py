"""Bad arguments to the reward get errors that name the argument."""

from __future__ import annotations

import numpy as np
import pytest

from adr1.occupancy import FREE, TINY, GridMismatchError, GridSpec
from adr1.reward import RewardConfig, compute_rewards, reference_rewards

ROUTE = np.array([[-40.0, 0.0], [39.0, 0.0]])


def scene(rollouts: int = 2, frames: int = 3) -> tuple[np.ndarray, np.ndarray]:
    sem = np.full((rollouts, frames, *TINY.shape), FREE, dtype=np.uint8)
    sem[..., 0] = 11
    traj = np.zeros((rollouts, frames, 3))
    traj[..., 0] = 4.0 * np.arange(1, frames + 1)
    return sem, traj


@pytest.fixture(params=[compute_rewards, reference_rewards], ids=["fast", "reference"])
def reward(request):
    return request.param


def test_nan_trajectory(reward):
    sem, traj = scene()
    traj[1, 2, 1] = np.nan
    with pytest.raises(ValueError, match=r"trajectories contain NaN.*rollout 1, frame 2"):
        reward(sem, traj, TINY, ROUTE, 8.0)


def test_rollout_and_frame_count_mismatch(reward):
    sem, traj = scene()
    with pytest.raises(ValueError, match=r"future_semantics has \[G, F\] = \[2, 3\] but trajectories has \[3, 3\]"):
        reward(sem, np.concatenate([traj, traj[:1]]), TINY, ROUTE, 8.0)
    with pytest.raises(ValueError, match=r"\[2, 2\]"):
        reward(sem, traj[:, :2], TINY, ROUTE, 8.0)
    with pytest.raises(ValueError, match=r"trajectories must be float\[G, F, 3\]"):
        reward(sem, traj[..., :2], TINY, ROUTE, 8.0)


def test_wrong_grid_shape(reward):
    sem, traj = scene()
    other = GridSpec((100, 100, 16), (0.8, 0.8, 0.4), (-40.0, -40.0, -1.0))
    with pytest.raises(GridMismatchError, match=r"future_semantics: shape \(2, 3, 100, 100, 8\) does not match grid"):
        reward(sem, traj, other, ROUTE, 8.0)
    with pytest.raises(ValueError, match=r"future_semantics must be an integer array \[G, F, X, Y, Z\]"):
        reward(sem[0], traj[0], TINY, ROUTE, 8.0)
    with pytest.raises(ValueError, match="integer class ids"):
        reward(sem.astype(np.float32), traj, TINY, ROUTE, 8.0)


def test_class_id_out_of_range(reward):
    sem, traj = scene()
    sem[1, 0, 90, 90, 7] = 18  # far from every pose: still rejected
    with pytest.raises(ValueError, match=r"future_semantics: class ids \[18\] are out of range 0..17"):
        reward(sem, traj, TINY, ROUTE, 8.0)


def test_route_speed_limit_and_base_height(reward):
    sem, traj = scene()
    with pytest.raises(ValueError, match=r"route must be a polyline float\[N, 2\] with N >= 2"):
        reward(sem, traj, TINY, ROUTE[:1], 8.0)
    with pytest.raises(ValueError, match="route contains NaN"):
        reward(sem, traj, TINY, np.array([[0.0, 0.0], [np.nan, 1.0]]), 8.0)
    with pytest.raises(ValueError, match="route has zero length"):
        reward(sem, traj, TINY, np.zeros((3, 2)), 8.0)
    for limit in (0.0, -3.0, float("nan"), "fast"):
        with pytest.raises(ValueError, match="speed_limit"):
            reward(sem, traj, TINY, ROUTE, limit)
    with pytest.raises(ValueError, match=r"ego_base_z must be a height \(m\) or an array broadcastable to \[G, F\]"):
        reward(sem, traj, TINY, ROUTE, 8.0, ego_base_z=np.zeros(5))
    with pytest.raises(ValueError, match="ego_base_z contains NaN"):
        reward(sem, traj, TINY, ROUTE, 8.0, ego_base_z=float("nan"))


def test_fast_path_options():
    sem, traj = scene()
    with pytest.raises(ValueError, match="crop_margin_m"):
        compute_rewards(sem, traj, TINY, ROUTE, 8.0, crop_margin_m=-1.0)
    sem[1, 0, 90, 90, 7] = 18
    assert compute_rewards(sem, traj, TINY, ROUTE, 8.0, check_ids=False).collision.shape == (2,)  # the bad voxel is never read


def test_config_validation():
    with pytest.raises(ValueError, match=r"collision_weight must be <= 0 \(a penalty"):
        RewardConfig(collision_weight=20.0)
    with pytest.raises(ValueError, match=r"progress_weight must be >= 0 \(a reward"):
        RewardConfig(progress_weight=-1.0)
    with pytest.raises(ValueError, match=r"non_drivable: class ids \[18\] are out of range"):
        RewardConfig(non_drivable=frozenset({13, 18}))
    with pytest.raises(ValueError, match="clearance_margin"):
        RewardConfig(clearance_margin=0.0)
    with pytest.raises(ValueError, match="c_iou"):
        RewardConfig(c_iou=-1.0)
    with pytest.raises(ValueError, match="horizon_s"):
        RewardConfig(horizon_s=0.0)
    with pytest.raises(ValueError, match=r"disabled: unknown components \['speed'\]"):
        RewardConfig(disabled=frozenset({"speed"}))
    with pytest.raises(ValueError, match="unknown group or component 'fun'"):
        RewardConfig().without("fun")
    with pytest.raises(ValueError, match="unknown key 'colision_weight'"):
        RewardConfig.from_dict({"colision_weight": -1.0})
    assert RewardConfig(non_drivable={13, 16}).non_drivable == frozenset({13, 16})
