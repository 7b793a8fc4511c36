"""Class-set membership of label volumes by range comparisons.

``class_mask(ids)[volume]`` (a table lookup) costs about 6 ns per voxel on uint8 volumes;
two or three comparisons against the contiguous runs of the set cost about a tenth of
that, which matters for the reward's hot path. Ids outside 0..17 are simply not members.
"""

from __future__ import annotations

import numpy as np


def class_runs(ids: frozenset[int]) -> list[tuple[int, int]]:
    """The set as sorted inclusive runs ``(first, last)`` of consecutive ids."""
    runs: list[tuple[int, int]] = []
    for i in sorted(ids):
        if runs and i == runs[-1][1] + 1:
            runs[-1] = (runs[-1][0], i)
        else:
            runs.append((i, i))
    return runs


def in_classes(values: np.ndarray, ids: frozenset[int]) -> np.ndarray:
    """bool array of ``values``' shape: the id is in ``ids`` (equal to ``class_mask(ids)[values]`` for ids 0..17)."""
    out = np.zeros(values.shape, dtype=bool)
    for first, last in class_runs(ids):
        if first == last:
            out |= values == first
        elif first == 0:
            out |= values <= last
        else:
            out |= (values >= first) & (values <= last)
    return out
