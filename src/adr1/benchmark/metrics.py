"""The Risk Foreseeing Benchmark's metrics as accumulators: ``update(...)`` per clip, ``result()`` at the end.

Volumes are the F future frames of one clip, ``[F, X, Y, Z]`` on the clip's grid, in one frame
convention (:mod:`adr1.occupancy.frames`): the anchor frame, or ego-centred (future frame k in
the ego frame at commanded pose k); frame k of the F is future frame k + 1 (clip frame H + k).
Trajectories are always anchor-frame poses. There is no visibility (camera) mask; an optional
``valid`` mask bool[F, X, Y, Z] (voxels whose truth is known: warp coverage) leaves out the
rest. All results are in percent (AUROC included); ``None`` means there was nothing to
measure. :class:`RFBMetrics` bundles everything RFB reports: the headline over failure clips,
per failure type, the safe clips apart, per-clip counts and log-bootstrap intervals.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from sklearn.metrics import roc_auc_score

from adr1.benchmark.config import RFBConfig
from adr1.benchmark.intervals import headline_intervals
from adr1.benchmark.regions import (
    CRITICAL_MARGIN_M,
    critical_columns_per_frame,
    dilated_box_voxels,
    footprint_columns_per_frame,
)
from adr1.data.clip import FAILURE_TYPES, AgentTable, Clip
from adr1.data.frames import FrameWindow
from adr1.occupancy.classes import DYNAMIC, FREE, GROUND, OBSTACLE, class_mask
from adr1.occupancy.ego import NAVSIM_EGO, EgoSpec
from adr1.occupancy.grid import GridSpec
from adr1.occupancy.iou import BinaryIoU, SemanticIoU, percent

OBSTACLE_TABLE = class_mask(OBSTACLE)
"""bool[18]: the f-IoU's "occupied": any class but free and ground."""
DYNAMIC_TABLE = class_mask(DYNAMIC)
GROUND_CLASSES: tuple[int, ...] = tuple(sorted(GROUND))
"""The classes the surface fidelity averages over: driveable_surface, other_flat, sidewalk, terrain."""
FAILURE_KINDS: tuple[str, ...] = tuple(t for t in FAILURE_TYPES if t != "none")


class FailureIoU:
    """f-IoU: obstacle-occupancy IoU inside V_crit, the commanded path's swept footprint + margin.

    ``update(prediction, truth, grid, trajectory, start, valid, frame)``: class-id volumes
    [F, X, Y, Z] in convention ``frame``, the commanded poses float[F, 3] (anchor frame), the
    pose at t (default the anchor pose) that V_crit is swept from
    (:func:`~adr1.benchmark.regions.critical_columns_per_frame`, all heights) and the optional
    valid mask.
    """

    def __init__(self, spec: EgoSpec = NAVSIM_EGO, margin: float = CRITICAL_MARGIN_M) -> None:
        self.spec = spec
        self.margin = margin
        self.iou = BinaryIoU()

    def update(
        self,
        prediction: np.ndarray,
        truth: np.ndarray,
        grid: GridSpec,
        trajectory: np.ndarray,
        start: np.ndarray | None = None,
        valid: np.ndarray | None = None,
        frame: str = "anchor",
    ) -> None:
        """Add one clip's F frames, counted only inside its V_crit (and where valid)."""
        grid.check_array(prediction, "f-IoU prediction", leading=1)
        grid.check_array(truth, "f-IoU truth", leading=1)
        region = critical_columns_per_frame(grid, trajectory, start, frame, self.spec, self.margin)[..., None]
        if valid is not None:
            region = region & valid
        self.iou.update(OBSTACLE_TABLE[prediction], OBSTACLE_TABLE[truth], region)

    def merge(self, other: FailureIoU) -> None:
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

    def update(
        self,
        prediction: np.ndarray,
        instances: np.ndarray,
        agents: AgentTable,
        frames: Sequence[int],
        grid: GridSpec,
        where: str = "clip",
        valid: np.ndarray | None = None,
    ) -> None:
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

    def merge(self, other: DynamicAgentFidelity) -> None:
        """Add another accumulator's instances."""
        self.scores.extend(other.scores)

    @property
    def count(self) -> int:
        """Number of instances measured."""
        return len(self.scores)

    def result(self) -> float | None:
        """Mean instance IoU, percent (``None`` with no instances)."""
        return 100.0 * float(np.mean(self.scores)) if self.scores else None


class SurfaceIoU:
    """Surface fidelity: semantic IoU of the ground classes in the columns under the commanded footprints.

    ``update(prediction, truth, grid, trajectory, valid, frame)``: class-id volumes [F, X, Y, Z]
    in convention ``frame``; frame k is counted in the columns under the ego footprint at
    commanded pose k (:func:`~adr1.benchmark.regions.footprint_columns_per_frame`), all
    heights. ``result()``: the mean of the per-class IoUs of :data:`GROUND_CLASSES` seen in
    prediction or truth, so terrain imagined as road lowers both terrain's and road's IoU.
    """

    def __init__(self, spec: EgoSpec = NAVSIM_EGO) -> None:
        self.spec = spec
        self.iou = SemanticIoU(GROUND_CLASSES)

    def update(
        self,
        prediction: np.ndarray,
        truth: np.ndarray,
        grid: GridSpec,
        trajectory: np.ndarray,
        valid: np.ndarray | None = None,
        frame: str = "anchor",
    ) -> None:
        """Add one clip's F frames, counted under the commanded footprints (and where valid)."""
        grid.check_array(prediction, "surface prediction", leading=1)
        region = np.broadcast_to(footprint_columns_per_frame(grid, trajectory, frame, self.spec)[..., None], prediction.shape)
        self.iou.update(prediction, truth, region if valid is None else region & valid)

    def merge(self, other: SurfaceIoU) -> None:
        """Add another accumulator's counts."""
        self.iou.merge(other.iou)

    def result(self) -> float | None:
        """Mean ground-class IoU in percent (``None`` if no ground class was ever under a footprint)."""
        return self.iou.result()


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

    def merge(self, other: ForecastIoU) -> None:
        """Add another accumulator's counts (same horizons)."""
        for label in self.horizons:
            self.semantic[label].merge(other.semantic[label])
            self.occupancy[label].merge(other.occupancy[label])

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
            "recall": percent(int(np.count_nonzero(flagged & labels)), n_fail),
            "false_alarm": percent(int(np.count_nonzero(flagged & ~labels)), n_safe),
            "auroc": auroc,
            "threshold": self.threshold,
            "failure_clips": n_fail,
            "safe_clips": n_safe,
        }


class _ScenePart:
    """G-IoU, f-IoU, DAF, surface, forecasting and the flag rate of one group of clips (one failure type, or several merged)."""

    def __init__(self, config: RFBConfig) -> None:
        self.g_iou = SemanticIoU()
        self.f_iou = FailureIoU(config.reward.ego, config.crit_margin_m)
        self.daf = DynamicAgentFidelity(config.daf_margin_m)
        self.surface = SurfaceIoU(config.reward.ego)
        self.forecast = ForecastIoU(config.horizon_frames)
        self.count = 0
        self.flagged = 0
        self.scored = 0

    def merge(self, other: _ScenePart) -> None:
        for name in ("g_iou", "f_iou", "daf", "surface", "forecast"):
            getattr(self, name).merge(getattr(other, name))
        self.count += other.count
        self.flagged += other.flagged
        self.scored += other.scored

    def summary(self) -> dict[str, Any]:
        return {
            "g_iou": self.g_iou.result(),
            "f_iou": self.f_iou.result(),
            "daf": self.daf.result(),
            "surface": self.surface.result(),
            "count": self.count,
            "daf_instances": self.daf.count,
            "risk_flagged": percent(self.flagged, self.scored),
        }

    def record(self) -> dict[str, Any]:
        """This part's counts, the sufficient statistics of its intervals (one clip's, in ``per_clip``)."""
        g, s = self.g_iou, self.surface.iou
        return {
            "g_iou": {"intersection": g.intersection[:FREE].tolist(), "union": g.union[:FREE].tolist()},
            "f_iou": {"intersection": self.f_iou.iou.intersection, "union": self.f_iou.iou.union},
            "daf": {"iou_sum": float(np.sum(self.daf.scores)), "instances": self.daf.count},
            "surface": {"intersection": s.intersection[list(GROUND_CLASSES)].tolist(), "union": s.union[list(GROUND_CLASSES)].tolist()},
        }


class RFBMetrics:
    """Everything RFB reports, accumulated clip by clip: failure clips (the headline), per failure type, safe clips apart.

    ``update(clip, prediction, trajectory, safety_penalty, log)``: the clip (its truth: future
    semantics, instances, agent table, valid mask, failure), the imagined world
    uint8[F, X, Y, Z] for the commanded ``trajectory`` float[F, 3] (anchor-frame poses) in
    ``config.frame``, the reward's safety penalty on that imagination (``None`` to skip risk
    detection) and the clip's source log (the bootstrap unit; default the clip id). In the ego
    frame the truth of future frame k is the clip's frame warped into the ego frame at
    ``trajectory[k]`` (:class:`~adr1.data.frames.FrameWindow`), with its coverage in ``valid``.

    ``result()``: the headline over failure clips only — ``g_iou``, ``g_iou_per_class``,
    ``f_iou``, ``daf``, ``daf_instances``, ``surface``, ``surface_per_class``, ``forecast`` —
    then ``safe`` (the same numbers on the safe clips), ``risk`` (over all clips),
    ``per_failure_type`` (``none``, ``offroad``, ``static``, ``dynamic``), ``intervals``
    (95 % log-bootstrap intervals of the headline, per failure type and safe),
    ``per_clip`` (each clip's counts: what intervals and paired comparisons are computed
    from), ``frame``, ``clips``, ``failure_clips``, ``safe_clips``, ``logs`` and
    ``clips_leaving_grid`` (commanded poses beyond the grid's x/y range, where V_crit and the
    truth are cut off).
    """

    def __init__(self, config: RFBConfig = RFBConfig()) -> None:
        self.config = config
        self.by_type = {t: _ScenePart(config) for t in FAILURE_TYPES}
        self.risk = RiskDetection(config.risk_threshold)
        self.leaving_grid = 0
        self.records: list[dict[str, Any]] = []
        self._ids: set[str] = set()

    def update(
        self, clip: Clip, prediction: np.ndarray, trajectory: np.ndarray, safety_penalty: float | None = None, log: str | None = None
    ) -> None:
        """Add one clip: truth from ``clip`` frames H..H+F-1, F = ``prediction.shape[0]``, in ``config.frame``."""
        h, f = clip.history, prediction.shape[0]
        where = f"clip {clip.id!r}"
        if clip.id in self._ids:
            raise ValueError(f"{where} is already counted: clip ids must be unique within a benchmark")
        if f > clip.future:
            raise ValueError(f"{where}: {f} predicted frames but the clip holds {clip.future} future frames")
        trajectory = np.asarray(trajectory, dtype=np.float64)
        if trajectory.shape != (f, 3):
            raise ValueError(f"{where}: the commanded trajectory must be float[{f}, 3], got shape {trajectory.shape}")
        frame = self.config.frame
        truth = FrameWindow.of_clip(clip, h, h + f, poses=trajectory).in_frame(frame, self.config.reward.ego)
        valid, grid = truth.valid, clip.grid
        part = _ScenePart(self.config)
        part.g_iou.update(prediction, truth.semantics, valid)
        part.f_iou.update(prediction, truth.semantics, grid, trajectory, clip.ego_poses[h - 1], valid, frame)
        part.daf.update(prediction, truth.instances, truth.agents, range(h, h + f), grid, where, valid)
        part.surface.update(prediction, truth.semantics, grid, trajectory, valid, frame)
        part.forecast.update(prediction, truth.semantics, valid)
        part.count = 1
        record = {
            "id": clip.id,
            "log": clip.id if log is None else str(log),
            "failure_type": clip.failure_type,
            **part.record(),
            "safety_penalty": None if safety_penalty is None else float(safety_penalty),
        }
        self.leaving_grid += int(not grid.contains_xy(trajectory[:, :2]).all())
        if safety_penalty is not None:
            self.risk.update(safety_penalty, clip.failure is not None)
            part.scored = 1
            part.flagged = int(float(safety_penalty) > self.config.risk_threshold)
        self.by_type[clip.failure_type].merge(part)
        self.records.append(record)
        self._ids.add(clip.id)

    def result(self) -> dict[str, Any]:
        """The benchmark numbers in percent (see the class docstring)."""
        failures = _ScenePart(self.config)
        for kind in FAILURE_KINDS:
            failures.merge(self.by_type[kind])
        safe = self.by_type["none"]
        headline = failures.summary()
        return {
            "frame": self.config.frame,
            "headline": "failure clips",
            "g_iou": headline["g_iou"],
            "g_iou_per_class": failures.g_iou.per_class(),
            "f_iou": headline["f_iou"],
            "daf": headline["daf"],
            "daf_instances": headline["daf_instances"],
            "surface": headline["surface"],
            "surface_per_class": failures.surface.iou.per_class(),
            "forecast": failures.forecast.result(),
            "safe": {**safe.summary(), "g_iou_per_class": safe.g_iou.per_class(), "forecast": safe.forecast.result()},
            "risk": self.risk.result(),
            "per_failure_type": {t: part.summary() for t, part in self.by_type.items()},
            "intervals": headline_intervals(self.records, self.config.risk_threshold),
            "clips": len(self.records),
            "failure_clips": failures.count,
            "safe_clips": safe.count,
            "logs": len({r["log"] for r in self.records}),
            "clips_leaving_grid": self.leaving_grid,
            "per_clip": self.records,
        }
