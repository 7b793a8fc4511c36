"""The Risk Foreseeing Benchmark's metrics as accumulators: ``update(...)`` per clip, ``result()`` at the end.

Volumes are the F future frames of one clip, ``[F, X, Y, Z]`` on the clip's grid, in its
anchor frame; frame k of the F is future frame k + 1 (clip frame H + k). There is no
visibility (camera) mask; an optional ``valid`` mask bool[F, X, Y, Z] (the clip's: voxels a
warped frame covers, all of them for procedural data) leaves out voxels whose truth is
unknown. All results are in percent (AUROC included); ``None`` means there was nothing to
measure. :class:`RFBMetrics` bundles everything RFB reports, overall and per
failure type.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from sklearn.metrics import roc_auc_score

from adr1.benchmark.config import RFBConfig
from adr1.benchmark.iou import BinaryIoU, SemanticIoU, percent
from adr1.benchmark.regions import CRITICAL_MARGIN_M, critical_columns, dilated_box_voxels
from adr1.data.clip import FAILURE_TYPES, AgentTable, Clip
from adr1.occupancy.classes import DYNAMIC, FREE, OBSTACLE, class_mask
from adr1.occupancy.ego import NAVSIM_EGO, EgoSpec
from adr1.occupancy.grid import GridSpec

OBSTACLE_TABLE = class_mask(OBSTACLE)
"""bool[18]: the f-IoU's "occupied": any class but free and ground."""
DYNAMIC_TABLE = class_mask(DYNAMIC)


class FailureIoU:
    """f-IoU: obstacle-occupancy IoU inside V_crit, the commanded path's swept footprint + margin.

    ``update(prediction, truth, grid, trajectory, start, valid)``: class-id volumes
    [F, X, Y, Z], the commanded poses float[F, 3], the pose at t (default the anchor pose)
    that V_crit is swept from (:func:`~adr1.benchmark.regions.critical_columns`, all
    heights) and the optional valid mask.
    """

    def __init__(self, spec: EgoSpec = NAVSIM_EGO, margin: float = CRITICAL_MARGIN_M) -> None:
        self.spec = spec
        self.margin = margin
        self.iou = BinaryIoU()

    def update(self, prediction: np.ndarray, truth: np.ndarray, grid: GridSpec, trajectory: np.ndarray,
               start: np.ndarray | None = None, valid: np.ndarray | None = None) -> None:
        """Add one clip's F frames, counted only inside its V_crit (and where valid)."""
        grid.check_array(prediction, "f-IoU prediction", leading=1)
        grid.check_array(truth, "f-IoU truth", leading=1)
        columns = critical_columns(grid, trajectory, start, self.spec, self.margin)
        region = None if valid is None else valid[:, columns]
        self.iou.update(OBSTACLE_TABLE[prediction[:, columns]], OBSTACLE_TABLE[truth[:, columns]], region)

    def merge(self, other: "FailureIoU") -> None:
        """Add another accumulator's counts."""
        self.iou.merge(other.iou)

    def result(self) -> float | None:
        """Summed intersection over summed union inside V_crit, percent."""
        return self.iou.result()


class DynamicAgentFidelity:
    """DAF: mean over ground-truth dynamic instances of their instance IoU over the future frames.

    For instance i at future frame k, ``M`` is its true voxels (``instances == i``) and ``M̂``
    the predicted dynamic-class voxels inside its box from the agent table (frame k) grown
    by ``margin`` on every side, leaving out voxels the truth gives to another instance (so
    a perfect prediction of two agents closer than the margin still scores 100).
    ``IoU_i = Σ_k |M̂ ∩ M| / Σ_k |M̂ ∪ M|``; an instance counts if it has voxels in some future
    frame, and one the prediction drops scores 0. ``scores`` keeps every instance's IoU (0..1).
    """

    def __init__(self, margin: float = CRITICAL_MARGIN_M) -> None:
        self.margin = margin
        self.scores: list[float] = []

    def update(self, prediction: np.ndarray, instances: np.ndarray, agents: AgentTable, frames: Sequence[int],
               grid: GridSpec, where: str = "clip", valid: np.ndarray | None = None) -> None:
        """Add the instances of one clip.

        ``prediction`` class ids and ``instances`` true instance ids, both [F, X, Y, Z];
        ``frames`` the agent-table frame index of each of the F frames (clip frames H..H+F-1);
        voxels outside ``valid`` count as neither predicted nor true.
        """
        grid.check_array(prediction, f"{where}: DAF prediction", leading=1)
        grid.check_array(instances, f"{where}: DAF instances", leading=1)
        if len(frames) != prediction.shape[0]:
            raise ValueError(f"{where}: DAF got {len(frames)} agent-table frames for {prediction.shape[0]} predicted frames")
        if valid is not None and not valid.all():
            prediction, instances = np.where(valid, prediction, np.uint8(FREE)), np.where(valid, instances, 0)
        present = [np.unique(instances[k][instances[k] > 0]) for k in range(len(frames))]
        ids, counts = np.unique(np.concatenate([instances[k][instances[k] > 0] for k in range(len(frames))]), return_counts=True)
        if ids.size == 0:
            return
        inter = dict.fromkeys(ids.tolist(), 0)
        union = dict(zip(ids.tolist(), counts.tolist()))  # |M| summed; |M̂| - |M̂ ∩ M| is added below
        for k, frame in enumerate(frames):
            rows = agents.at_frame(int(frame))
            row_of = {int(i): n for n, i in enumerate(rows.id)}
            here = set(present[k].tolist())
            dynamic = DYNAMIC_TABLE[prediction[k]]
            for ident in ids.tolist():
                n = row_of.get(ident)
                if n is None:
                    if ident in here:
                        raise ValueError(f"{where}: instance {ident} has voxels at frame {frame} but no row in the agent table")
                    continue
                ix, iy, iz = dilated_box_voxels(grid, rows.center[n], rows.size[n], float(rows.yaw[n]), self.margin)
                true_id = instances[k, ix, iy, iz]
                mine = true_id == ident
                predicted = dynamic[ix, iy, iz] & ((true_id == 0) | mine)
                hit = int(np.count_nonzero(predicted & mine))
                inter[ident] += hit
                union[ident] += int(np.count_nonzero(predicted)) - hit
        self.scores.extend(inter[i] / union[i] for i in ids.tolist())

    def merge(self, other: "DynamicAgentFidelity") -> None:
        """Add another accumulator's instances."""
        self.scores.extend(other.scores)

    @property
    def count(self) -> int:
        """Number of instances measured."""
        return len(self.scores)

    def result(self) -> float | None:
        """Mean instance IoU, percent (``None`` with no instances)."""
        return 100.0 * float(np.mean(self.scores)) if self.scores else None


class ForecastIoU:
    """4D-forecasting numbers at fixed horizons: semantic mIoU (0..16) and binary occupancy IoU (not free).

    ``horizons`` maps a label (``"1s"``) to a 1-based future frame index (2); each is measured on
    that frame alone, summed over clips. A clip shorter than a horizon leaves that horizon out.
    """

    def __init__(self, horizons: dict[str, int]) -> None:
        self.horizons = dict(horizons)
        self.semantic = {label: SemanticIoU() for label in self.horizons}
        self.occupancy = {label: BinaryIoU() for label in self.horizons}

    def update(self, prediction: np.ndarray, truth: np.ndarray, valid: np.ndarray | None = None) -> None:
        """Add one clip's class-id volumes [F, X, Y, Z] (only where ``valid``, if given)."""
        if prediction.shape != truth.shape:
            raise ValueError(f"forecast IoU: prediction {prediction.shape} and truth {truth.shape} differ in shape")
        for label, frame in self.horizons.items():
            if frame <= prediction.shape[0]:
                p, t = prediction[frame - 1], truth[frame - 1]
                v = None if valid is None else valid[frame - 1]
                self.semantic[label].update(p, t, v)
                self.occupancy[label].update(p != FREE, t != FREE, v)

    def result(self) -> dict[str, dict[str, float | None]]:
        """``{"miou": {label: %}, "iou": {label: %}}``."""
        return {"miou": {k: m.result() for k, m in self.semantic.items()}, "iou": {k: m.result() for k, m in self.occupancy.items()}}


class RiskDetection:
    """Does the reward on the imagined future flag the clips that fail, and only those?

    ``update(penalty, failure)``: a clip's safety penalty (>= 0) and whether it is a failure
    clip. Recall: share of failure clips with penalty > ``threshold``; false alarm: share of
    safe clips above it; AUROC of the penalty as a failure score. Percent; ``None`` where a
    kind of clip (or, for AUROC, either kind) is absent.
    """

    def __init__(self, threshold: float) -> None:
        self.threshold = float(threshold)
        self.penalties: list[float] = []
        self.failures: list[bool] = []

    def update(self, penalty: float, failure: bool) -> None:
        """Add one clip."""
        penalty = float(penalty)
        if not np.isfinite(penalty) or penalty < 0:
            raise ValueError(f"risk detection: a safety penalty must be finite and >= 0, got {penalty}")
        self.penalties.append(penalty)
        self.failures.append(bool(failure))

    def result(self) -> dict[str, Any]:
        """``recall``, ``false_alarm``, ``auroc`` (percent or ``None``), ``threshold``, clip counts."""
        scores, labels = np.asarray(self.penalties), np.asarray(self.failures, dtype=bool)
        flagged = scores > self.threshold
        n_fail, n_safe = int(labels.sum()), int((~labels).sum())
        auroc = 100.0 * float(roc_auc_score(labels, scores)) if n_fail and n_safe else None
        return {
            "recall": percent(np.count_nonzero(flagged & labels), n_fail),
            "false_alarm": percent(np.count_nonzero(flagged & ~labels), n_safe),
            "auroc": auroc, "threshold": self.threshold, "failure_clips": n_fail, "safe_clips": n_safe,
        }


class _ScenePart:
    """G-IoU, f-IoU, DAF and the flag rate of one group of clips (one failure type, or all of them merged)."""

    def __init__(self, config: RFBConfig) -> None:
        self.g_iou = SemanticIoU()
        self.f_iou = FailureIoU(config.reward.ego, config.crit_margin_m)
        self.daf = DynamicAgentFidelity(config.daf_margin_m)
        self.count = 0
        self.flagged = 0
        self.scored = 0

    def merge(self, other: "_ScenePart") -> None:
        self.g_iou.merge(other.g_iou)
        self.f_iou.merge(other.f_iou)
        self.daf.merge(other.daf)
        self.count += other.count
        self.flagged += other.flagged
        self.scored += other.scored

    def summary(self) -> dict[str, Any]:
        return {"g_iou": self.g_iou.result(), "f_iou": self.f_iou.result(), "daf": self.daf.result(), "count": self.count,
                "daf_instances": self.daf.count, "risk_flagged": percent(self.flagged, self.scored)}


class RFBMetrics:
    """Everything RFB reports, accumulated clip by clip, per failure type and overall.

    ``update(clip, prediction, trajectory, safety_penalty)``: the clip (its truth: future
    semantics, instances, agent table, valid mask, failure), the imagined world uint8[F, X, Y, Z] for
    the commanded ``trajectory`` float[F, 3], and the reward's safety penalty on that
    imagination (``None`` to skip risk detection). ``result()``: ``g_iou``,
    ``g_iou_per_class``, ``f_iou``, ``daf``, ``daf_instances``, ``forecast``, ``risk``,
    ``per_failure_type`` (``none``, ``offroad``, ``static``, ``dynamic``), ``clips`` and
    ``clips_leaving_grid`` (commanded poses beyond the grid's x/y range, where V_crit and
    the truth are cut off); the overall numbers are the failure types' sums merged.
    """

    def __init__(self, config: RFBConfig = RFBConfig()) -> None:
        self.config = config
        self.by_type = {t: _ScenePart(config) for t in FAILURE_TYPES}
        self.forecast = ForecastIoU(config.horizon_frames)
        self.risk = RiskDetection(config.risk_threshold)
        self.leaving_grid = 0

    def update(self, clip: Clip, prediction: np.ndarray, trajectory: np.ndarray, safety_penalty: float | None = None) -> None:
        """Add one clip: truth from ``clip`` frames H..H+F-1, F = ``prediction.shape[0]``."""
        h, f = clip.history, prediction.shape[0]
        where = f"clip {clip.id!r}"
        if f > clip.future:
            raise ValueError(f"{where}: {f} predicted frames but the clip holds {clip.future} future frames")
        truth, valid = clip.semantics[h:h + f], clip.valid[h:h + f]
        part = self.by_type[clip.failure_type]
        part.g_iou.update(prediction, truth, valid)
        part.f_iou.update(prediction, truth, clip.grid, trajectory, clip.ego_poses[h - 1], valid)
        part.daf.update(prediction, clip.instances[h:h + f], clip.agents, range(h, h + f), clip.grid, where, valid)
        part.count += 1
        self.leaving_grid += int(not clip.grid.contains_xy(np.asarray(trajectory)[:, :2]).all())
        self.forecast.update(prediction, truth, valid)
        if safety_penalty is not None:
            self.risk.update(safety_penalty, clip.failure is not None)
            part.scored += 1
            part.flagged += int(float(safety_penalty) > self.config.risk_threshold)

    def result(self) -> dict[str, Any]:
        """The benchmark numbers in percent (see the class docstring)."""
        overall = _ScenePart(self.config)
        for part in self.by_type.values():
            overall.merge(part)
        summary = overall.summary()
        return {
            "g_iou": summary["g_iou"], "g_iou_per_class": overall.g_iou.per_class(),
            "f_iou": summary["f_iou"], "daf": summary["daf"], "daf_instances": summary["daf_instances"],
            "forecast": self.forecast.result(), "risk": self.risk.result(),
            "per_failure_type": {t: part.summary() for t, part in self.by_type.items()},
            "clips": summary["count"], "clips_leaving_grid": self.leaving_grid,
        }
