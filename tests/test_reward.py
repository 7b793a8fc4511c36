"""The 4D reward on hand-built scenes, each term on the scene made to trigger it.

Most scenes use a small grid and an ego whose footprint edges fall on voxel edges, so every
count is exact: grid x in [-5, 15), y in [-4, 4) at 0.5 m, z in [-1, 3) at 0.4 m; the ego
(4 m x 2 m x 1.6 m, rear axle 1 m from the rear) at pose (0, 0, 0) covers columns
i in [8, 16), j in [6, 10) (32 columns) and, standing on flat ground (-0.6 m), z levels
1..4, so it is 128 voxels; its roof is at 1.0 m and its clearance bubble (1.0, 1.5] m takes
levels 5 and 6 (64 voxels).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from adr1.occupancy import FREE, NAVSIM_EGO, TINY, EgoSpec, GridSpec, ego_columns
from adr1.reward import (
    COMPONENTS,
    GROUPS,
    PAPER_NON_DRIVABLE,
    RewardConfig,
    compute_rewards,
    reference_rewards,
    route_arclength,
)

GRID = GridSpec((40, 16, 10), (0.5, 0.5, 0.4), (-5.0, -4.0, -1.0), name="hand")
EGO = EgoSpec(length=4.0, width=2.0, height=1.6, rear_axle_to_rear=1.0, wheelbase=2.5)
CFG = RewardConfig(ego=EGO, contact_margin=0.0)  # the box as it is: the counts below are exact
EGO_VOXELS = 32 * 4
ROUTE = np.array([[-5.0, 0.0], [15.0, 0.0]])
ROAD, CAR, BARRIER, MANMADE, SIDEWALK, TERRAIN = 11, 4, 1, 15, 13, 14


def flat_road(frames: int, grid: GridSpec = GRID, rollouts: int = 1) -> np.ndarray:
    """uint8[G, F, X, Y, Z]: drivable surface at z level 0 everywhere, free above."""
    sem = np.full((rollouts, frames, *grid.shape), FREE, dtype=np.uint8)
    sem[..., 0] = ROAD
    return sem


def standing(frames: int, rollouts: int = 1) -> np.ndarray:
    """The ego standing at the origin in every frame."""
    return np.zeros((rollouts, frames, 3))


def straight(frames: int, speed: float, dt: float = 0.5) -> np.ndarray:
    """float[1, F, 3]: along +x at ``speed`` m/s."""
    x = speed * dt * np.arange(1, frames + 1)
    return np.stack([x, np.zeros(frames), np.zeros(frames)], axis=1)[None]


def both(sem, traj, grid=GRID, route=ROUTE, limit=2.0, config=CFG, ego_base_z=None, crop_margin_m=2.0, comfort=None):
    """compute_rewards, after checking it against reference_rewards on the same input."""
    fast = compute_rewards(sem, traj, grid, route, limit, config, ego_base_z, comfort, crop_margin_m=crop_margin_m)
    ref = reference_rewards(sem, traj, grid, route, limit, config, ego_base_z, comfort)
    for name, value in fast.as_dict().items():
        np.testing.assert_allclose(value, ref.as_dict()[name], rtol=1e-12, atol=1e-15, err_msg=name)
    return fast


def assert_safe(r) -> None:
    for name in ("collision", "offroad", "clearance", "stability", "safety_penalty"):
        assert np.all(getattr(r, name) == 0.0), name


@pytest.mark.parametrize(("grid", "ego", "speed"), [(GRID, EGO, 2.0), (TINY, NAVSIM_EGO, 8.0)], ids=["hand", "tiny"])
def test_clean_drive_scores_only_progress_and_velocity(grid, ego, speed):
    frames = 6
    route = np.array([[-40.0, 0.0], [0.0, 0.0], [39.0, 0.0]])
    r = both(flat_road(frames, grid), straight(frames, speed), grid, route, speed, RewardConfig(ego=ego, contact_margin=0.0))
    assert_safe(r)
    np.testing.assert_array_equal(r.velocity, [1.0])
    np.testing.assert_allclose(r.progress, [1.0])  # 6 * 0.5 s * speed metres over speed * 3 s
    np.testing.assert_allclose(r.total, [1.0 + 0.5])
    assert r.collision_frames.shape == (1, frames) and np.all(r.collision_hits == 0)
    columns = [ego_columns(grid, pose, ego)[0].size for pose in straight(frames, speed)[0]]
    np.testing.assert_array_equal(r.footprint_columns, [columns])
    if grid is GRID:
        assert columns == [32] * frames


def test_half_speed_and_double_speed():
    half = both(flat_road(6), straight(6, 1.0))
    np.testing.assert_allclose(half.progress, [0.5])
    np.testing.assert_allclose(half.velocity, [0.5])
    double = both(flat_road(6), straight(6, 4.0))
    np.testing.assert_allclose(double.progress, [1.0])  # clipped
    np.testing.assert_array_equal(double.velocity, [0.0])
    backwards = both(flat_road(6), straight(6, -1.0) + np.array([0.0, 0.0, np.pi]))
    np.testing.assert_array_equal(backwards.progress, [0.0])


def test_velocity_first_step_is_measured_from_the_origin():
    traj = np.array([[[1.0, 0.0, 0.0], [1.5, 0.0, 0.0]]])  # 2 m/s, then 1 m/s
    r = both(flat_road(2), traj)
    np.testing.assert_allclose(r.velocity, [(1.0 + 0.5) / 2])
    np.testing.assert_allclose(r.progress, [1.5 / (2.0 * 1.0)])


def test_progress_follows_a_bent_route_and_a_horizon_override():
    route = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]])
    np.testing.assert_allclose(route_arclength(route, np.array([[10.5, 4.0], [5.0, -1.0], [-3.0, 0.0]])), [14.0, 5.0, 0.0])
    traj = np.array([[[5.0, 0.0, 0.0], [10.0, 4.0, np.pi / 2]]])
    np.testing.assert_allclose(both(flat_road(2), traj, route=route, limit=20.0).progress, [14.0 / (20.0 * 1.0)])
    long = RewardConfig(ego=EGO, contact_margin=0.0, horizon_s=4.0)
    np.testing.assert_allclose(both(flat_road(2), traj, route=route, limit=20.0, config=long).progress, [14.0 / (20.0 * 4.0)])


def test_car_overlapping_the_ego_box():
    sem = flat_road(3)
    sem[0, 1, 14:20, 7:9, 1:4] = CAR  # 36 voxels, 2 x 2 x 3 = 12 inside the ego
    r = both(sem, standing(3))
    iou = 12 / (EGO_VOXELS + 36 - 12)
    np.testing.assert_allclose(r.collision_frames, [[0.0, 1.0 + iou, 0.0]])
    np.testing.assert_allclose(r.collision, [1.0 + iou])
    np.testing.assert_array_equal(r.collision_hits, [[0, 1, 0]])
    np.testing.assert_allclose(r.safety_penalty, [20 * (1.0 + iou)])
    weighted = RewardConfig(ego=EGO, contact_margin=0.0, c_base=3.0, c_iou=10.0)
    np.testing.assert_allclose(both(sem, standing(3), config=weighted).collision, [3.0 + 10.0 * iou])


def test_two_separate_cars_are_two_components_and_touching_cars_one():
    sem = flat_road(1)
    sem[0, 0, 14:20, 7:9, 1:4] = CAR  # 12 of 36 inside
    sem[0, 0, 4:9, 6:8, 1:3] = CAR  # 4 of 20 inside (row i = 8)
    r = both(sem, standing(1))
    expected = 2.0 + 12 / (EGO_VOXELS + 36 - 12) + 4 / (EGO_VOXELS + 20 - 4)
    np.testing.assert_allclose(r.collision, [expected])
    np.testing.assert_array_equal(r.collision_hits, [[2]])
    joined = sem.copy()
    joined[0, 0, 20, 9, 4] = CAR  # corner neighbour of (19, 8, 3): one 26-connected component of 37 voxels
    joined[0, 0, 4:9, 6:8, 1:3] = FREE
    r = both(joined, standing(1))
    np.testing.assert_allclose(r.collision, [1.0 + 12 / (EGO_VOXELS + 37 - 12)])
    np.testing.assert_array_equal(r.collision_hits, [[1]])


def test_static_barrier_counts_by_default_and_not_dynamic_only():
    sem = flat_road(1)
    sem[0, 0, 8:16, 9, 1:3] = BARRIER  # 16 voxels, all inside the ego
    np.testing.assert_allclose(both(sem, standing(1)).collision, [1.0 + 16 / EGO_VOXELS])
    dynamic_only = RewardConfig(ego=EGO, contact_margin=0.0, static_obstacles_collide=False)
    assert both(sem, standing(1), config=dynamic_only).collision[0] == 0.0
    assert RewardConfig.paper(ego=EGO).collision_classes == dynamic_only.collision_classes


def test_a_wall_through_the_whole_grid_is_measured_whole():
    sem = flat_road(1)
    sem[0, 0, :, 9, 1:8] = MANMADE  # 40 x 1 x 7 = 280 voxels, 8 x 4 = 32 inside the ego
    expected = 1.0 + 32 / (EGO_VOXELS + 280 - 32)
    for margin in (0.0, 0.5, 100.0):
        np.testing.assert_allclose(both(sem, standing(1), crop_margin_m=margin).collision, [expected])


def test_footprint_half_on_sidewalk():
    sem = flat_road(2)
    sem[..., 8:, 0] = SIDEWALK  # y >= 0: footprint columns j = 8, 9 of 6..9
    r = both(sem, standing(2))
    np.testing.assert_allclose(r.offroad_frames, [[0.5, 0.5]])
    np.testing.assert_allclose(r.offroad, [1.0])
    assert r.collision[0] == 0.0
    raised = sem.copy()
    raised[..., 8:, 1] = SIDEWALK  # a curb one level up reaches into the body, but ground is not an obstacle
    r = both(raised, standing(2))
    np.testing.assert_allclose(r.offroad_frames, [[0.5, 0.5]])
    assert r.collision[0] == 0.0 and r.stability[0] == 0.0  # sidewalk heights do not enter the variance


def test_terrain_is_offroad_by_default_but_not_for_the_paper_set():
    sem = flat_road(1)
    sem[..., 8:, 0] = TERRAIN
    np.testing.assert_allclose(both(sem, standing(1)).offroad, [0.5])
    assert both(sem, standing(1), config=RewardConfig(ego=EGO, contact_margin=0.0, non_drivable=PAPER_NON_DRIVABLE)).offroad[0] == 0.0


def test_empty_columns_are_not_offroad_unless_free_is_listed():
    sem = flat_road(1)
    sem[..., 8:, 0] = FREE
    assert both(sem, standing(1)).offroad[0] == 0.0
    strict = RewardConfig(ego=EGO, contact_margin=0.0, non_drivable=RewardConfig().non_drivable | {FREE})
    np.testing.assert_allclose(both(sem, standing(1), config=strict).offroad, [0.5])


def test_low_slab_violates_the_clearance_bubble_and_a_high_one_does_not():
    low = flat_road(1)
    low[..., 5] = MANMADE  # z in [1.0, 1.4): roof + 0.25 m lies in it; level 6 of the bubble stays free
    r = both(low, standing(1))
    np.testing.assert_allclose(r.clearance, [32 / 64])
    assert r.collision[0] == 0.0  # above the body, touching it only from above
    high = flat_road(1)
    high[..., 8] = MANMADE  # z in [2.2, 2.6): 1 m above the bubble's top (1.5 m)
    assert both(high, standing(1)).clearance[0] == 0.0


def test_clearance_on_the_tiny_grid_with_the_navsim_ego():
    sem = flat_road(1, TINY)
    roof = -0.6 + NAVSIM_EGO.height
    sem[..., int(TINY.index_of(roof + 0.25, 2))] = MANMADE  # the bubble is that one level on this grid
    r = both(sem, np.zeros((1, 1, 3)), TINY, np.array([[-40.0, 0.0], [39.0, 0.0]]), 8.0, RewardConfig())
    np.testing.assert_allclose(r.clearance, [1.0])
    assert r.collision[0] == 0.0


def test_raised_base_lifts_the_body_and_the_bubble():
    sem = flat_road(1)
    sem[0, 0, 8:16, 6:10, 2] = CAR  # inside the body standing on flat ground
    assert both(sem, standing(1)).collision[0] > 0
    lifted = both(sem, standing(1), ego_base_z=0.3)  # stands on the level [0.2, 0.6): body levels 4..6
    assert lifted.collision[0] == 0.0
    per_frame = both(np.repeat(sem, 2, axis=1), standing(2), ego_base_z=np.array([[-0.6, 0.3]]))
    assert per_frame.collision_frames[0, 0] > 0 and per_frame.collision_frames[0, 1] == 0.0


def test_ramp_under_the_footprint_is_unstable():
    sem = flat_road(1)
    sem[0, 0, 12:, :, 0] = FREE
    sem[0, 0, 12:, :, 1] = ROAD  # footprint rows 12..15 one level up: 16 columns at level 0, 16 at level 1
    r = both(sem, standing(1))
    np.testing.assert_allclose(r.stability, [0.25 * 0.4**2])
    assert r.collision[0] == 0.0 and r.offroad[0] == 0.0


def test_frames_are_summed_and_the_total_is_the_weighted_sum():
    sem = flat_road(3)
    sem[0, :2, 8:16, 9, 1:3] = BARRIER  # frames 0 and 1
    sem[0, 2, :, 8:, 0] = SIDEWALK
    sem[0, 1, ..., 5] = MANMADE
    r = both(sem, standing(3))
    coll = 1.0 + 16 / EGO_VOXELS
    np.testing.assert_allclose(r.collision, [2 * coll])
    np.testing.assert_allclose(r.offroad, [0.5])
    np.testing.assert_allclose(r.clearance, [0.5])
    expected = -20 * r.collision - 10 * r.offroad - 15 * r.clearance - 2 * r.stability + r.progress + 0.5 * r.velocity
    np.testing.assert_allclose(r.total, expected)
    np.testing.assert_allclose(r.safety_penalty, 20 * r.collision + 10 * r.offroad + 15 * r.clearance)


def test_ablation_switches_zero_a_group_but_keep_reporting_it():
    sem = flat_road(2)
    sem[0, 0, 8:16, 9, 1:3] = BARRIER
    traj = straight(2, 1.0)
    full = both(sem, traj)
    no_safety = both(sem, traj, config=CFG.without("safety"))
    np.testing.assert_allclose(no_safety.total, full.progress + 0.5 * full.velocity - 2 * full.stability)
    np.testing.assert_array_equal(no_safety.collision, full.collision)
    np.testing.assert_array_equal(no_safety.safety_penalty, full.safety_penalty)
    no_task = both(sem, traj, config=CFG.without("progress"))
    np.testing.assert_array_equal(full.ttc, [1.0])  # the barrier is in the box at frame 0: its 0 s projection meets it
    np.testing.assert_allclose(no_task.total, -20 * full.collision - 1.0 * full.ttc)
    everything = CFG.without(*GROUPS)
    assert everything.disabled == frozenset(COMPONENTS)
    assert both(sem, traj, config=everything).total[0] == 0.0
    assert CFG.without("comfort").effective_weights["stability"] == 0.0
    assert CFG.without("velocity").disabled == {"velocity"}


def test_off_grid_poses_score_nothing_known():
    traj = np.array([[[100.0, 0.0, 0.0]]])
    r = both(flat_road(1), traj, route=np.array([[0.0, 0.0], [200.0, 0.0]]), limit=200.0)
    assert_safe(r)
    np.testing.assert_array_equal(r.footprint_columns, [[0]])


def test_rollouts_are_scored_independently_in_one_call():
    sem = flat_road(2, rollouts=3)
    sem[1, :, 8:16, 9, 1:3] = BARRIER
    sem[2, :, :, 8:, 0] = SIDEWALK
    r = both(sem, np.repeat(straight(2, 2.0), 3, axis=0))
    assert r.collision[0] == 0 and r.collision[1] > 0 and r.collision[2] == 0
    assert r.offroad[0] == 0 and r.offroad[1] == 0 and r.offroad[2] > 0
    assert len(r) == 3 and r.total.dtype == np.float64
    assert set(r.mean()) == {*COMPONENTS, "total", "safety_penalty"}


def test_broadcast_semantics_are_read_in_place():
    sem = flat_road(2)
    sem[0, 0, 8:16, 9, 1:3] = BARRIER
    view = np.broadcast_to(sem, (4, *sem.shape[1:]))
    r = compute_rewards(view, np.zeros((4, 2, 3)), GRID, ROUTE, 2.0, CFG)
    np.testing.assert_array_equal(r.collision, np.full(4, compute_rewards(sem, standing(2), GRID, ROUTE, 2.0, CFG).collision[0]))


def test_config_round_trips_through_json():
    cfg = RewardConfig.paper(ego=EGO, c_iou=4.0).without("comfort")
    back = RewardConfig.from_dict(json.loads(json.dumps(cfg.to_dict())))
    assert back == cfg
    assert RewardConfig.from_dict({}) == RewardConfig()


def test_ttc_flags_an_obstacle_the_moving_box_reaches_within_0_9_s():
    # Ego at 2 m/s along +x: poses 0, 1, 2 at x = 1, 2, 3 m, box x in [x - 1, x + 3) m. A barrier column at
    # x in [6.5, 7) m, in the last frame only. Pose 0 (front at 4 m) moved on 2 m/s x 0.9 s = 1.8 m does not
    # reach it. Pose 1 (front at 5 m) reaches it with the 0.9 s projection, read in frame 1 + round(0.9 / 0.5)
    # = 3, clipped to the last frame, 2. Pose 2 (front at 6 m) reaches it with 0.3 s (0.6 m), frame 2 too.
    sem = flat_road(3)
    sem[0, 2, 23, 6:10, 1:3] = BARRIER
    r = both(sem, straight(3, 2.0))
    np.testing.assert_array_equal(r.ttc_frames, [[0.0, 1.0, 1.0]])
    late = flat_road(3)
    late[0, 1, 23, 6:10, 1:3] = BARRIER  # only in frame 1: pose 0 does not reach it, poses 1 and 2 read frame 2
    np.testing.assert_array_equal(both(late, straight(3, 2.0)).ttc_frames, [[0.0, 0.0, 0.0]])
    np.testing.assert_array_equal(r.ttc, [1.0])
    np.testing.assert_array_equal(r.collision, [0.0])  # never inside the box itself
    np.testing.assert_allclose(r.total, r.progress + 0.5 * r.velocity - 1.0)


def test_ttc_never_flags_a_standing_ego_nor_an_obstacle_behind():
    sem = flat_road(2)
    sem[0, :, 20, 6:10, 1:3] = BARRIER  # 1 m ahead of the standing ego's front edge (x = 3)
    np.testing.assert_array_equal(both(sem, standing(2)).ttc, [0.0])
    behind = flat_road(3)
    behind[0, :, 2:4, 6:10, 1:3] = BARRIER  # x in [-4, -3) m, behind the rear edge
    np.testing.assert_array_equal(both(behind, straight(3, 2.0)).ttc, [0.0])


def test_comfort_is_the_callers_penalty_weighted_and_checked():
    sem, traj = flat_road(2), straight(2, 2.0)
    plain = both(sem, traj)
    rough = both(sem, traj, comfort=np.array([1.0]))
    np.testing.assert_array_equal(plain.comfort, [0.0])
    np.testing.assert_allclose(rough.total, plain.total - 0.5)
    with pytest.raises(ValueError, match="comfort must be float"):
        compute_rewards(sem, traj, GRID, ROUTE, 2.0, CFG, comfort=np.array([1.5]))
    with pytest.raises(ValueError, match="comfort must be float"):
        compute_rewards(sem, traj, GRID, ROUTE, 2.0, CFG, comfort=np.zeros(2))


def test_gated_total_zeroes_the_task_part_on_a_collision_like_pdms():
    gated = RewardConfig(ego=EGO, contact_margin=0.0, aggregation="gated")
    sem, traj = flat_road(2), straight(2, 2.0)
    clean = both(sem, traj, config=gated, comfort=np.array([1.0]))
    # task part: (1 * (1 - ttc) + 0.5 * (1 - comfort) + 1 * progress + 0.5 * velocity) / 3, here ttc 0, comfort 1
    np.testing.assert_allclose(clean.total, (1.0 + 0.0 + clean.progress + 0.5 * clean.velocity) / 3.0)
    sem[0, 1, 8:16, 9, 1:3] = BARRIER
    hit = both(sem, traj, config=gated)
    assert hit.collision[0] > 0
    np.testing.assert_allclose(hit.total, [0.0])  # gated to 0; clearance and stability are 0 on a flat open road
    assert RewardConfig.paper().weights["ttc"] == 0.0 and RewardConfig.paper().weights["comfort"] == 0.0
    with pytest.raises(ValueError, match="aggregation"):
        RewardConfig(aggregation="product")


def test_contact_margin_grows_the_footprint_by_half_a_voxel_by_default():
    # A barrier column just beyond the front edge (x = 3 m): the box as it is misses it, 0.3 m more covers the
    # column whose centre is 0.25 m ahead of the edge.
    sem = flat_road(1)
    sem[0, 0, 16, 6:10, 1:3] = BARRIER  # x in [3, 3.5) m, centre 3.25 m
    assert both(sem, standing(1)).collision[0] == 0.0
    assert both(sem, standing(1), config=RewardConfig(ego=EGO, contact_margin=0.3)).collision[0] > 0.0
    assert RewardConfig(ego=EGO).footprint(GRID).length == EGO.length + 0.5
    assert RewardConfig(ego=EGO, contact_margin=0.1).footprint(GRID).width == pytest.approx(EGO.width + 0.2)
    with pytest.raises(ValueError, match="contact_margin"):
        RewardConfig(contact_margin=-0.1)
