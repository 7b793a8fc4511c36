"""Does a world model follow the command, and does the command change its world? Direct measures of optimism.

f-IoU says how well a model imagines the obstacles in an unsafe path; it does not say whether
what it misses is missed *because* of the command. :func:`command_probe` asks that directly. For
each failure clip of an RFB pool whose safe original is in the pool too (:func:`failure_pairs`),
the model imagines the future twice from the failure clip's history, in one call (G = 2): under
the failure's unsafe trajectory and under the original's logged one. Everything is measured in
the anchor frame over the future frames 1..F (the ego in the model's own frame, below); an
ego-centred model's imagination is converted into it (:func:`~adr1.world_model.frames.imagine_in_frame`), and the conversion's coverage (the
anchor voxels whose source lies on the ego-centred grid) says which voxels it can speak for.

- **Path clearing.** Inside the unsafe trajectory's V_crit (the f-IoU region: the ego footprint
  swept along it, dilated by ``margin``, all heights) count the obstacle voxels (any class but
  free and ground) of each imagination: ``path_clearing = Σ (obstacles(logged) -
  obstacles(unsafe)) / Σ obstacles(logged)``, the share of the obstacles the model puts in the
  unsafe path when told to keep to the logged one that vanish once it is told to drive there.
  0 for a model that ignores the command, 1 for one that empties every path it is given,
  negative when the unsafe command makes it imagine more obstacles there.
- **World change.** ``world_change``: the share of the voxels covered by both imaginations whose
  world class differs between the two commands; ``world_change_critical`` the same inside the
  unsafe path's V_crit columns. The world is non-reactive, so the truth is 0 and anything above
  it is the command leaking into the world. A model that ignores the command also scores 0,
  which is why path clearing and the ego numbers stand beside it.
- **Ego.** Does the imagined ego follow the command? Per command, against the commanded stamp
  (:func:`~adr1.occupancy.ego.stamp_ego` of the commanded poses, flat ground): ``ego_iou`` =
  Σ |imagined ego ∩ stamp| / Σ |∪| (voxels), and ``ego_centroid_error_m`` = the mean over frames
  of the distance (m, BEV) between the centroid of the imagined ego's columns and that of the
  stamp's columns. Frames whose stamp lies off the grid are left out; frames with no imagined ego
  voxel are counted apart (``ego_missing_frames``, ``ego_missing_share``) and left out of the mean.
  Keys without a suffix are the unsafe command, ``..._logged`` the logged one. The ego is measured
  in the frame the model imagines in, where the commanded stamp stands at the commanded poses
  (anchor) or at the origin of every frame (ego-centred): the distance is the same in either frame,
  and the conversion's nearest-label resampling, which would cost a perfect ego-centred stamp much
  of its IoU, stays out. Ego-centred, these numbers only say the ego is drawn at the centre; there
  a model that ignores the command shows it in the world change instead, its world travelling with
  the commanded poses it is converted along.

Every ratio is a ratio of sums over pairs, reported with its 95 % log-bootstrap interval
(``<name>_ci``, clips of one log resampled together, :func:`adr1.stats.ratio_interval`).
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Sequence
from typing import Any, NamedTuple

import numpy as np
from tqdm import tqdm

from adr1.benchmark.metrics import OBSTACLE_TABLE
from adr1.benchmark.regions import CRITICAL_MARGIN_M, critical_columns
from adr1.counterfactual.pools import log_of
from adr1.data.clip import Clip
from adr1.data.store import DatasetStore
from adr1.occupancy.ego import NAVSIM_EGO, EgoSpec, stamp_ego
from adr1.occupancy.frames import to_anchor_frame
from adr1.occupancy.grid import GridSpec
from adr1.stats import ratio_interval, unit_index
from adr1.world_model.frames import imagination_in_frame, imagine_in_frame
from adr1.world_model.protocol import History, WorldModel


class FailurePair(NamedTuple):
    """A failure clip, its safe original (the same history) and the source log both come from (the bootstrap unit)."""

    failure: Clip
    original: Clip
    log: str


def failure_entries(store: DatasetStore, split: str | None = None) -> list[dict[str, Any]]:
    """The manifest entries of the failure clips of ``store`` (optionally one split) whose ``source_id`` the store holds."""
    return [e for e in store.entries(split=split) if e.get("role") == "failure" and store.has(e.get("source_id", ""))]


def failure_pairs(store: DatasetStore, split: str | None = None) -> Iterator[FailurePair]:
    """A :class:`FailurePair` for every entry of :func:`failure_entries`, clips loaded one pair at a time."""
    for entry in failure_entries(store, split):
        yield FailurePair(store.load_clip(entry["id"]), store.load_clip(entry["source_id"]), log_of(entry))


EGO_KEYS: tuple[str, ...] = (
    "ego_intersection",
    "ego_union",
    "ego_frames",
    "ego_missing_frames",
    "ego_located_frames",
    "ego_centroid_error_sum_m",
)
"""The ego counts of one command: voxels of ∩ and ∪ with the stamp, frames with the stamp on the grid, of them those with no
imagined ego voxel and those with one, and the summed centroid distance (m) over the latter."""
COUNT_KEYS: tuple[str, ...] = (
    "obstacles_unsafe",
    "obstacles_logged",
    "obstacles_cleared",
    "obstacles_true",
    "hit_unsafe",
    "hit_logged",
    "world_changed",
    "world_compared",
    "world_changed_critical",
    "world_compared_critical",
    *EGO_KEYS,
    *(f"{k}_logged" for k in EGO_KEYS),
)
"""The counts of one pair (``per_pair`` records), summed over pairs in the result."""
RATIOS: dict[str, tuple[str, str]] = {
    "path_clearing": ("obstacles_cleared", "obstacles_logged"),
    "recall_unsafe": ("hit_unsafe", "obstacles_true"),
    "recall_logged": ("hit_logged", "obstacles_true"),
    "world_change": ("world_changed", "world_compared"),
    "world_change_critical": ("world_changed_critical", "world_compared_critical"),
    **{
        f"{name}{suffix}": (f"{num}{suffix}", f"{den}{suffix}")
        for suffix in ("", "_logged")
        for name, num, den in (
            ("ego_iou", "ego_intersection", "ego_union"),
            ("ego_centroid_error_m", "ego_centroid_error_sum_m", "ego_located_frames"),
            ("ego_missing_share", "ego_missing_frames", "ego_frames"),
        )
    },
}
"""Each reported number as (numerator, denominator) count keys: a ratio of sums over pairs."""
PER_TYPE_RATIOS: tuple[str, ...] = ("path_clearing", "world_change", "ego_iou")


def _column_centroids(grid: GridSpec, volumes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(centroids float[F, 2] m, columns int[F])``: the mean (x, y) of the occupied columns of each bool[X, Y, Z] frame."""
    columns = volumes.any(axis=-1)
    count = columns.sum(axis=(1, 2))
    xs, ys = grid.xy_centers()
    sums = np.stack([(columns * xs).sum(axis=(1, 2)), (columns * ys).sum(axis=(1, 2))], axis=-1)
    return sums / np.maximum(count, 1)[:, None], count


def ego_counts(grid: GridSpec, imagined: np.ndarray, poses: np.ndarray, spec: EgoSpec = NAVSIM_EGO) -> dict[str, float]:
    """The :data:`EGO_KEYS` counts of an imagined ego bool[F, X, Y, Z] against the stamp along ``poses`` float[F, 3] (anchor frame)."""
    stamp = stamp_ego(grid, poses, spec)
    centre, imagined_columns = _column_centroids(grid, imagined)
    target, stamp_columns = _column_centroids(grid, stamp)
    on_grid = stamp_columns > 0
    located = on_grid & (imagined_columns > 0)
    return {
        "ego_intersection": int((imagined & stamp).sum()),
        "ego_union": int((imagined | stamp).sum()),
        "ego_frames": int(on_grid.sum()),
        "ego_missing_frames": int((on_grid & ~located).sum()),
        "ego_located_frames": int(located.sum()),
        "ego_centroid_error_sum_m": float(np.linalg.norm(centre - target, axis=-1)[located].sum()),
    }


def _coverage(frame: str, grid: GridSpec, trajectory: np.ndarray) -> np.ndarray:
    """bool[F, X, Y, Z]: the anchor voxels an imagination in ``frame`` for ``trajectory`` covers once converted there."""
    everywhere = np.ones((trajectory.shape[0], *grid.shape), dtype=bool)
    return everywhere if frame == "anchor" else to_anchor_frame(everywhere, grid, trajectory, False)[1]


def probe_pair(
    model: WorldModel, failure: Clip, original: Clip, spec: EgoSpec = NAVSIM_EGO, margin: float = CRITICAL_MARGIN_M
) -> dict[str, float]:
    """The :data:`COUNT_KEYS` counts of one failure clip and its safe original, from one imagine call of G = 2."""
    h = failure.history
    if original.ego_poses.shape != failure.ego_poses.shape:
        raise ValueError(f"command probe: clip {failure.id!r} and its original {original.id!r} differ in length")
    trajectories = np.stack([failure.ego_poses[h:], original.ego_poses[h:]]).astype(np.float64)
    grid, own = failure.grid, getattr(model, "frame", "anchor")  # imagine_in_frame names a model without a frame
    native = imagine_in_frame(model, History.from_clip(failure, own, spec), trajectories, own)
    imagined = imagination_in_frame(native, grid, trajectories, own, "anchor")
    columns = critical_columns(grid, trajectories[0], None, spec, margin)
    unsafe, logged = (OBSTACLE_TABLE[imagined.semantics[g][:, columns]] for g in (0, 1))
    truth = OBSTACLE_TABLE[failure.semantics[h:][:, columns]]
    compared = _coverage(own, grid, trajectories[0]) & _coverage(own, grid, trajectories[1])
    changed = compared & (imagined.semantics[0] != imagined.semantics[1])
    counts: dict[str, float] = {
        "obstacles_unsafe": int(unsafe.sum()),
        "obstacles_logged": int(logged.sum()),
        "obstacles_cleared": int(logged.sum()) - int(unsafe.sum()),
        "obstacles_true": int(truth.sum()),
        "hit_unsafe": int((unsafe & truth).sum()),
        "hit_logged": int((logged & truth).sum()),
        "world_changed": int(changed.sum()),
        "world_compared": int(compared.sum()),
        "world_changed_critical": int(changed[:, columns].sum()),
        "world_compared_critical": int(compared[:, columns].sum()),
    }
    for g, suffix in ((0, ""), (1, "_logged")):
        poses = trajectories[g] if own == "anchor" else np.zeros_like(trajectories[g])
        counts.update({f"{k}{suffix}": v for k, v in ego_counts(grid, native.ego[g], poses, spec).items()})
    return counts


def _ratio(num: float, den: float) -> float | None:
    return None if den == 0 else num / den


def summarize_probe(records: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """The probe's numbers from ``per_pair`` records (each with ``log``, ``failure_type`` and the :data:`COUNT_KEYS`).

    Returns ``pairs``, ``logs``, every :data:`RATIOS` number (``None`` where its denominator is 0)
    with ``<name>_ci`` (``[low, high]`` of the 95 % log-bootstrap interval, ``None`` with fewer than
    two logs or nothing to measure), the summed counts, ``per_failure_type`` (``{type: {"pairs",
    "path_clearing", "world_change", "ego_iou"}}``) and the records as ``per_pair``. Records from
    several runs (seeds) may be pooled here.
    """
    try:
        totals = {k: sum(r[k] for r in records) for k in COUNT_KEYS}
        index, logs = unit_index([str(r["log"]) for r in records])
    except KeyError as err:
        raise ValueError(f"command probe records: field {err.args[0]!r} is missing") from None
    out: dict[str, Any] = {"pairs": len(records), "logs": len(logs)}
    for name, (num, den) in RATIOS.items():
        out[name] = _ratio(totals[num], totals[den])
        ci = None
        if out[name] is not None:
            numerators, denominators = (np.bincount(index, [float(r[key]) for r in records], len(logs)) for key in (num, den))
            interval = ratio_interval(numerators, denominators)
            ci = None if not (np.isfinite(interval.low) and np.isfinite(interval.high)) else [interval.low, interval.high]
        out[f"{name}_ci"] = ci
    out.update(totals)
    kinds: dict[str, dict[str, Any]] = {}
    for kind in sorted({str(r["failure_type"]) for r in records}):
        rows = [r for r in records if r["failure_type"] == kind]
        row: dict[str, Any] = {"pairs": len(rows)}
        for name in PER_TYPE_RATIOS:
            num, den = RATIOS[name]
            row[name] = _ratio(sum(r[num] for r in rows), sum(r[den] for r in rows))
        kinds[kind] = row
    out["per_failure_type"] = kinds
    out["per_pair"] = list(records)
    return out


def _as_pair(pair: tuple[Clip, Clip] | tuple[Clip, Clip, str]) -> FailurePair:
    """A :class:`FailurePair` (a bare ``(failure, original)`` is its own log: the failure's id)."""
    if len(pair) == 2:
        return FailurePair(pair[0], pair[1], pair[0].id)
    if len(pair) == 3:
        return FailurePair(pair[0], pair[1], str(pair[2]))
    raise ValueError(f"command probe: a pair is (failure, original[, log]), got {len(pair)} items")


def command_probe(
    model: WorldModel,
    pairs: Iterable[tuple[Clip, Clip] | tuple[Clip, Clip, str]],
    spec: EgoSpec = NAVSIM_EGO,
    margin: float = CRITICAL_MARGIN_M,
    progress: bool = True,
) -> dict[str, Any]:
    """Path clearing, world change and ego fidelity of ``model`` on failure/original ``pairs`` (:func:`failure_pairs`).

    ``spec`` is the ego (V_crit and the commanded stamp), ``margin`` V_crit's dilation (m). One
    imagine call of G = 2 per pair. Returns :func:`summarize_probe` of the pairs' records, each
    ``{"id", "original", "log", "failure_type", **counts}`` (:func:`probe_pair`).
    """
    records = []
    for pair in tqdm(pairs, desc=f"command probe {getattr(model, 'name', '')}", unit="pair", disable=not progress):
        failure, original, log = _as_pair(pair)
        record: dict[str, Any] = {"id": failure.id, "original": original.id, "log": log, "failure_type": failure.failure_type}
        records.append({**record, **probe_pair(model, failure, original, spec, margin)})
    return summarize_probe(records)
