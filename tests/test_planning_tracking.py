"""The LQR tracker and kinematic bicycle (NAVSIM's simulation) on plans whose outcome can be worked out by hand."""

from __future__ import annotations

import numpy as np
import pytest

from adr1.planning.comfort import COMFORT_CHECKS, comfort_checks
from adr1.planning.interface import PLAN_TIMES
from adr1.planning.tracking import TrackerConfig, fit_speed_and_curvature, track_trajectories
from adr1.planning.trajectory import STATE_TIMES, reference_poses


def straight(x: np.ndarray) -> np.ndarray:
    """Poses float[8, 3] at ``x`` float[8] along +x."""
    return np.stack([x, np.zeros_like(x), np.zeros_like(x)], axis=1)


def test_reference_is_linear_between_the_poses_and_turns_the_short_way():
    plan = straight(2.0 * PLAN_TIMES)
    plan[:, 2] = np.where(np.arange(8) < 4, 0.0, 2 * np.pi - 0.2)  # yaw -0.2 written as 2π - 0.2
    ref = reference_poses(plan)
    assert ref.shape == (1, 41, 3)
    np.testing.assert_allclose(ref[0, :, 0], 2.0 * STATE_TIMES, atol=1e-12)
    np.testing.assert_allclose(ref[0, 5::5], np.c_[plan[:, :2], np.where(np.arange(8) < 4, 0.0, -0.2)], atol=1e-12)
    np.testing.assert_allclose(ref[0, 22, 2], -0.2 * 2 / 5, atol=1e-12)  # 2/5 of the way from pose 4 to pose 5


def test_speed_and_curvature_fit_a_circle_by_hand():
    # 5 m/s on a circle of radius 10 m, sampled every 0.1 s: equal chords, so the fit has zero
    # acceleration and curvature rate, and each chord is matched exactly
    yaw_rate = 0.5
    t = STATE_TIMES
    poses = np.stack([10.0 * np.sin(yaw_rate * t), 10.0 * (1 - np.cos(yaw_rate * t)), yaw_rate * t], axis=1)[None]
    v, kappa = fit_speed_and_curvature(poses)
    chord = 2 * 10.0 * np.sin(0.5 * yaw_rate * 0.1)
    # a chord is not along the yaw at its start (half a step's turn off), so v is the chord's projection
    np.testing.assert_allclose(v, chord * np.cos(0.5 * yaw_rate * 0.1) / 0.1, rtol=1e-6)
    np.testing.assert_allclose(kappa * v * 0.1, yaw_rate * 0.1, rtol=1e-6)


def test_a_straight_constant_speed_plan_from_that_speed_is_tracked_exactly():
    plan = straight(8.0 * PLAN_TIMES)
    states = track_trajectories(plan, ego_speed=8.0)
    np.testing.assert_allclose(states.poses[0], reference_poses(plan)[0], atol=1e-6)
    np.testing.assert_allclose(states.speed[0], 8.0, atol=1e-9)
    np.testing.assert_allclose(states.lon_accel[0], 0.0, atol=1e-9)
    np.testing.assert_allclose(states.steering[0], 0.0, atol=1e-12)
    assert comfort_checks(states).all()


def test_standstill_stays_at_standstill():
    states = track_trajectories(np.zeros((8, 3)), ego_speed=0.0)
    assert np.all(states.poses == 0.0) and np.all(states.speed == 0.0) and np.all(states.lon_accel == 0.0)


def test_a_step_in_speed_is_smoothed():
    # the plan drives at 10 m/s, the ego starts at 5 m/s
    states = track_trajectories(straight(10.0 * PLAN_TIMES), ego_speed=5.0)
    speed, accel = states.speed[0], states.lon_accel[0]
    # first step by hand: LQR command q N dt (v_ref - v) / (q (N dt)^2 + r) = 10 * 1 * 5 / 11, lagged by 0.1 / 0.3
    first = (0.1 / 0.3) * (10.0 * 5.0 / 11.0)
    assert accel[1] == pytest.approx(first, rel=1e-9)
    assert speed[1] == pytest.approx(5.0 + 0.1 * first, rel=1e-9)
    # a monotone approach from below, no jump: bounded acceleration, no overshoot
    assert np.all(np.diff(speed) >= 0.0) and speed.max() <= 10.0 + 1e-9 and speed[-1] > 9.9
    assert accel.max() <= 10.0 * 5.0 / 11.0
    np.testing.assert_allclose(states.poses[0, :, 1:], 0.0, atol=1e-12)


def test_braking_plans_are_followed_with_a_lag_and_the_tracked_states_judged():
    # a plan braking at 4 m/s² from 4 m/s to a standstill at 1 s, the ego already braking at 4 m/s²:
    # the tracked acceleration never passes -4.0 m/s² by more than the lag's rounding and comfort holds
    t = np.minimum(PLAN_TIMES, 1.0)
    states = track_trajectories(straight(4.0 * t - 2.0 * t**2), ego_speed=4.0, ego_accel=-4.0)
    assert states.lon_accel[0].min() >= -4.0 - 1e-9
    assert comfort_checks(states)[0].all()
    # the same plan from 16 m/s (a 4 s brake): the lagging controller overshoots -4.05 m/s² in the
    # smoothed signal, as NAVSIM's simulation does (docs/benchmarks/navsim_equivalence.md)
    t = np.minimum(PLAN_TIMES, 4.0)
    long_brake = track_trajectories(straight(16.0 * t - 2.0 * t**2), ego_speed=16.0, ego_accel=-4.0)
    assert not comfort_checks(long_brake)[0, COMFORT_CHECKS.index("lon_accel")]


def test_a_circle_is_followed_after_the_wheel_turns_in():
    speed, yaw_rate = 5.0, 0.5
    yaw = yaw_rate * PLAN_TIMES
    plan = np.stack([10.0 * np.sin(yaw), 10.0 * (1 - np.cos(yaw)), yaw], axis=1)
    states = track_trajectories(plan, ego_speed=speed)
    # the wheel starts straight and turns in steadily (first lagging, then overshooting
    # atan(L / R) = 0.30 rad to catch up); the heading stays within 0.25 rad of the plan's
    steer = states.steering[0]
    assert steer[0] == 0.0 and np.all(np.diff(steer[:10]) > 0.0) and steer.max() > np.arctan(3.089 / 10.0)
    heading_error = states.poses[0, :, 2] - reference_poses(plan)[0, :, 2]
    assert np.abs(heading_error).max() < 0.25 and abs(heading_error[-1]) < 0.1
    np.testing.assert_allclose(states.speed[0], speed, rtol=0.01)
    np.testing.assert_allclose(states.lat_accel, 0.0)


def test_reverse_plans_are_tracked_backwards():
    states = track_trajectories(straight(-2.0 * PLAN_TIMES), ego_speed=-2.0)
    np.testing.assert_allclose(states.poses[0, :, 0], -2.0 * STATE_TIMES, atol=1e-9)
    np.testing.assert_allclose(states.speed[0], 2.0, atol=1e-9)
    np.testing.assert_allclose(states.velocity[0, :, 0], -2.0, atol=1e-9)


def test_bad_inputs_are_refused():
    with pytest.raises(ValueError, match=r"ego_accel must be a scalar or float\[2\]"):
        track_trajectories(np.zeros((2, 8, 3)), 0.0, np.zeros(3))
    with pytest.raises(ValueError, match="ego_speed is NaN"):
        track_trajectories(np.zeros((8, 3)), float("nan"))
    with pytest.raises(ValueError, match="tracking_horizon must be at least 2"):
        track_trajectories(np.zeros((8, 3)), 0.0, config=TrackerConfig(tracking_horizon=1))
