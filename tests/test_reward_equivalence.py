"""The fast path equals the full-grid reference, and its batched pieces equal the shared per-pose helpers."""

from __future__ import annotations

import numpy as np
import pytest

from adr1.occupancy import (
    FREE,
    NAVSIM_EGO,
    OCC3D,
    TINY,
    GridSpec,
    class_mask,
    connected_components,
    ego_columns,
    ego_footprints,
    stamp_ego,
)
from adr1.reward import (
    PAPER_NON_DRIVABLE,
    RewardConfig,
    compute_rewards,
    ego_levels,
    reference_rewards,
    touching_components,
)
from adr1.reward.collision import box_voxels
from adr1.reward.membership import class_runs, in_classes

SMALL = GridSpec((48, 40, 8), (0.5, 0.5, 0.4), (-8.0, -10.0, -1.0), name="small")
ROUTE = np.array([[-10.0, 0.0], [0.0, 0.0], [10.0, 5.0], [20.0, 5.0]])


def random_scene(rng: np.random.Generator, rollouts: int, frames: int, grid: GridSpec = SMALL) -> tuple[np.ndarray, np.ndarray]:
    """Cluttered random worlds (mixed surfaces, a second surface layer, obstacle noise) and random poses over the grid."""
    X, Y, _ = grid.shape
    sem = np.full((rollouts, frames, *grid.shape), FREE, dtype=np.uint8)
    sem[..., 0] = rng.choice([11, 11, 11, 12, 13, 14, 16], size=(rollouts, frames, X, Y))
    sem[..., 1] = np.where(rng.random((rollouts, frames, X, Y)) < 0.3, 11, FREE)
    clutter = rng.random(sem.shape) < rng.uniform(0.03, 0.3)
    sem[clutter] = rng.integers(0, 17, size=int(clutter.sum()))
    lo, hi = np.array(grid.range_min[:2]) - 3.0, np.array(grid.range_max[:2]) + 3.0
    xy = rng.uniform(lo, hi, size=(rollouts, frames, 2))
    yaw = rng.uniform(-np.pi, np.pi, size=(rollouts, frames, 1))
    return sem, np.concatenate([xy, yaw], axis=2)


def assert_same(fast, ref) -> None:
    for name, value in fast.as_dict().items():
        other = ref.as_dict()[name]
        if value.dtype.kind in "iu":
            np.testing.assert_array_equal(value, other, err_msg=name)
        else:
            np.testing.assert_allclose(value, other, rtol=1e-12, atol=1e-15, err_msg=name)


@pytest.mark.parametrize("seed", range(6))
def test_fast_path_equals_reference_on_random_scenes(seed):
    rng = np.random.default_rng(seed)
    sem, traj = random_scene(rng, rollouts=3, frames=3)
    base = rng.choice([-0.6, -0.45, -0.3, 0.2, 0.55], size=(3, 3))
    config = [RewardConfig(), RewardConfig.paper(), RewardConfig(non_drivable=PAPER_NON_DRIVABLE | {FREE}, clearance_margin=0.9)][seed % 3]
    ref = reference_rewards(sem, traj, SMALL, ROUTE, 4.0, config, base)
    assert ref.collision_hits.sum() > 0  # the scenes do exercise the collision term
    for margin in (0.0, 2.0):
        assert_same(compute_rewards(sem, traj, SMALL, ROUTE, 4.0, config, base, crop_margin_m=margin), ref)


@pytest.mark.parametrize("seed", range(3))
def test_fast_path_equals_reference_with_imagined_egos(seed):
    rng = np.random.default_rng(10 + seed)
    sem, traj = random_scene(rng, rollouts=3, frames=3)
    base = rng.choice([-0.6, -0.3, 0.2], size=(3, 3))
    config = [RewardConfig(), RewardConfig.paper(), RewardConfig(non_drivable=PAPER_NON_DRIVABLE | {FREE})][seed]
    # per frame: the commanded stamp, a stamp at another pose, a ragged blob of it, or nothing
    stamps = np.stack([stamp_ego(SMALL, poses, config.ego, b) for poses, b in zip(traj, base)])
    _, elsewhere = random_scene(rng, rollouts=3, frames=3)
    other = np.stack([stamp_ego(SMALL, poses, config.ego) for poses in elsewhere])
    ragged = other & (rng.random(other.shape) < 0.7)
    pick = rng.integers(0, 4, size=(3, 3))[..., None, None, None]
    ego = np.where(pick == 0, stamps, np.where(pick == 1, other, np.where(pick == 2, ragged, False)))
    ref = reference_rewards(sem, traj, SMALL, ROUTE, 4.0, config, base, ego=ego)
    assert_same(compute_rewards(sem, traj, SMALL, ROUTE, 4.0, config, base, ego=ego), ref)
    assert_same(
        compute_rewards(sem, traj, SMALL, ROUTE, 4.0, config, base, ego=ego[:, :2]),
        reference_rewards(sem, traj, SMALL, ROUTE, 4.0, config, base, ego=ego[:, :2]),
    )


def test_long_obstacles_reaching_beyond_any_crop():
    rng = np.random.default_rng(7)
    sem, _ = random_scene(rng, rollouts=2, frames=2)
    sem[..., 1:] = np.where(sem[..., 1:] < 17, FREE, sem[..., 1:])  # clear the clutter ...
    sem[0, :, :, 20, 1:4] = 1  # ... then a barrier along the whole x range,
    sem[0, :, 30, :, 2] = 15  # a wall across the whole y range joined to it,
    sem[1, :, 5:45, 5:35, 3] = 16  # and a canopy slab wider than the first crop
    sem[1, :, 24, 20, 1:3] = 16  # on a trunk under the ego
    traj = np.array([[[2.0, 0.3, 0.0], [13.0, -1.0, 0.5]], [[0.0, -1.0, 0.1], [-1.0, 0.0, 1.4]]])
    ref = reference_rewards(sem, traj, SMALL, ROUTE, 4.0)
    assert np.all(ref.collision_hits >= 1)
    for margin in (0.0, 1.0, 2.0):
        assert_same(compute_rewards(sem, traj, SMALL, ROUTE, 4.0, crop_margin_m=margin), ref)


def test_touching_components_are_whole_whatever_the_margin():
    rng = np.random.default_rng(3)
    frame = np.where(rng.random(SMALL.shape) < 0.28, 4, FREE).astype(np.uint8)  # near percolation: huge, winding components
    pose = np.array([1.0, 0.5, 0.3])
    ix, iy = ego_columns(SMALL, pose)
    labels, count = connected_components(class_mask({4})[frame])
    ego = stamp_ego(SMALL, pose[None])[0]
    inter = np.bincount(labels[ego], minlength=count + 1)[1:]
    sizes = np.bincount(labels.ravel(), minlength=count + 1)[1:]
    want = sorted(zip(inter[inter > 0].tolist(), sizes[inter > 0].tolist()))
    k = np.nonzero(ego.any(axis=(0, 1)))[0]
    for margin in (0, 1, 3, 100):
        got_inter, got_sizes = touching_components(frozenset({4}), frame, *box_voxels(ix, iy, int(k[0]), int(k[-1]) + 1), (margin, margin))
        assert sorted(zip(got_inter.tolist(), got_sizes.tolist())) == want


@pytest.mark.parametrize("grid", [OCC3D, TINY, SMALL], ids=lambda g: g.name)
def test_footprints_match_ego_columns(grid):
    rng = np.random.default_rng(0)
    lo, hi = np.array(grid.range_min[:2]) - 4.0, np.array(grid.range_max[:2]) + 4.0
    poses = np.concatenate([rng.uniform(lo, hi, (300, 2)), rng.uniform(-4, 4, (300, 1))], axis=1)
    poses[:40, 2] = 0.0
    poses[40:80, 2] = np.pi / 2
    poses[80:120, :2] = np.round(poses[80:120, :2] / grid.voxel[0]) * grid.voxel[0]  # centres on column edges
    fp = ego_footprints(grid, poses)
    for p, pose in enumerate(poses):
        want = sorted(zip(*(a.tolist() for a in ego_columns(grid, pose))))
        assert sorted(zip(*(a.tolist() for a in fp.columns(p)))) == want
    np.testing.assert_array_equal(fp.counts, [ego_columns(grid, pose)[0].size for pose in poses])
    np.testing.assert_array_equal(fp.box, np.repeat(np.arange(len(poses)), fp.counts))


def test_ego_levels_match_stamp_ego():
    grid = SMALL
    bases = np.array([-0.6, -0.45, -0.2, 0.0, 0.31, 1.0, 5.0, -4.0])
    body, bubble = ego_levels(grid, bases, NAVSIM_EGO, 0.5)
    for n, base in enumerate(bases):
        stamped = stamp_ego(grid, np.array([[0.0, 0.0, 0.0]]), NAVSIM_EGO, np.array([base]))[0].any(axis=(0, 1))
        np.testing.assert_array_equal(body[n], stamped)
        if bubble[n].any():
            first = int(np.nonzero(bubble[n])[0][0])
            assert not body[n, first:].any() and grid.edges(2)[first] < base + NAVSIM_EGO.height + 0.5
    assert not bubble[6].any()  # the ego above the grid has no bubble inside it


def test_in_classes_equals_the_class_table():
    values = np.arange(256, dtype=np.uint8).reshape(16, 16)
    for ids in (
        frozenset(),
        frozenset({15}),
        frozenset({0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 15, 16}),
        frozenset({12, 13, 14, 16, 17}),
        frozenset({2, 4, 6}),
    ):
        table = np.zeros(256, dtype=bool)
        table[list(ids)] = True
        np.testing.assert_array_equal(in_classes(values, ids), table[values])
    assert class_runs(frozenset({0, 1, 2, 5, 7, 8})) == [(0, 2), (5, 5), (7, 8)]
