"""Instances and agent boxes from the voxels alone (adr1.occupancy.instances) and from annotated boxes
(adr1.occ3d.nuscenes_instances) on hand-built sequences with known boxes and motion."""

from __future__ import annotations

import math

import numpy as np
import pytest

from adr1.occ3d.nuscenes_instances import SampleBoxes, annotation_instances
from adr1.occupancy import FREE, OCC3D, TINY, pose_to_matrix, rasterise_boxes
from adr1.occupancy.instances import decompose_instances

CAR, PEDESTRIAN, BUS, BARRIER = 4, 7, 3, 1
DT = 0.5
"""Seconds between frames (2 Hz, a clip's)."""


def _world(
    frames: int,
    boxes: list[tuple[int, tuple[float, float], tuple[float, float, float], float, tuple[float, float]]],
    grid=OCC3D,
    dt: float = DT,
) -> np.ndarray:
    """semantics[T, X, Y, Z]: road at z index 0 and each box (cls, start xy, size lwh, yaw, velocity) moving at constant velocity."""
    semantics = np.full((frames, *grid.shape), FREE, np.uint8)
    semantics[:, :, :, 0] = 11
    for t in range(frames):
        for cls, (x, y), (length, width, height), yaw, (vx, vy) in boxes:
            centre = (x + vx * dt * t, y + vy * dt * t, -0.6 + 0.5 * height)
            rasterise_boxes(semantics[t], grid, [centre], [(length, width, height)], [yaw], cls)
    return semantics


def test_two_moving_cars_and_a_pedestrian_keep_their_ids_and_get_their_motion() -> None:
    semantics = _world(
        6,
        [
            (CAR, (10.0, 4.0), (4.4, 1.8, 1.6), math.radians(30), (2.0, 0.0)),
            (CAR, (-12.0, -6.0), (4.8, 2.0, 1.6), 0.0, (0.0, 0.0)),
            (PEDESTRIAN, (10.0, 6.5), (0.8, 0.8, 1.6), 0.0, (0.0, -1.0)),
        ],
    )
    instances, agents = decompose_instances(semantics, OCC3D, frame_dt=DT)
    assert instances.dtype == np.int32 and instances.shape == semantics.shape
    assert sorted(set(agents.id.tolist())) == [1, 2, 3] and len(agents) == 18
    assert ((instances > 0) == np.isin(semantics, [CAR, PEDESTRIAN])).all()
    by_class = {int(c): agents.select(agents.cls == c) for c in np.unique(agents.cls)}
    moving = by_class[CAR].select(by_class[CAR].center[:, 0] > 0)
    parked = by_class[CAR].select(by_class[CAR].center[:, 0] < 0)
    assert len(set(moving.id.tolist())) == 1 and len(set(parked.id.tolist())) == 1
    # Backward differences: 0 at a track's first observation, then the step from the frame before.
    np.testing.assert_allclose(moving.velocity, [[0.0, 0.0]] + [[2.0, 0.0]] * 5, atol=0.25)
    np.testing.assert_allclose(parked.velocity, 0.0, atol=1e-6)
    # The pedestrian moves 0.5 m a frame on a 0.4 m grid: each step is off by up to one voxel in 0.5 s (0.8 m/s),
    # while the steps telescope to its true displacement.
    ped_vy = by_class[PEDESTRIAN].velocity[:, 1]
    assert ped_vy[0] == 0.0 and np.abs(ped_vy[1:] + 1.0).max() <= 0.8 + 1e-5
    assert ped_vy[1:].mean() == pytest.approx(-1.0, abs=0.4 / 2.5)
    yaw_error = (moving.yaw - math.radians(30) + np.pi) % (2 * np.pi) - np.pi
    assert np.abs(yaw_error[1:]).max() < math.radians(8), "PCA heading, turned to the direction of travel once it is seen moving"
    assert abs(math.sin(yaw_error[0])) < math.sin(math.radians(8)), "first sight: PCA's axis, either way along it"
    np.testing.assert_allclose(np.sin(parked.yaw), 0.0, atol=1e-6)  # axis-aligned box: heading 0 or pi
    np.testing.assert_allclose(parked.size[0], [4.8, 2.0, 1.6], atol=0.41)
    np.testing.assert_allclose(parked.center[0], [-12.0, -6.0, 0.2], atol=0.21)
    for t in range(6):
        ids = set(np.unique(instances[t]).tolist()) - {0}
        assert ids == set(agents.at_frame(t).id.tolist())


def test_touching_agents_of_different_classes_and_noise() -> None:
    semantics = _world(
        2,
        [
            (CAR, (0.0, 8.0), (4.0, 2.0, 1.6), 0.0, (0.0, 0.0)),
            (BUS, (0.0, 10.4), (4.0, 2.8, 2.8), 0.0, (0.0, 0.0)),
            (BARRIER, (5.0, 8.0), (2.0, 0.4, 1.0), 0.0, (0.0, 0.0)),
        ],
    )
    semantics[:, 150, 30, 5] = PEDESTRIAN  # one isolated voxel: DBSCAN noise
    instances, agents = decompose_instances(semantics, OCC3D, frame_dt=DT)
    assert sorted(set(agents.cls.tolist())) == [BUS, CAR], "the barrier is static, the lone voxel noise"
    assert len(set(agents.id.tolist())) == 2
    assert instances[:, 150, 30, 5].tolist() == [0, 0]
    assert not (instances[semantics == BARRIER]).any()


def test_gate_and_empty_sequences() -> None:
    semantics = _world(3, [(CAR, (0.0, 0.0), (4.0, 2.0, 1.6), 0.0, (30.0, 0.0))])  # 15 m a frame
    _, agents = decompose_instances(semantics, OCC3D, frame_dt=DT, gate_m=6.0)
    assert len(set(agents.id.tolist())) == 3
    _, agents = decompose_instances(semantics, OCC3D, frame_dt=DT, gate_m=20.0)
    assert len(set(agents.id.tolist())) == 1
    np.testing.assert_allclose(agents.velocity[:, 0], [0.0, 30.0, 30.0], atol=0.5)
    empty = np.full((4, *TINY.shape), FREE, np.uint8)
    instances, agents = decompose_instances(empty, TINY, frame_dt=DT)
    assert len(agents) == 0 and not instances.any()
    with pytest.raises(ValueError, match="gate_m > 0"):
        decompose_instances(empty, TINY, frame_dt=DT, gate_m=0.0)
    with pytest.raises(ValueError, match="shape"):
        decompose_instances(empty[0], TINY, frame_dt=DT)


def test_a_track_survives_one_missed_frame() -> None:
    semantics = _world(4, [(CAR, (0.0, 0.0), (4.0, 2.0, 1.6), 0.0, (2.0, 0.0))])
    semantics[2][semantics[2] == CAR] = FREE
    _, agents = decompose_instances(semantics, OCC3D, frame_dt=DT)
    assert agents.frame.tolist() == [0, 1, 3] and set(agents.id.tolist()) == {1}
    _, agents = decompose_instances(semantics, OCC3D, frame_dt=DT, max_missed=0)
    assert len(set(agents.id.tolist())) == 2


def test_annotation_boxes_move_into_the_anchor_frame_and_claim_their_voxels() -> None:
    # The anchor ego stands at (100, 50) in the world, heading +y; a car 10 m ahead of it, parallel.
    world_from_anchor = pose_to_matrix(100.0, 50.0, np.pi / 2)
    yaw_q = [math.cos(np.pi / 4), 0.0, 0.0, math.sin(np.pi / 4)]
    boxes = SampleBoxes(
        instance=("car-a", "ped-b"),
        cls=np.array([CAR, PEDESTRIAN], np.uint8),
        center=np.array([[100.0, 60.0, 0.2], [95.0, 55.0, 0.2]]),
        size=np.array([[4.0, 2.0, 1.6], [0.8, 0.8, 1.6]]),
        rotation=np.array([yaw_q, [1.0, 0.0, 0.0, 0.0]]),
        velocity=np.array([[0.0, 3.0, 0.0], [1.0, 0.0, 0.0]]),
    )
    only_car = SampleBoxes(("car-a",), boxes.cls[:1], boxes.center[:1], boxes.size[:1], boxes.rotation[:1], boxes.velocity[:1])
    semantics = _world(2, [(CAR, (10.0, 0.0), (4.0, 2.0, 1.6), 0.0, (0.0, 0.0))])
    instances, agents = annotation_instances(semantics, OCC3D, [boxes, only_car], np.linalg.inv(world_from_anchor))
    car = agents.select(agents.cls == CAR)
    np.testing.assert_allclose(car.center, [[10.0, 0.0, 0.2]] * 2, atol=1e-5)
    np.testing.assert_allclose(car.yaw, 0.0, atol=1e-6)
    np.testing.assert_allclose(car.velocity, [[3.0, 0.0]] * 2, atol=1e-6)
    ped = agents.select(agents.cls == PEDESTRIAN)
    np.testing.assert_allclose(ped.center, [[5.0, 5.0, 0.2]], atol=1e-5)
    np.testing.assert_allclose(ped.velocity, [[0.0, -1.0]], atol=1e-6)
    assert car.id.tolist() == [1, 1] and ped.id.tolist() == [2] and agents.frame.tolist() == [0, 0, 1]
    assert ((instances == 1) == (semantics == CAR)).all(), "the car's voxels, and only those, take its id"
    assert not (instances == 2).any(), "no pedestrian voxels in the semantics"
