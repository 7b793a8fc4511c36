"""The expert never collides, never leaves the drivable area and keeps to the speed limit,
checked on the rendered voxels of many generated windows (not on the simulator's own state)."""

from __future__ import annotations

import numpy as np
import pytest

from adr1.occupancy import DRIVABLE, FREE, OCC3D, TINY, class_mask, ego_overlap, footprint_surface
from adr1.world.clips import anchor_keyframes, cut_scenario, lane_polygons
from adr1.world.generate import MAX_ATTEMPTS
from adr1.world.simulate import ExpertFailure, WorldConfig, simulate_log

DRIVABLE_TABLE = class_mask(DRIVABLE)


WORLD = frozenset(range(FREE))


def _check_clip(clip) -> None:
    overlap = ego_overlap(clip.semantics, clip.ego, WORLD)
    assert overlap.sum() == 0, f"{clip.id}: ego shares voxels with the world {overlap.tolist()}"
    for t, surface in enumerate(footprint_surface(clip.semantics, clip.grid, clip.ego_poses)):
        assert surface.size > 0
        assert DRIVABLE_TABLE[surface].all(), f"{clip.id} frame {t}: footprint surface classes {np.unique(surface).tolist()}"
    assert np.all(clip.ego_speed <= clip.speed_limit + 1e-3), f"{clip.id}: speed {clip.ego_speed.max()} > {clip.speed_limit}"


def _first_safe_log(seed: int, config: WorldConfig):
    for attempt in range(MAX_ATTEMPTS):
        try:
            return simulate_log(seed * 100 + attempt, config)
        except ExpertFailure:
            continue
    raise AssertionError(f"no safe draw for seed {seed}")


@pytest.mark.parametrize("seed", range(8))
def test_expert_is_safe_on_rendered_tiny_windows(seed: int) -> None:
    log = _first_safe_log(seed, WorldConfig(long_tail_rate=1.0))
    lanes = lane_polygons(log)
    for anchor in anchor_keyframes(log, stride=5):
        _check_clip(cut_scenario(log, "t", anchor, TINY, lanes).clip)


def test_expert_is_safe_on_rendered_occ3d_windows() -> None:
    log = _first_safe_log(42, WorldConfig(long_tail_rate=1.0))
    lanes = lane_polygons(log)
    for anchor in anchor_keyframes(log, stride=14):
        _check_clip(cut_scenario(log, "t", anchor, OCC3D, lanes).clip)


@pytest.mark.parametrize("grid", [TINY, OCC3D], ids=["tiny", "occ3d"])
def test_the_ego_stands_on_a_ramp_without_entering_it(grid) -> None:
    config = WorldConfig(long_tail_rate=0.0, topology_weights=(1.0, 0.0, 0.0, 0.0))
    log = next(lg for lg in (_first_safe_log(s, config) for s in range(40)) if lg.scenery.ramps and np.ptp(lg.ego_base_z) > 0.3)
    lanes = lane_polygons(log)
    on_ramp = np.nonzero(log.ego_base_z > log.ego_base_z.min() + 0.3)[0]
    anchors = sorted({min(max(int(n // 5), 3), len(log.times) // 5 - 8) for n in on_ramp[:: max(len(on_ramp) // 3, 1)]})
    for anchor in anchors:
        _check_clip(cut_scenario(log, "ramp", anchor, grid, lanes).clip)


def test_fixture_dataset_is_safe(tiny_dataset) -> None:
    for entry in tiny_dataset.entries():
        _check_clip(tiny_dataset.load_clip(entry["id"]))


def test_unsafe_drives_are_rejected_not_emitted() -> None:
    """The simulator refuses a drive whose footprint leaves the road (here: forced by a ramp-free map edge)."""
    from adr1.world.simulate import verify_expert

    log = _first_safe_log(3, WorldConfig(long_tail_rate=0.0))
    log.ego_poses = log.ego_poses.copy()
    log.ego_poses[10, 1] += 40.0
    with pytest.raises(ExpertFailure, match="step 10"):
        verify_expert(log)
