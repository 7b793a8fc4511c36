"""Running a world model over a dataset store: the Risk Foreseeing Benchmark.

For each clip of the store (optionally one split) the model sees only the clip's past
(:class:`~adr1.world_model.protocol.History`, in the model's own ``frame``) and the clip's own
future ego poses ``ego_poses[H:]`` as the single commanded trajectory (G = 1); its imagined
world, read in ``RFBConfig.frame`` (converted if the model imagines in the other one,
:func:`~adr1.world_model.frames.imagination_in_frame`), is compared with the clip's true future
in that frame. The reward's safety penalty on the imagination is the clip's risk score; the
reward is computed in the anchor frame, on the imagination converted into it when the model
imagines ego-centred; with ``RFBConfig.ego_source = "imagined"`` its collision and off-road terms
read the imagined ego (an ego-centred exact stamp re-stamped at the commanded pose,
:func:`~adr1.occupancy.frames.restamp_at_poses`), and ``risk.ego_fallback`` is the percentage
of future frames where the model imagined no ego and the commanded box was read. On a
counterfactual pool the commanded trajectory is the unsafe one and ``clip.failure`` says how it
fails; on a store of expert logs every clip is safe. Each clip is tagged with its source log (the
manifest's ``log``, else its id), the unit of the intervals.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from adr1.benchmark.config import RFBConfig
from adr1.benchmark.metrics import RFBMetrics
from adr1.benchmark.optimism import command_probe, failure_pairs
from adr1.benchmark.result import RESULT_UNITS
from adr1.counterfactual.pools import log_of
from adr1.data.store import SPLITS, DatasetStore, open_store
from adr1.occupancy.frames import restamp_at_poses
from adr1.reward import compute_rewards
from adr1.world_model import History, WorldModel, imagination_in_frame, imagine_in_frame, load_world_model


def run_rfb(
    model: WorldModel | str | os.PathLike[str],
    store_or_path: DatasetStore | str | os.PathLike[str],
    split: str | None = None,
    config: RFBConfig = RFBConfig(),
    progress: bool = True,
) -> dict[str, Any]:
    """Benchmark ``model`` (a world model, or a name / checkpoint for :func:`load_world_model`) on a store.

    A name is built for ``config.frame`` (copy-last then imagines in it). Returns the numbers of
    :meth:`RFBMetrics.result` (percent) plus ``model`` (its name), ``model_frame`` (the frame it
    imagines in), ``dataset`` (path, name, split), ``units`` and ``config``. Raises
    ``ValueError`` for a split with no clips and for a model whose imagination does not fit the clip.
    """
    store = open_store(store_or_path)
    if split is not None and split not in SPLITS:
        raise ValueError(f"unknown split {split!r}; choose one of {SPLITS}")
    if not isinstance(model, WorldModel):
        model = load_world_model(model, data=store, frame=config.frame)
    entries = store.entries(split=split)
    if not entries:
        raise ValueError(f"dataset {store.root} holds no clips" + (f" in split {split!r}" if split else ""))
    metrics = RFBMetrics(config)
    fallback = frames = 0
    for entry in tqdm(entries, desc=f"RFB {model.name}", unit="clip", disable=not progress):
        clip = store.load_clip(entry["id"])
        h = clip.history
        trajectories = clip.ego_poses[h:].astype(np.float64)[None]
        own = model.frame
        imagination = imagine_in_frame(model, History.from_clip(clip, own, config.reward.ego), trajectories, own)
        anchor = imagination_in_frame(imagination, clip.grid, trajectories, own, "anchor")
        ego = None
        if config.ego_source == "imagined":
            ego = (
                anchor.ego if own == "anchor" else restamp_at_poses(imagination.ego, anchor.ego, clip.grid, trajectories, config.reward.ego)
            )
        reward = compute_rewards(anchor.semantics, trajectories, clip.grid, clip.route, clip.speed_limit, config.reward, ego=ego)
        fallback, frames = fallback + int(reward.ego_fallback.sum()), frames + reward.ego_fallback.size
        scored = imagination_in_frame(imagination, clip.grid, trajectories, own, config.frame)
        metrics.update(clip, scored.semantics[0], trajectories[0], float(reward.safety_penalty[0]), log_of(entry))
    result = metrics.result()
    risk = {**result.pop("risk"), "ego_source": config.ego_source, "ego_fallback": 100.0 * fallback / frames}
    return {
        "model": model.name,
        "model_frame": model.frame,
        "dataset": dataset_record(store, split),
        "units": RESULT_UNITS,
        **result,
        "risk": risk,
        "config": config.to_dict(),
    }


def dataset_record(store: DatasetStore, split: str | None) -> dict[str, Any]:
    """``{path, name, split}`` of the store a result was measured on."""
    return {"path": str(Path(store.root).resolve()), "name": store.name, "split": split}


def run_probe(
    model: WorldModel, store: DatasetStore, split: str | None = None, config: RFBConfig = RFBConfig(), progress: bool = True
) -> dict[str, Any]:
    """The command probe (:func:`~adr1.benchmark.optimism.command_probe`) of ``model`` on the failure/original pairs of ``store``
    (``split``: only those), with the ego and V_crit margin of ``config``; the record ``probe.json`` holds."""
    measured = command_probe(model, failure_pairs(store, split), spec=config.reward.ego, margin=config.crit_margin_m, progress=progress)
    return {
        "model": model.name,
        "model_frame": model.frame,
        "dataset": dataset_record(store, split),
        "crit_margin_m": config.crit_margin_m,
        "units": "shares (0..1), metres",
        **measured,
    }
