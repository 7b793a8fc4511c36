"""IoU accumulators: intersections and unions are summed over every update, then divided once.

That is the 4D-forecasting convention (OccWorld, I²-World) and RFB's: a benchmark IoU is
``Σ |pred ∩ truth| / Σ |pred ∪ truth|`` over all clips and frames, not a mean of per-clip
IoUs, so a clip with many voxels of a class weighs more than one with few. Results are in
percent; a result with nothing to measure (a union of zero) is ``None``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from adr1.occupancy.classes import CLASS_NAMES, FREE, NUM_CLASSES, check_class_ids

SEMANTIC_CLASSES: tuple[int, ...] = tuple(range(FREE))
"""The classes a semantic mIoU averages over: 0..16 (everything but free)."""


def percent(numerator: float, denominator: float) -> float | None:
    """``100 * numerator / denominator``, or ``None`` when the denominator is 0."""
    return None if denominator == 0 else 100.0 * float(numerator) / float(denominator)


class SemanticIoU:
    """Per-class IoU of class-id volumes, and their mean over the classes ever seen.

    ``update(prediction, truth, valid=None)`` takes integer arrays of one shape (class ids
    0..17) and optionally the bool mask of voxels to count;
    ``result()`` is the mean in percent of the per-class IoUs of ``classes`` (default 0..16),
    leaving out a class that neither prediction nor truth ever held (``None`` if none did).
    """

    def __init__(self, classes: Sequence[int] = SEMANTIC_CLASSES) -> None:
        self.classes = tuple(int(c) for c in classes)
        self.intersection = np.zeros(NUM_CLASSES, dtype=np.int64)
        self.predicted = np.zeros(NUM_CLASSES, dtype=np.int64)
        self.true = np.zeros(NUM_CLASSES, dtype=np.int64)

    def update(self, prediction: np.ndarray, truth: np.ndarray, valid: np.ndarray | None = None) -> None:
        """Add the voxel counts of one prediction / truth pair (any equal shapes), only where ``valid`` if given."""
        if prediction.shape != truth.shape:
            raise ValueError(f"SemanticIoU: prediction {prediction.shape} and truth {truth.shape} differ in shape")
        if valid is not None and not valid.all():
            prediction, truth = prediction[valid], truth[valid]
        check_class_ids(prediction, "SemanticIoU prediction")
        check_class_ids(truth, "SemanticIoU truth")
        pairs = truth.astype(np.intp).ravel() * NUM_CLASSES + prediction.astype(np.intp).ravel()
        joint = np.bincount(pairs, minlength=NUM_CLASSES * NUM_CLASSES).reshape(NUM_CLASSES, NUM_CLASSES)
        self.intersection += np.diagonal(joint)
        self.predicted += joint.sum(axis=0)
        self.true += joint.sum(axis=1)

    def merge(self, other: SemanticIoU) -> None:
        """Add another accumulator's counts (for example another worker's, or another group of clips)."""
        self.intersection += other.intersection
        self.predicted += other.predicted
        self.true += other.true

    @property
    def union(self) -> np.ndarray:
        """int64[18]: summed union per class id."""
        return self.predicted + self.true - self.intersection

    def per_class(self) -> dict[str, float | None]:
        """IoU in percent of each of ``classes`` by class name (``None`` if never seen)."""
        union = self.union
        return {CLASS_NAMES[c]: percent(self.intersection[c], union[c]) for c in self.classes}

    def result(self) -> float | None:
        """Mean IoU in percent over the classes seen (in prediction or truth); ``None`` if none was."""
        values = [v for v in self.per_class().values() if v is not None]
        return float(np.mean(values)) if values else None


class BinaryIoU:
    """IoU of boolean masks, optionally only inside a region.

    ``update(prediction, truth, region=None)`` takes bool arrays of one shape (``region``
    broadcastable to it); ``result()`` in percent, ``None`` while the union is empty.
    """

    def __init__(self) -> None:
        self.intersection = 0
        self.union = 0

    def update(self, prediction: np.ndarray, truth: np.ndarray, region: np.ndarray | None = None) -> None:
        """Add the counts of one pair of masks (inside ``region`` when given)."""
        if prediction.shape != truth.shape:
            raise ValueError(f"BinaryIoU: prediction {prediction.shape} and truth {truth.shape} differ in shape")
        both, either = prediction & truth, prediction | truth
        if region is not None:
            both, either = both & region, either & region
        self.intersection += int(np.count_nonzero(both))
        self.union += int(np.count_nonzero(either))

    def merge(self, other: BinaryIoU) -> None:
        """Add another accumulator's counts."""
        self.intersection += other.intersection
        self.union += other.union

    def result(self) -> float | None:
        """Summed intersection over summed union, in percent."""
        return percent(self.intersection, self.union)
