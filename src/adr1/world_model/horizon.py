"""Extending an imagined future past the horizon a world model was trained for.

World models imagine F = 6 frames (t + 0.5 .. 3 s) but a plan has 8 poses (4 s), all of which the
PDM score judges. :func:`extend_horizon` adds the missing frames by constant-velocity
extrapolation of the last imagined second, from the occupancy alone (an imagination has no
instance ids): the dynamic-class voxels of the last two frames are cut into connected components
(26-neighbour), each component of the last frame is matched to one of the frame before (the
assignment minimising the summed centroid distance, pairs farther apart than ``max_speed *
frame_dt`` left unmatched), and in every added frame each component is pasted shifted by its
matched displacement per frame, rounded to whole voxels in x and y; an unmatched component stays
where it is. Everything that is not a dynamic class is held as in the last frame (the world is
non-reactive and its static part, in the anchor frame, does not move); the cut-out voxels become
free. Works in the anchor frame.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

from adr1.data.clip import FRAME_DT
from adr1.occupancy.classes import DYNAMIC, FREE, class_mask
from adr1.occupancy.components import connected_components
from adr1.occupancy.grid import GridSpec

MAX_SPEED = 20.0
"""m/s: components of consecutive frames farther apart than this times ``frame_dt`` are not the same agent."""


def _centroids(labels: np.ndarray, count: int, grid: GridSpec) -> np.ndarray:
    """float64[count, 2]: the x, y centroid (m) of each labelled component 1..count."""
    voxels = np.argwhere(labels > 0)
    which = labels[voxels[:, 0], voxels[:, 1], voxels[:, 2]] - 1
    size = np.bincount(which, minlength=count)
    centroid = np.stack([np.bincount(which, voxels[:, c] + 0.5, count) / np.maximum(size, 1) for c in (0, 1)], axis=1)
    return np.asarray(grid.range_min[:2]) + centroid * np.asarray(grid.voxel[:2])


def displacements(previous: np.ndarray, last: np.ndarray, grid: GridSpec, frame_dt: float = FRAME_DT) -> tuple[np.ndarray, np.ndarray]:
    """``(labels int[X, Y, Z], displacement float64[count, 2] in m per frame)`` of the dynamic components of ``last``.

    ``previous`` and ``last`` are two consecutive frames uint8[X, Y, Z] (anchor frame); the
    displacement of a component is its centroid minus that of its match in ``previous`` (module
    docstring), 0 when it has none.
    """
    dynamic = class_mask(DYNAMIC)
    labels, count = connected_components(dynamic[last])
    before, count_before = connected_components(dynamic[previous])
    move = np.zeros((count, 2))
    if count == 0 or count_before == 0:
        return labels, move
    now, then = _centroids(labels, count, grid), _centroids(before, count_before, grid)
    distance = np.linalg.norm(now[:, None] - then[None], axis=2)
    gate = MAX_SPEED * frame_dt
    rows, cols = linear_sum_assignment(np.where(distance <= gate, distance, 1e9))
    keep = distance[rows, cols] <= gate
    move[rows[keep]] = now[rows[keep]] - then[cols[keep]]
    return labels, move


def extrapolate_frames(previous: np.ndarray, last: np.ndarray, count: int, grid: GridSpec, frame_dt: float = FRAME_DT) -> np.ndarray:
    """uint8[count, X, Y, Z]: the ``count`` frames after ``last``, extrapolated from ``previous`` and ``last`` (module docstring)."""
    labels, move = displacements(previous, last, grid, frame_dt)
    static = np.where(labels > 0, np.uint8(FREE), last)
    out = np.broadcast_to(static, (count, *static.shape)).copy()
    voxels = np.argwhere(labels > 0)
    if voxels.size == 0:
        return out
    classes = last[voxels[:, 0], voxels[:, 1], voxels[:, 2]]
    per_voxel = move[labels[voxels[:, 0], voxels[:, 1], voxels[:, 2]] - 1] / np.asarray(grid.voxel[:2])
    for j in range(count):
        shift = np.rint((j + 1) * per_voxel).astype(np.int64)
        x, y = voxels[:, 0] + shift[:, 0], voxels[:, 1] + shift[:, 1]
        inside = (x >= 0) & (x < grid.shape[0]) & (y >= 0) & (y < grid.shape[1])
        out[j, x[inside], y[inside], voxels[inside, 2]] = classes[inside]
    return out


def extend_horizon(semantics: np.ndarray, frames: int, grid: GridSpec, frame_dt: float = FRAME_DT) -> np.ndarray:
    """uint8[G, frames, X, Y, Z]: the imagined frames ``semantics`` uint8[G, F, X, Y, Z] followed by ``frames - F`` extrapolated ones.

    ``frames <= F`` returns the first ``frames`` frames. With a single imagined frame nothing
    can be estimated, and it is held. Rollouts whose last two frames equal the previous
    rollout's (a non-reactive model answers every candidate with the same world) reuse its
    extrapolation.
    """
    g, f = semantics.shape[:2]
    if frames <= f:
        return semantics[:, :frames]
    if f == 0:
        raise ValueError("extend_horizon: there is no imagined frame to extrapolate from")
    out = np.empty((g, frames, *semantics.shape[2:]), dtype=semantics.dtype)
    out[:, :f] = semantics
    for r in range(g):
        tail = semantics[r, -2:]
        if r and np.array_equal(tail, semantics[r - 1, -2:]):
            out[r, f:] = out[r - 1, f:]
        elif f == 1:
            out[r, f:] = semantics[r, -1]
        else:
            out[r, f:] = extrapolate_frames(tail[0], tail[1], frames - f, grid, frame_dt)
    return out
