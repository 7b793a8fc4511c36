"""The PDM scorer on hand-built scenarios (:mod:`helpers.pdm_scenarios`): a straight two-lane road, an agent or a cone."""

from __future__ import annotations

import numpy as np
import pytest
import shapely

from adr1.data.clip import HISTORY, PLAN_POSES, SIM_DT, Scenario
from adr1.motion.idm import idm_acceleration
from adr1.occupancy.ego import NAVSIM_EGO
from adr1.planning import (
    COMFORT_CHECKS,
    PDMScene,
    PlannerInput,
    ProgressReferences,
    RuleBasedConfig,
    RuleBasedPlanner,
    scene_progress,
    score_scene,
    score_trajectories,
    track_trajectories,
)
from adr1.planning.interface import PLAN_TIMES
from helpers.pdm_scenarios import FRONT, LANE_EGO, LANE_LEFT, Track, constant_velocity, poses_from, road_scenario


def score(scenario: Scenario, traj: np.ndarray, reference: float = 0.0):
    return score_trajectories(scenario, traj, reference_progress=reference)


def touches(scenario: Scenario, traj: np.ndarray) -> bool:
    """Whether the tracked ego box ever overlaps an object (at the same 10 Hz step)."""
    states = track_trajectories(traj, float(scenario.clip.ego_speed[HISTORY - 1]))
    boxes = shapely.polygons(NAVSIM_EGO.footprint_corners(states.poses[0]))
    objects = PDMScene.from_scenario(scenario).objects
    return any((shapely.intersects(objects.polygons[k], boxes[k]) & objects.present[k]).any() for k in range(41))


# --- NC -------------------------------------------------------------------------------------


def test_front_collision_with_a_slower_car_is_at_fault():
    lead = Track(1, xy=(FRONT + 5.0 + 2.25, 0.0), velocity=(2.0, 0.0))
    r = score(road_scenario(8.0, [lead]), constant_velocity(8.0))
    assert r.nc[0] == 0.0 and r.collision[0]
    # the gap of 5 m closes at 6 m/s: contact during the 9th step (0.83 s)
    assert r.collision_step[0] == 9
    assert r.pdms[0] == 0.0


def test_driving_into_a_stopped_car_is_at_fault():
    parked = Track(1, xy=(FRONT + 10.0 + 2.25, 0.0))
    r = score(road_scenario(8.0, [parked]), constant_velocity(8.0))
    assert r.nc[0] == 0.0


def test_rear_ended_while_stopped_is_not_at_fault():
    follower = Track(1, xy=(-NAVSIM_EGO.rear_axle_to_rear - 2.25 - 8.0, 0.0), velocity=(6.0, 0.0))
    scenario = road_scenario(0.0, [follower])
    r = score(scenario, np.zeros((PLAN_POSES, 3)))
    assert r.nc[0] == 1.0 and not r.collision[0]
    assert r.ttc[0] == 1.0
    assert touches(scenario, np.zeros((PLAN_POSES, 3)))


def test_a_track_is_stopped_by_its_state_when_first_seen():
    # a car 1 m behind the ego, standing still at t (steps 0 and 1), then driving at 12 m/s
    # into the back of the ego (8 m/s): NAVSIM types the collision by the track as first
    # seen — a stopped track, the ego's fault — not as a rear-end by a moving car
    t = np.arange(41) * SIM_DT
    start = -NAVSIM_EGO.rear_axle_to_rear - 2.25 - 1.0
    x = start + 12.0 * np.maximum(t - 0.1, 0.0)
    waiting = Track(1, path=np.stack([x, np.zeros(41)], axis=1))
    scenario = road_scenario(8.0, [waiting])
    assert touches(scenario, constant_velocity(8.0))
    objects = PDMScene.from_scenario(scenario).objects
    assert objects.stopped.tolist() == [True]
    assert score(scenario, constant_velocity(8.0)).nc[0] == 0.0
    # the same car already moving when first seen: a rear-end, not the ego's fault
    moving = Track(1, path=np.stack([start - 1.2 + 12.0 * t, np.zeros(41)], axis=1))
    scenario = road_scenario(8.0, [moving])
    assert touches(scenario, constant_velocity(8.0))
    assert score(scenario, constant_velocity(8.0)).nc[0] == 1.0


def test_hitting_a_cone_scores_half():
    r = score(road_scenario(8.0, cones=[(FRONT + 6.0, 0.5)]), constant_velocity(8.0))
    assert r.nc[0] == 0.5 and r.collision[0]
    # NC multiplies the rest: TTC fired too, so PDMS = 0.5 * (5*0 + 5*EP + 2*1) / 12
    assert r.ttc[0] == 0.0
    np.testing.assert_allclose(r.pdms[0], 0.5 * (5 * r.ep[0] + 2) / 12)


def test_lateral_contact_is_at_fault_only_while_off_the_lane():
    # the ego drifts left over the lane line into a car driving alongside in the left lane
    alongside = Track(1, xy=(NAVSIM_EGO.rear_axle_to_center, 3.6), velocity=(8.0, 0.0))
    drift = poses_from(lambda t: 8.0 * t, lambda t: 0.12 * t**2)
    assert score(road_scenario(8.0, [alongside]), drift).nc[0] == 0.0
    # the same contact on a road mapped as one wide lane: the ego is in its lane, so not at fault
    one_lane = road_scenario(8.0, [alongside], lanes=[shapely.union(LANE_EGO, LANE_LEFT)])
    assert touches(one_lane, drift)
    assert score(one_lane, drift).nc[0] == 1.0
    # a car side-swiping an ego that keeps to its own lane: lateral, not the ego's fault
    t = np.arange(41) * SIM_DT
    swiper = Track(2, path=np.stack([NAVSIM_EGO.rear_axle_to_center + 8.0 * t, 3.6 - 0.6 * t], axis=1))
    swiped = road_scenario(8.0, [swiper])
    assert touches(swiped, constant_velocity(8.0))
    assert score(swiped, constant_velocity(8.0)).nc[0] == 1.0


# --- DAC ------------------------------------------------------------------------------------


def test_a_corner_over_the_curb_fails_dac():
    scenario = road_scenario(8.0)
    # the right edge of the road is y = -1.75; the ego's right corners start at y = -1.1485
    r = score(scenario, poses_from(lambda t: 8.0 * t, lambda t: -0.05 * t**2))
    assert r.dac[0] == 0.0 and r.pdms[0] == 0.0 and r.ep[0] == 0.0
    assert score(scenario, constant_velocity(8.0)).dac[0] == 1.0


# --- TTC ------------------------------------------------------------------------------------


def test_ttc_fires_for_a_stopped_car_the_braking_ego_stops_short_of():
    # a plan braking at 5 m/s² from 5 m/s; the tracked ego (lagging, as in NAVSIM) stops later
    braking = poses_from(lambda t: np.where(t < 1.0, 5.0 * t - 2.5 * t**2, 2.5))
    tracked = track_trajectories(braking, 5.0)
    stop = tracked.poses[0, -1, 0]
    reach = tracked.poses[0, :, 0] + 0.9 * tracked.speed[0]
    assert reach.max() - stop > 0.1
    # a stopped car whose rear is between where the front bumper stops and where the box
    # moved on at its speed for 0.9 s reaches: never touched (NC 1), but TTC fails
    gap = 0.5 * (stop + reach.max())
    scenario = road_scenario(5.0, [Track(1, xy=(FRONT + gap + 2.25, 0.0))])
    r = score(scenario, braking)
    assert not touches(scenario, braking) and r.nc[0] == 1.0
    assert r.ttc[0] == 0.0 and r.ttc_step[0] == int(np.argmax(reach > gap))


def test_ttc_ignores_cars_out_of_reach_and_in_the_next_lane():
    far = Track(1, xy=(FRONT + 40.0 + 2.25, 0.0), velocity=(8.0, 0.0))
    beside = Track(2, xy=(FRONT + 3.0, 3.5), velocity=(5.0, 0.0))
    r = score(road_scenario(5.0, [far, beside]), constant_velocity(5.0))
    assert r.ttc[0] == 1.0 and r.nc[0] == 1.0


# --- comfort --------------------------------------------------------------------------------


def test_hard_braking_is_uncomfortable_and_smooth_driving_is_comfortable():
    scenario = road_scenario(24.0)
    hard = score(scenario, poses_from(lambda t: 24.0 * t - 3.0 * t**2))
    assert hard.comfort[0] == 0.0
    assert not hard.comfort_checks[0, COMFORT_CHECKS.index("lon_accel")]
    smooth = score(road_scenario(8.0), poses_from(lambda t: 8.0 * t + 0.4 * t**2))
    assert smooth.comfort[0] == 1.0 and smooth.comfort_checks.all()


def circle(speed: float, yaw_rate: float) -> np.ndarray:
    """Poses along a left circle entered at the origin, heading +x, at ``speed`` and ``yaw_rate``."""
    radius, yaw = speed / yaw_rate, yaw_rate * PLAN_TIMES
    return np.stack([radius * np.sin(yaw), radius * (1.0 - np.cos(yaw)), yaw], axis=1)


def test_a_tight_turn_breaks_the_yaw_rate_bound():
    # a circle at 1.2 rad/s (over the 0.95 bound) fails; at 0.4 rad/s it passes
    tight = score(road_scenario(8.0), circle(8.0, 1.2))
    assert not tight.comfort_checks[0, COMFORT_CHECKS.index("yaw_rate")]
    assert tight.comfort[0] == 0.0
    assert score(road_scenario(8.0), circle(8.0, 0.4)).comfort_checks[0, COMFORT_CHECKS.index("yaw_rate")]


# --- EP and the aggregate -------------------------------------------------------------------


def test_progress_ratio_and_pdms_by_hand():
    scenario = road_scenario(8.0)
    traj = constant_velocity(8.0)
    r = score(scenario, traj, reference=40.0)
    # the box centre moves 8 m/s * 4 s = 32 m along the straight route
    np.testing.assert_allclose(r.progress[0], 32.0, atol=1e-6)
    np.testing.assert_allclose(r.ep[0], 32.0 / 40.0, atol=1e-6)
    np.testing.assert_allclose(r.pdms[0], (5 * 1.0 + 5 * 0.8 + 2 * 1.0) / 12, atol=1e-6)
    # a reference that made less progress caps EP at 1
    assert score(scenario, traj, reference=20.0).ep[0] == pytest.approx(1.0)
    # below NAVSIM's 5 m threshold every safe trajectory gets EP 1
    slow = score(road_scenario(0.75), constant_velocity(0.75), reference=2.0)
    assert slow.progress[0] == pytest.approx(3.0, abs=1e-6) and slow.ep[0] == 1.0


def test_batched_scores_equal_one_at_a_time():
    lead = Track(1, xy=(FRONT + 12.0, 0.0), velocity=(4.0, 0.0))
    scenario = road_scenario(6.0, [lead], cones=[(30.0, -1.5)])
    batch = np.stack(
        [
            constant_velocity(6.0),
            constant_velocity(3.0),
            poses_from(lambda t: 6.0 * t, lambda t: 0.1 * t**2),
            poses_from(lambda t: 6.0 * t - 0.75 * t**2),
        ]
    )
    together = score(scenario, batch, reference=15.0)
    for i in range(len(batch)):
        alone = score(scenario, batch[i], reference=15.0)
        for field in ("nc", "dac", "ttc", "comfort", "ep", "pdms", "progress"):
            assert getattr(alone, field)[0] == pytest.approx(getattr(together, field)[i]), field


def test_batch_normalisation_uses_the_best_proposal():
    scene = PDMScene.from_scenario(road_scenario(8.0))
    r = score_scene(scene, np.stack([constant_velocity(8.0), constant_velocity(4.0)]))
    # the plan at the current speed is tracked exactly (32 m); the slower one is normalised by it
    np.testing.assert_allclose(r.progress[0], 32.0, atol=1e-6)
    np.testing.assert_allclose(r.ep, [1.0, r.progress[1] / 32.0], atol=1e-9)
    assert r.progress[1] < 32.0
    assert np.isnan(r.reference_progress)


# --- the rule-based planner on hand-built geometry ------------------------------------------


def test_idm_acceleration_by_hand():
    v, v_des = np.array([0.0, 20.0, 10.0]), np.array([20.0, 20.0, 20.0])
    gap = np.array([[np.inf], [np.inf], [16.0]])
    lead = np.array([[0.0], [0.0], [10.0]])
    accel = idm_acceleration(v, v_des, gap, lead, accel_max=1.5, decel=3.0, headway=1.5, min_gap=1.0)
    # standing on a free road: a_max; at the desired speed: 0; following at the desired gap
    # s* = 1 + 10 * 1.5 = 16 m with equal speeds: a_max * (1 - (10/20)^4 - 1)
    np.testing.assert_allclose(accel, [1.5, 0.0, -1.5 / 16], atol=1e-12)


def test_rule_based_planner_stops_behind_a_stopped_car_and_reports_its_reference():
    stopped = Track(1, xy=(25.0, 0.0))
    scenario = road_scenario(8.0, [stopped])
    traj = RuleBasedPlanner().plan(PlannerInput.from_scenario(scenario))
    r = score(scenario, traj)
    assert r.nc[0] == 1.0 and r.dac[0] == 1.0
    # it stays behind the car (rear bumper at 22.75 m) in its lane, or passes it in the free left lane
    front = traj[:, 0] + FRONT * np.cos(traj[:, 2])
    assert (front.max() < 22.75) or (traj[-1, 1] > 1.0)


def test_progress_references_are_the_rule_based_planners_masked_progress_planned_once():
    scenario = road_scenario(8.0)
    references = ProgressReferences()
    scene = PDMScene.from_scenario(scenario)
    ref = references.of(scenario, scene)
    rule_based = RuleBasedPlanner().plan(PlannerInput.from_scenario(scenario))
    assert ref == scene_progress(scene, rule_based) > 5.0
    r = score_trajectories(scenario, constant_velocity(8.0), ref)
    assert r.reference_progress == ref and 0.0 < r.ep[0] <= 1.0
    assert references.progress == {scenario.clip.id: ref}
    assert references.of(scenario, scene, reference_plan=np.zeros((PLAN_POSES, 3))) == ref, "kept, not planned again"
    assert references.plans_like(RuleBasedPlanner()) and not references.plans_like(RuleBasedPlanner(RuleBasedConfig(headway=2.0)))


# --- bad input ------------------------------------------------------------------------------


def test_bad_trajectories_are_refused_with_clear_errors():
    scenario = road_scenario(8.0)
    nan = constant_velocity(8.0)
    nan[3, 1] = np.nan
    with pytest.raises(ValueError, match=r"hand-built: trajectories: trajectory 0 pose 3 field y is NaN"):
        score(scenario, nan)
    with pytest.raises(ValueError, match=r"must be float\[8, 3\].*got shape \(7, 3\)"):
        score(scenario, np.zeros((7, 3)))
    with pytest.raises(ValueError, match=r"ego_speed must be a scalar or float\[2\].*got shape \(3,\)"):
        track_trajectories(np.zeros((2, 8, 3)), np.zeros(3))
    with pytest.raises(ValueError, match="reference_progress must be a finite distance"):
        score(scenario, constant_velocity(8.0), reference=float("nan"))
