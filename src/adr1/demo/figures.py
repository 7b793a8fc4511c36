"""The report's pictures drawn from the demo's folder: tokenizer reconstructions and runs of several trainings on one plot.

Each function writes PNGs under ``demo.pictures`` and returns them as report :class:`~adr1.viz.report.Figure` objects.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import numpy as np
import torch

from adr1.data.store import DatasetStore
from adr1.demo.folder import Demo
from adr1.rl.metrics import SMOOTHING
from adr1.train.curves import plot_training_curves
from adr1.train.metrics import read_metrics
from adr1.viz import FrameView, side_by_side_png
from adr1.viz.report import Figure
from adr1.world_model.tokenizer import class_ids
from adr1.world_model.train_tokenizer import load_tokenizer

WORLD_MODELS = ("optimistic", "iwm")


def _records(folder: Path) -> list[dict[str, Any]]:
    return read_metrics(folder, sys.maxsize)


def _trailing_mean(values: list[float], window: int = SMOOTHING) -> list[float]:
    return [sum(values[max(0, n + 1 - window) : n + 1]) / min(n + 1, window) for n in range(len(values))]


def tokenizer_reconstructions(demo: Demo, clips: int = 2) -> list[Figure]:
    """The current frame of the first ``clips`` validation clips (train clips without a val split) beside the tokenizer's
    reconstruction of it (encoded and decoded, argmax class per voxel, ego where its logit is positive)."""
    store = DatasetStore.open(demo.data)
    split = "val" if "val" in store.splits() else "train"
    model = load_tokenizer(demo.tokenizer).eval()
    figures = []
    for entry in store.entries(split=split)[:clips]:
        clip = store.load_clip(entry["id"])
        frame = clip.history - 1
        with torch.no_grad():
            semantics = torch.from_numpy(clip.semantics[frame : frame + 1].astype(np.int64))
            class_logits, ego_logits, _, _ = model(semantics, torch.from_numpy(clip.ego[frame : frame + 1]))
        truth = FrameView(semantics=clip.semantics[frame], grid=clip.grid, ego=clip.ego[frame], valid=clip.valid[frame], route=clip.route)
        decoded = FrameView(
            semantics=class_ids(class_logits)[0].numpy().astype(np.uint8),
            grid=clip.grid,
            ego=(ego_logits[0] > 0).numpy(),
            valid=truth.valid,
            route=clip.route,
        )
        path = side_by_side_png(
            [truth, decoded],
            [f"tokenizer input: {clip.id} frame {frame}", "its reconstruction"],
            demo.pictures / "tokenizer" / f"{clip.id}.png",
        )
        figures.append(Figure(path, f"Tokenizer: the input frame of {split} clip {clip.id} (left) and its reconstruction (right)"))
    return figures


def world_model_curves(demo: Demo) -> Figure:
    """Both world models' training loss and future-token accuracy per step on one plot, and their validation where logged."""
    keys = ("total", "accuracy", "val_total", "val_accuracy")
    records = [{"step": r["step"], **{f"{n} {k}": r.get(k) for k in keys}} for n in WORLD_MODELS for r in _records(demo.world_model(n))]
    panels = {
        "training loss (tokens + fidelity)": tuple(f"{n} total" for n in WORLD_MODELS),
        "future-token accuracy (training)": tuple(f"{n} accuracy" for n in WORLD_MODELS),
        "validation loss": tuple(f"{n} val_total" for n in WORLD_MODELS),
        "future-token accuracy (validation)": tuple(f"{n} val_accuracy" for n in WORLD_MODELS),
    }
    path = plot_training_curves(records, panels, demo.pictures / "world_models.png", log_scale=("training loss (tokens + fidelity)",))
    return Figure(path, "World models: the optimistic baseline and the IWM per training step, training and validation")


def grpo_comparison(demo: Demo) -> list[Figure]:
    """Per planner, every GRPO run's critic reward (trailing mean of :data:`SMOOTHING` steps) and its deterministic plan's
    PDM score on the train batches (true future) per step, one line per critic."""
    figures = []
    for planner in demo.config.planners:
        variants = [v for p, v in demo.config.refinements if p == planner]
        if not variants:
            continue
        records: list[dict[str, Any]] = []
        for variant in variants:
            runs = _records(demo.refined(planner, variant))
            for key, label in (("reward_mean", "reward"), ("deterministic_pdms", "PDMS")):
                points = [(r["step"], float(r[key])) for r in runs if r.get(key) is not None]
                smoothed = _trailing_mean([v for _, v in points])
                records += [{"step": step, f"{variant} {label}": v} for (step, _), v in zip(points, smoothed)]
        panels = {
            f"critic reward (mean of last {SMOOTHING} steps)": tuple(f"{v} reward" for v in variants),
            f"train PDMS, deterministic plan (mean of last {SMOOTHING})": tuple(f"{v} PDMS" for v in variants),
        }
        path = plot_training_curves(records, panels, demo.pictures / f"grpo-{planner}.png", suptitle=f"GRPO of {planner}: every critic")
        figures.append(
            Figure(path, f"GRPO of {planner}: each critic's reward (its own scale) and the true PDM score of the plans it trained")
        )
    return figures
