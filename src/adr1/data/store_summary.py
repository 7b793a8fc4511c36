"""Summary figures of a dataset store, recomputed from its manifest.

A writer stores per-item figures in the item's manifest line and derives the summary in
``dataset.json`` from all the lines, never from what one run added, so a run interrupted and
resumed writes the same ``dataset.json`` as one that was not.
"""

from __future__ import annotations

import numpy as np

from adr1.data.clip import Clip
from adr1.data.store import DatasetStore
from adr1.occupancy.classes import CLASS_NAMES, NUM_CLASSES

CLASS_COUNTS_KEY = "current_frame_class_counts"
"""Manifest key: voxels per class id (0 .. 17) in the item's current frame (the last history frame)."""


def current_frame_counts(clip: Clip) -> list[int]:
    """Voxels per class id in ``clip``'s current frame, for the manifest key :data:`CLASS_COUNTS_KEY`."""
    return np.bincount(clip.semantics[clip.history - 1].ravel(), minlength=NUM_CLASSES).tolist()


def stored_class_counts(store: DatasetStore) -> np.ndarray:
    """int64[NUM_CLASSES]: current-frame voxels per class over every stored item.

    An item whose manifest line lacks :data:`CLASS_COUNTS_KEY` (a store written before it
    was kept) is loaded and counted.
    """
    total = np.zeros(NUM_CLASSES, dtype=np.int64)
    for entry in store.entries():
        counts = entry.get(CLASS_COUNTS_KEY)
        if counts is None:
            counts = current_frame_counts(store.load_clip(entry["id"]))
        elif not (isinstance(counts, list) and len(counts) == NUM_CLASSES and all(isinstance(c, int) and c >= 0 for c in counts)):
            raise ValueError(
                f"{store.root / 'manifest.jsonl'}: item {entry['id']!r} key {CLASS_COUNTS_KEY!r} must be {NUM_CLASSES} counts >= 0"
            )
        total += np.asarray(counts, dtype=np.int64)
    return total


def class_fractions(counts: np.ndarray) -> dict[str, float]:
    """Share of each class (by name) in ``counts``; empty when there are no voxels."""
    total = counts.sum()
    return {CLASS_NAMES[c]: float(counts[c] / total) for c in range(NUM_CLASSES)} if total else {}
