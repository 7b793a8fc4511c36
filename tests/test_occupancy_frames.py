"""The ego-centred conversion on hand-computed cases: a known shift, a known 90° turn, valid masks, agent boxes."""

from __future__ import annotations

import numpy as np
import pytest

from adr1.data import AgentTable
from adr1.data.frames import FrameWindow, agents_in_frame
from adr1.occupancy import FREE, GridSpec, stamp_ego
from adr1.occupancy.frames import check_frame, ego_at_origin, restamp_at_poses, to_anchor_frame, to_ego_frames
from adr1.world_model import History, Imagination, imagination_in_frame
from helpers.road_clips import HISTORY, ROAD_GRID, crash_clip

# 10 x 10 x 4 voxels of 1 m centred on the origin: index i has centre -4.5 + i along x and y.
SMALL = GridSpec(shape=(10, 10, 4), voxel=(1.0, 1.0, 1.0), range_min=(-5.0, -5.0, -1.0), name="small")
SHIFT = np.array([[2.0, 0.0, 0.0]])
TURN = np.array([[0.0, 0.0, np.pi / 2]])


def _marked() -> np.ndarray:
    volume = np.full((1, *SMALL.shape), FREE, np.uint8)
    volume[0, 8, 5, 1] = 4  # a car voxel 3.5 m ahead, 0.5 m left
    volume[0, 2, 7, 0] = 11
    return volume


def test_a_shift_moves_the_world_back_and_uncovers_the_far_end() -> None:
    volume = _marked()
    ego, covered = to_ego_frames(volume, SMALL, SHIFT, FREE)
    # the ego 2 m further ahead sees the car 1.5 m ahead: voxel x' = 1.5 is index 6
    assert ego[0, 6, 5, 1] == 4 and ego[0, 0, 7, 0] == 11 and np.count_nonzero(ego != FREE) == 2
    # ego-frame voxels with centre x' >= 3.5 come from anchor x >= 5.5, off the grid
    np.testing.assert_array_equal(covered[0].all(axis=(1, 2)), [True] * 8 + [False] * 2)
    assert not covered[0, 8:].any() and (ego[0, 8:] == FREE).all()
    back, back_covered = to_anchor_frame(ego, SMALL, SHIFT, FREE)
    np.testing.assert_array_equal(back[0, 2:], volume[0, 2:])
    assert not back_covered[0, :2].any() and back_covered[0, 2:].all()


def test_a_quarter_turn_to_the_left_puts_what_was_ahead_on_the_right() -> None:
    volume = _marked()
    ego, covered = to_ego_frames(volume, SMALL, TURN, FREE)
    assert covered.all()  # a square grid centred on the turn covers itself
    # anchor (3.5, 0.5) seen facing +y: x' = 0.5 (index 5), y' = -3.5 (index 1)
    assert ego[0, 5, 1, 1] == 4
    # in general ego'[i, j] = anchor[9 - j, i]
    np.testing.assert_array_equal(ego[0], np.transpose(volume[0][::-1], (1, 0, 2)))
    back, _ = to_anchor_frame(ego, SMALL, TURN, FREE)
    np.testing.assert_array_equal(back, volume)


def test_the_ego_is_restamped_at_the_origin_at_its_own_levels() -> None:
    poses = np.array([[2.0, 1.0, 0.3], [-1.0, 0.0, np.pi / 2]])
    stored = stamp_ego(SMALL, poses, base_z=np.array([-0.6, 0.4]))  # the second on a step 1 m higher
    origin = ego_at_origin(SMALL, stored)
    at_origin = stamp_ego(SMALL, np.zeros((2, 3)), base_z=np.array([-0.6, 0.4]))
    np.testing.assert_array_equal(origin, at_origin)
    np.testing.assert_array_equal(origin.any(axis=(1, 2)), stored.any(axis=(1, 2)))


def test_an_imagined_origin_stamp_comes_back_as_the_stamp_at_its_pose() -> None:
    poses = np.array([[[1.0, 0.5, 0.4], [-1.0, 1.0, 2.0]]])
    centred = stamp_ego(SMALL, np.zeros((2, 3)), base_z=np.array([-0.6, 0.4]))[None]
    warped = np.stack([to_anchor_frame(centred[0], SMALL, poses[0], False)[0]])
    want = stamp_ego(SMALL, poses[0], base_z=np.array([-0.6, 0.4]))[None]
    assert not np.array_equal(warped, want)  # a rotated box warped voxel by voxel is jagged
    np.testing.assert_array_equal(restamp_at_poses(centred, warped, SMALL, poses), want)
    ragged = centred.copy()
    ragged[0, 1, 5, 5, 2] = False  # not a stamp: it keeps its warp, and the other frame is still re-stamped
    got = restamp_at_poses(ragged, warped, SMALL, poses)
    np.testing.assert_array_equal(got[0, 1], warped[0, 1])
    np.testing.assert_array_equal(got[0, 0], want[0, 0])
    empty = np.zeros_like(centred)
    np.testing.assert_array_equal(restamp_at_poses(empty, empty, SMALL, poses), empty)


def test_a_clip_window_in_ego_frames_moves_volumes_valid_and_boxes() -> None:
    clip = crash_clip()  # ego at x = -6, -4, .., 12 on y = 0; a car parked with centre x = 11
    clip.valid[HISTORY, 20, 3, 1] = False  # one voxel of the logged frame has unknown truth
    window = FrameWindow.of_clip(clip, HISTORY, clip.num_frames).in_frame("ego")
    assert window.frame == "ego" and window.num_frames == 6
    for k, x in enumerate(clip.ego_poses[HISTORY:, 0]):
        # ROAD_GRID's x index i has centre -7.5 + i; it is covered while -7.5 + i + x < 16
        covered = int(np.ceil(23.5 - x))
        assert np.count_nonzero(window.valid[k, :covered]) == covered * 12 * 4 - (k == 0)
        assert not window.valid[k, covered:].any()
        shift = int(x)
        np.testing.assert_array_equal(window.semantics[k, :covered], clip.semantics[HISTORY + k, shift : shift + covered])
        np.testing.assert_array_equal(window.instances[k, :covered], clip.instances[HISTORY + k, shift : shift + covered])
        np.testing.assert_array_equal(window.ego[k], stamp_ego(ROAD_GRID, np.zeros((1, 3)))[0])
    # the stored invalid voxel of future frame 0 (ego at x = 2) lies at x index 18 ego-centred
    assert not window.valid[0, 18, 3, 1] and window.valid[0, 17, 3, 1]
    np.testing.assert_allclose(window.agents.center[:, 0], 11.0 - clip.ego_poses[HISTORY:, 0])
    np.testing.assert_allclose(window.agents.center[:, 1:], clip.agents.center[clip.agents.frame >= HISTORY][:, 1:])
    # back to the anchor frame: the car and the road where the ego frame covered them
    back = window.in_frame("anchor")
    assert back.frame == "anchor" and (back.semantics[back.valid] == clip.semantics[HISTORY:][back.valid]).all()
    np.testing.assert_allclose(back.agents.center, clip.agents.center[clip.agents.frame >= HISTORY], atol=1e-5)


def test_agent_boxes_and_velocities_turn_with_the_frame() -> None:
    agents = AgentTable(
        frame=np.array([3], np.int32),
        id=np.array([1], np.int32),
        cls=np.array([4], np.uint8),
        center=np.array([[3.0, 1.0, 0.15]], np.float32),
        size=np.array([[4.0, 2.0, 1.5]], np.float32),
        yaw=np.array([0.0], np.float32),
        velocity=np.array([[2.0, 0.0]], np.float32),
    )
    turned = agents_in_frame(agents, TURN, 3, "anchor", "ego")
    np.testing.assert_allclose(turned.center, [[1.0, -3.0, 0.15]], atol=1e-6)
    np.testing.assert_allclose(turned.yaw, [-np.pi / 2], atol=1e-6)
    np.testing.assert_allclose(turned.velocity, [[0.0, -2.0]], atol=1e-6)
    back = agents_in_frame(turned, TURN, 3, "ego", "anchor")
    np.testing.assert_allclose(back.center, agents.center, atol=1e-6)
    np.testing.assert_allclose(back.velocity, agents.velocity, atol=1e-6)
    with pytest.raises(ValueError, match=r"outside the window 4\.\.4"):
        agents_in_frame(agents, TURN, 4, "anchor", "ego")


def test_history_in_either_frame() -> None:
    clip = crash_clip()
    anchor, ego = History.from_clip(clip), History.from_clip(clip, frame="ego")
    assert anchor.frame == "anchor" and ego.frame == "ego"
    np.testing.assert_array_equal(ego.ego_poses, anchor.ego_poses)
    # the last history frame is the anchor frame itself
    np.testing.assert_array_equal(ego.semantics[-1], anchor.semantics[-1])
    # frame 0 (ego at x = -6): the car centre at 11 m is 17 m ahead
    np.testing.assert_allclose(ego.agents.at_frame(0).center[:, 0], [17.0])
    assert not ego.semantics.flags.writeable and anchor.in_frame("anchor") is anchor
    assert ego.in_frame("anchor").frame == "anchor"
    with pytest.raises(ValueError, match="unknown frame 'world'"):
        History.from_clip(clip, frame="world")
    with pytest.raises(ValueError, match="unknown frame"):
        check_frame("bev")


def test_an_imagination_converts_labels_ego_and_probabilities_along_its_trajectory() -> None:
    sem = _marked()[None]  # G = 1, F = 1
    prob = np.zeros((1, 1, 18, *SMALL.shape), np.float32)
    np.put_along_axis(prob, sem[:, :, None].astype(np.int64), 1.0, axis=2)
    ego = np.zeros(sem.shape, bool)
    ego[0, 0, 7, 5, 2] = True
    imagined = Imagination(sem, ego, prob)
    out = imagination_in_frame(imagined, SMALL, SHIFT[None], "anchor", "ego")
    np.testing.assert_array_equal(out.semantics[0], to_ego_frames(sem[0], SMALL, SHIFT, FREE)[0])
    assert out.ego[0, 0, 5, 5, 2] and np.count_nonzero(out.ego) == 1  # the imagined ego is warped, not re-stamped
    assert out.probabilities is not None and out.probabilities[0, 0, 4, 6, 5, 1] == 1.0
    np.testing.assert_array_equal(out.probabilities.sum(axis=2), 1.0)  # uncovered voxels: certainly free
    assert (out.probabilities[0, 0, FREE, 8:] == 1.0).all()
    assert imagination_in_frame(imagined, SMALL, SHIFT[None], "ego", "ego") is imagined
