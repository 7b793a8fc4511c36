"""The GRPO critic: the plan is tracked, a world model imagines the first F poses, the reward scores all 8."""

from __future__ import annotations

import numpy as np
import pytest

from adr1.data import DatasetStore, Scenario
from adr1.data.clip import FUTURE, PLAN_POSES
from adr1.occupancy import stamp_ego
from adr1.planning.comfort import comfort_checks
from adr1.planning.tracking import track_trajectories
from adr1.reward import RewardConfig, compute_rewards
from adr1.rl import NO_4D_COMPONENTS, WorldModelCritic, critic_reward_config, load_critic
from adr1.world_model import CopyLastWorldModel, History, Imagination, WarpLastWorldModel
from adr1.world_model.horizon import extend_horizon


def _scenario(store: DatasetStore) -> Scenario:
    scenario = store.load(store.entries("train")[0]["id"])
    assert isinstance(scenario, Scenario)
    return scenario


def _candidates(scenario: Scenario) -> np.ndarray:
    """float[5, 8, 3]: the expert's plan, shifted sideways by -6 .. +6 m (some leave the road)."""
    expert = np.asarray(scenario.expert_trajectory, dtype=np.float64)
    out = np.repeat(expert[None], 5, axis=0)
    out[:, :, 1] += np.linspace(-6.0, 6.0, 5)[:, None]
    return out


def _tracked(clip, plans: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The tracked poses at 0.5 .. 4 s float[G, 8, 3] and the comfort penalty float[G] the critic scores."""
    states = track_trajectories(plans, float(clip.ego_speed[clip.history - 1]), float(clip.ego_accel[clip.history - 1]))
    return states.poses[:, 5::5], (~comfort_checks(states).all(axis=1)).astype(float)


def test_oracle_critic_scores_the_tracked_plan_over_4_s(tiny_dataset: DatasetStore) -> None:
    scenario = _scenario(tiny_dataset)
    clip = scenario.clip
    plans = _candidates(scenario)
    critic = load_critic("oracle", tiny_dataset)
    got = critic.score(History.from_clip(clip), plans)
    poses, comfort = _tracked(clip, plans)
    future = np.broadcast_to(clip.semantics[clip.history : clip.history + FUTURE], (5, FUTURE, *clip.grid.shape))
    world = extend_horizon(np.ascontiguousarray(future), PLAN_POSES, clip.grid)
    want = compute_rewards(world, poses, clip.grid, clip.route, clip.speed_limit, RewardConfig(), comfort=comfort)
    for name, value in want.as_dict().items():
        np.testing.assert_array_equal(getattr(got, name), value, err_msg=name)
    assert got.collision_frames.shape == (5, PLAN_POSES)
    assert len(np.unique(got.total)) > 1  # the shifted plans are told apart
    # Poses 7 and 8 (3.5 s, 4 s) are scored: moving them changes every reward.
    moved = plans.copy()
    moved[:, FUTURE:, 1] += 30.0
    assert np.all(critic.score(History.from_clip(clip), moved).total != got.total)


def test_untracked_six_pose_critic_is_the_papers_reading(tiny_dataset: DatasetStore) -> None:
    scenario = _scenario(tiny_dataset)
    clip = scenario.clip
    plans = _candidates(scenario)
    critic = WorldModelCritic(load_critic("oracle", tiny_dataset).world_model, RewardConfig(), horizon=FUTURE, tracked=False)
    got = critic.score(History.from_clip(clip), plans)
    future = np.broadcast_to(clip.semantics[clip.history : clip.history + FUTURE], (5, FUTURE, *clip.grid.shape))
    want = compute_rewards(future, plans[:, :FUTURE], clip.grid, clip.route, clip.speed_limit, RewardConfig())
    np.testing.assert_array_equal(got.total, want.total)
    moved = plans.copy()
    moved[:, FUTURE:] += 30.0  # poses 7 and 8 are neither imagined nor scored
    np.testing.assert_array_equal(critic.score(History.from_clip(clip), moved).total, got.total)
    with pytest.raises(ValueError, match="horizon"):
        WorldModelCritic(critic.world_model, horizon=FUTURE - 1)


def test_copy_last_critic_scores_the_world_at_t_held_still(tiny_dataset: DatasetStore) -> None:
    scenario = _scenario(tiny_dataset)
    clip = scenario.clip
    plans = _candidates(scenario)
    got = load_critic("copy-last", tiny_dataset).score(History.from_clip(clip), plans)
    still = np.broadcast_to(clip.semantics[clip.history - 1], (5, PLAN_POSES, *clip.grid.shape))  # extrapolated, it stays still
    poses, comfort = _tracked(clip, plans)
    want = compute_rewards(still, poses, clip.grid, clip.route, clip.speed_limit, comfort=comfort)
    np.testing.assert_array_equal(got.total, want.total)
    cv = load_critic("constant-velocity", tiny_dataset).score(History.from_clip(clip), plans)
    assert cv.total.shape == (5,) and np.isfinite(cv.total).all()


def test_switches_zero_exactly_the_named_weights(tiny_dataset: DatasetStore) -> None:
    no_4d = critic_reward_config(no_4d=True)
    assert set(NO_4D_COMPONENTS) == {"clearance", "stability"} == set(no_4d.disabled)
    weights = no_4d.effective_weights
    assert weights == {
        "collision": -20.0,
        "offroad": -10.0,
        "clearance": 0.0,
        "stability": 0.0,
        "ttc": -1.0,
        "comfort": -0.5,
        "progress": 1.0,
        "velocity": 0.5,
    }
    assert critic_reward_config(["safety", "progress"]).disabled == {"collision", "offroad", "clearance", "ttc", "progress", "velocity"}
    assert critic_reward_config(["comfort"], no_4d=True).disabled == {"clearance", "stability", "comfort"}
    with pytest.raises(ValueError, match="unknown reward group"):
        critic_reward_config(["speed"])

    scenario = _scenario(tiny_dataset)
    plans = _candidates(scenario)
    r = load_critic("oracle", tiny_dataset, no_4d=True).score(History.from_clip(scenario.clip), plans)
    want = -20 * r.collision - 10 * r.offroad - r.ttc - 0.5 * r.comfort + r.progress + 0.5 * r.velocity
    np.testing.assert_allclose(r.total, want, rtol=0, atol=1e-12)


def test_critic_refuses_bad_input(tiny_dataset: DatasetStore, tmp_path) -> None:
    with pytest.raises(FileNotFoundError, match="not a registered world model name"):
        load_critic("no-such-model", tiny_dataset)
    scenario = _scenario(tiny_dataset)
    plans = _candidates(scenario)
    plans[2, 4, 0] = np.nan
    critic = load_critic("oracle", tiny_dataset)
    with pytest.raises(ValueError, match=r"critic oracle: clip '.*': candidate trajectories: trajectory 2 pose 4 field x is NaN"):
        critic.score(History.from_clip(scenario.clip), plans)
    with pytest.raises(ValueError, match=r"frames must lie in 1\.\.8"):
        WorldModelCritic(critic.world_model, frames=9)


@pytest.mark.parametrize(
    "model",
    ["oracle", "copy-last", "constant-velocity", CopyLastWorldModel(frame="ego"), WarpLastWorldModel()],
    ids=["oracle", "copy-last", "constant-velocity", "copy-last-ego", "warp-last"],
)
def test_models_that_stamp_the_commanded_ego_score_the_same_from_either_ego(tiny_dataset: DatasetStore, model) -> None:
    scenario = _scenario(tiny_dataset)
    plans = _candidates(scenario)
    world = load_critic(model, tiny_dataset).world_model if isinstance(model, str) else model
    imagined = WorldModelCritic(world).score(History.from_clip(scenario.clip), plans)
    commanded = WorldModelCritic(world, ego_source="commanded").score(History.from_clip(scenario.clip), plans)
    for name, value in commanded.as_dict().items():
        np.testing.assert_array_equal(getattr(imagined, name), value, err_msg=name)
    assert not imagined.ego_fallback.any()  # poses 7 and 8 have no imagined ego: they read the commanded box, no fallback


class _EgoStaysHome:
    """The oracle's world with the ego imagined standing where it was at t, whatever the candidate."""

    name = "ego-stays-home"
    frame = "anchor"

    def __init__(self, store: DatasetStore) -> None:
        self.oracle = load_critic("oracle", store).world_model

    def imagine(self, history: History, trajectories: np.ndarray) -> Imagination:
        world = self.oracle.imagine(history, trajectories)
        return Imagination(world.semantics, np.stack([stamp_ego(history.grid, np.zeros((trajectories.shape[1], 3)))] * len(trajectories)))


def test_the_critic_reads_the_imagined_ego_in_the_imagined_frames_only(tiny_dataset: DatasetStore) -> None:
    scenario = _scenario(tiny_dataset)
    clip = scenario.clip
    plans = _candidates(scenario)
    box = RewardConfig(contact_margin=0.0)
    model = _EgoStaysHome(tiny_dataset)
    commanded = WorldModelCritic(model, box, ego_source="commanded").score(History.from_clip(clip), plans)
    assert commanded.offroad_frames[:, :FUTURE].sum() > 0  # the shifted plans leave the road in the imagined frames
    got = WorldModelCritic(model, box).score(History.from_clip(clip), plans)
    # frames 1..6 read the ego at home: the terms of a candidate standing still; 7 and 8 the commanded box
    future = np.broadcast_to(clip.semantics[clip.history : clip.history + FUTURE], (5, FUTURE, *clip.grid.shape))
    home = compute_rewards(future, np.zeros((5, FUTURE, 3)), clip.grid, clip.route, clip.speed_limit, box)
    np.testing.assert_array_equal(got.offroad_frames[:, :FUTURE], home.offroad_frames)
    np.testing.assert_array_equal(got.collision_frames[:, :FUTURE], home.collision_frames)
    np.testing.assert_array_equal(got.offroad_frames[:, FUTURE:], commanded.offroad_frames[:, FUTURE:])
    for name in ("clearance_frames", "stability_frames", "ttc_frames", "progress", "velocity", "comfort"):
        np.testing.assert_array_equal(getattr(got, name), getattr(commanded, name), err_msg=name)
    assert not got.ego_fallback.any() and np.any(got.offroad != commanded.offroad)
    with pytest.raises(ValueError, match="ego_source"):
        WorldModelCritic(model, ego_source="predicted")
