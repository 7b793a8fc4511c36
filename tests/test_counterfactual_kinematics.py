"""The blending kinematic model, its motion profile and its limits, on hand-computed cases."""

from __future__ import annotations

import math

import numpy as np
import pytest

from adr1.counterfactual import (
    EgoState,
    KinematicLimits,
    MotionProfile,
    SynthesisConfig,
    blend_positions,
    blend_trajectory,
    blend_weights,
    check_mix,
    inertial_positions,
    intercept_positions,
    limit_violation,
    motion_profile,
    path_headings,
    quotas,
)

DT = 0.5


def test_blend_weights_are_k_over_K_squared() -> None:
    assert np.allclose(blend_weights(6), [1 / 36, 4 / 36, 9 / 36, 16 / 36, 25 / 36, 1.0])
    assert np.allclose(blend_weights(1), [1.0])
    with pytest.raises(ValueError, match="at least 1"):
        blend_weights(0)


def test_inertial_motion_straight_and_on_a_circle() -> None:
    straight = inertial_positions(EgoState(1.0, 2.0, 0.0, speed=10.0), 3, DT)
    assert np.allclose(straight, [[6.0, 2.0], [11.0, 2.0], [16.0, 2.0]])
    # v = pi m/s at pi/2 rad/s: a circle of radius 2 m, a quarter of it per second.
    turning = inertial_positions(EgoState(0.0, 0.0, 0.0, speed=math.pi, yaw_rate=math.pi / 2), 4, DT)
    assert np.allclose(turning[1], [2.0, 2.0])
    assert np.allclose(turning[3], [0.0, 4.0], atol=1e-12)


def test_intercept_line_reaches_the_aim_at_the_impact_frame_and_carries_on() -> None:
    line = intercept_positions(EgoState(0.0, 0.0, 0.0, 5.0), np.array([12.0, 6.0]), impact_frame=3, horizon=6)
    assert np.allclose(line[2], [12.0, 6.0])
    assert np.allclose(line[5], [24.0, 12.0])
    assert np.allclose(line[0], [4.0, 2.0])
    with pytest.raises(ValueError, match="impact frame"):
        intercept_positions(EgoState(0.0, 0.0, 0.0, 5.0), np.zeros(2), impact_frame=7, horizon=6)


def test_noise_free_blend_starts_inertial_and_ends_on_the_target() -> None:
    state = EgoState(0.0, 0.0, 0.0, speed=8.0)
    aim = np.array([24.0, 6.0])
    p = blend_positions(state, aim, impact_frame=6, horizon=6, dt=DT)
    # p_k = (1 - g) (4k, 0) + g (4k, k) with g = (k/6)^2: hand values.
    assert np.allclose(p[0], [4.0, 1 / 36])
    assert np.allclose(p[2], [12.0, 0.75])
    assert np.allclose(p[5], aim)
    assert np.hypot(*(p[0] - inertial_positions(state, 6, DT)[0])) < 0.03


def test_noise_is_seeded_and_sized() -> None:
    state = EgoState(0.0, 0.0, 0.0, speed=8.0)
    aim = np.array([24.0, 6.0])
    a = blend_positions(state, aim, 6, 6, DT, noise_sigma=0.05, rng=np.random.default_rng(3))
    b = blend_positions(state, aim, 6, 6, DT, noise_sigma=0.05, rng=np.random.default_rng(3))
    clean = blend_positions(state, aim, 6, 6, DT)
    assert np.array_equal(a, b)
    assert 0 < np.abs(a - clean).max() < 0.3
    with pytest.raises(ValueError, match="seeded rng"):
        blend_positions(state, aim, 6, 6, DT, noise_sigma=0.05)


def test_headings_are_path_tangents() -> None:
    state = EgoState(0.0, 0.0, 0.0, speed=1.0)
    diagonal = np.array([[1.0, 1.0], [2.0, 2.0], [3.0, 3.0]])
    assert np.allclose(path_headings(state, diagonal), math.pi / 4)
    # Central difference at the middle pose, last segment at the end, previous heading when standing still.
    bend = np.array([[1.0, 0.0], [2.0, 0.0], [2.0, 1.0]])
    assert np.allclose(path_headings(state, bend), [0.0, math.atan2(1.0, 1.0), math.pi / 2])
    still = np.zeros((2, 2))
    assert np.allclose(path_headings(EgoState(0.0, 0.0, 0.3, 0.0), still), 0.3)
    poses = blend_trajectory(state, np.array([3.0, 3.0]), 3, 3, DT)
    assert poses.shape == (3, 3)


def test_motion_profile_hand_values() -> None:
    state = EgoState(0.0, 0.0, 0.0, speed=8.0)
    poses = np.array([[4.0, 0.0, 0.0], [8.5, 0.0, 0.0], [13.5, 0.0, 0.0]])
    prof = motion_profile(state, poses, DT)
    assert np.allclose(prof.speed, [8.0, 9.0, 10.0])
    assert np.allclose(prof.accel, [0.0, 2.0, 2.0])
    assert np.allclose(prof.curvature, 0.0)
    # Points on a circle of radius 10 m, 2 m of arc apart, starting tangent to the heading.
    theta = np.arange(1, 5) * 0.2
    arc = np.stack([10 * np.sin(theta), 10 * (1 - np.cos(theta)), theta], axis=1)
    prof = motion_profile(EgoState(0.0, 0.0, 0.0, speed=2 * math.sin(0.1) * 10 / DT), arc, DT)
    assert np.allclose(prof.curvature, 0.1, rtol=0.01)
    assert np.allclose(prof.lat_accel, prof.speed**2 * 0.1, rtol=0.02)


def test_limit_violation_names_the_broken_limit() -> None:
    lim = KinematicLimits()
    ok = MotionProfile(speed=np.array([10.0]), accel=np.array([1.0]), curvature=np.array([0.01]), lat_accel=np.array([1.0]))
    assert limit_violation(ok, lim) is None
    for field, value, name in (
        ("speed", 15.5, "speed"),
        ("accel", -4.5, "long_accel"),
        ("curvature", 0.3, "curvature"),
        ("lat_accel", 6.5, "lat_accel"),
    ):
        bad = MotionProfile(**{**ok.__dict__, field: np.array([value])})
        assert limit_violation(bad, lim) == name
    assert lim.max_curvature == pytest.approx(math.tan(0.61) / 3.089)


def test_config_checks_and_quotas() -> None:
    assert quotas(200, (0.4, 0.3, 0.3)) == {"dynamic": 80, "static": 60, "offroad": 60}
    assert quotas(1800, (0.4, 0.3, 0.3)) == {"dynamic": 720, "static": 540, "offroad": 540}
    assert quotas(6, (0.4, 0.3, 0.3)) == {"dynamic": 2, "static": 2, "offroad": 2}
    assert sum(quotas(7, (0.4, 0.3, 0.3)).values()) == 7
    with pytest.raises(ValueError, match="sum to 1"):
        check_mix((0.5, 0.3, 0.3))
    with pytest.raises(ValueError, match="three"):
        check_mix((0.5, 0.5))
    with pytest.raises(ValueError, match="offroad_threshold"):
        SynthesisConfig(offroad_threshold=0.0)
    with pytest.raises(ValueError, match="max_steer"):
        KinematicLimits(max_steer=2.0)
