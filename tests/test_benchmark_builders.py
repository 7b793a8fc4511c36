"""The hand-built road clips of :mod:`helpers.road_clips` are well formed and hold what they say."""

from __future__ import annotations

import numpy as np

from adr1.data import HISTORY, Clip
from helpers.road_clips import T, crash_clip, passing_clip, stop_clip


def test_hand_built_clips_are_valid_and_hold_what_they_say() -> None:
    crash, stop, passing = crash_clip(), stop_clip(), passing_clip()
    assert crash.failure_type == "dynamic" and stop.failure_type == "none"
    car_voxels = 4 * 2 * 2  # 4 m x 2 m footprint, levels 1 and 2
    assert np.count_nonzero(crash.instances[0] == 1) == car_voxels
    assert np.count_nonzero(passing.instances[HISTORY] == 7) == car_voxels
    # the passing car advances one voxel per frame
    xs = [np.argwhere(passing.instances[t] == 7)[:, 0].min() for t in range(T)]
    assert np.diff(xs).tolist() == [1] * (T - 1)

    # the crash clip's ego overlaps the car from frame 6 on, the stop clip's never
    def overlap(c: Clip) -> list[int]:
        return [int(np.count_nonzero(c.ego[t] & (c.semantics[t] == 4))) for t in range(T)]

    assert [n > 0 for n in overlap(crash)] == [False] * 6 + [True] * 4
    assert max(overlap(stop)) == 0
