"""Volumetric collision: obstacle components touching the ego box and their VC-IoU.

A component ``j`` is a 26-connected set of obstacle voxels of one frame (over the whole
grid). Its VC-IoU with the ego E (the commanded box, or the voxels of an imagined ego) is ``|C_j ∩ E| / |C_j ∪ E|`` and it costs
``c_base * 1(VC-IoU > 0) + c_iou * VC-IoU``. Only components that touch E cost anything,
but each must be measured whole, however far it reaches: :func:`touching_components`
labels a crop around the ego and grows the crop, side by side, until no touching
component reaches a side that is not the grid's own edge, so the sizes are exact.
"""

from __future__ import annotations

import numpy as np

from adr1.occupancy.components import connected_components
from adr1.reward.membership import in_classes

CROP_MARGIN_M = 2.0
"""Default margin (m) of the first labelling crop around the footprint columns; any margin gives the same result."""


def collision_penalty(intersections: np.ndarray, sizes: np.ndarray, ego_size: int, c_base: float, c_iou: float) -> float:
    """``sum_j c_base * 1(IoU_j > 0) + c_iou * IoU_j`` for components with ``|C_j ∩ E|`` and ``|C_j|`` (voxels).

    The IoUs are summed in sorted order, so the result does not depend on how the
    components were numbered.
    """
    inter = np.asarray(intersections, dtype=np.int64)
    iou = np.sort(inter / (np.asarray(sizes, dtype=np.int64) + ego_size - inter))
    touching = iou > 0
    return float(c_base * int(touching.sum()) + c_iou * iou[touching].sum())


def touching_components(
    obstacles: frozenset[int], semantics: np.ndarray, ix: np.ndarray, iy: np.ndarray, iz: np.ndarray, margin: tuple[int, int]
) -> tuple[np.ndarray, np.ndarray]:
    """``(|C_j ∩ E|, |C_j|)`` int64[n] of the obstacle components touching the ego E of one frame.

    ``obstacles`` are the obstacle class ids, ``semantics`` is the frame int[X, Y, Z]; E is the
    voxels ``(ix[n], iy[n], iz[n])`` (inside the grid, not empty, each once): the commanded box
    (:func:`box_voxels`) or the voxels a world model imagined the ego in.
    ``margin`` is the first crop's margin in columns along x and y.
    """
    X, Y = semantics.shape[:2]
    lo = [max(int(ix.min()) - margin[0], 0), max(int(iy.min()) - margin[1], 0)]
    hi = [min(int(ix.max()) + 1 + margin[0], X), min(int(iy.max()) + 1 + margin[1], Y)]
    while True:
        labels, count = connected_components(in_classes(semantics[lo[0] : hi[0], lo[1] : hi[1]], obstacles))
        inter = np.bincount(labels[ix - lo[0], iy - lo[1], iz], minlength=count + 1)
        inter[0] = 0
        touched = inter > 0
        faces = ((0, 0, labels[0]), (0, 1, labels[-1]), (1, 0, labels[:, 0]), (1, 1, labels[:, -1]))
        grow = [
            (axis, side) for axis, side, face in faces if (lo[axis] > 0 if side == 0 else hi[axis] < (X, Y)[axis]) and touched[face].any()
        ]
        if not grow:
            ids = np.nonzero(touched)[0]
            return inter[ids], np.bincount(labels.ravel(), minlength=count + 1)[ids]
        extent = [hi[0] - lo[0], hi[1] - lo[1]]
        for axis, side in grow:
            if side == 0:
                lo[axis] = max(lo[axis] - extent[axis], 0)
            else:
                hi[axis] = min(hi[axis] + extent[axis], (X, Y)[axis])


def box_voxels(ix: np.ndarray, iy: np.ndarray, k0: int, k1: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The voxels ``(ix, iy, iz)`` int[N * (k1 - k0)] of the columns ``(ix, iy)`` int[N] times z levels ``k0 <= k < k1``."""
    levels = np.arange(k0, k1)
    return np.repeat(ix, levels.size), np.repeat(iy, levels.size), np.tile(levels, ix.size)
