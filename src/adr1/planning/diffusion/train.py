"""Imitation pre-training of the diffusion planners (``adr1 pretrain-policy --planner diffusion-drive|dit-ddim``).

One loop for both kinds, in the manner of :func:`adr1.planning.ego_mlp.train_ego_mlp`: the
train split in memory, fixed-size random batches from a seeded generator, the planner's
:meth:`~adr1.planning.diffusion.base.DiffusionPlanner.imitation_loss` with its noise from a
second seeded generator, the optimiser of a :class:`~adr1.train.settings.TrainSettings` (defaults
per kind and preset in :data:`adr1.planning.registry.PRETRAINING`: AdamW with a linear warm-up
and gradient clipping), all through :func:`adr1.train.loop.fit`. Before step 0 the
trajectory normaliser is fitted to the train experts and, for ``diffusion-drive``, the
k-means anchors (seeded by ``seed``); both are saved in the weights. A checkpoint every
``checkpoint_every`` steps holds model, optimiser moments and both generators' states (the loss
history is ``metrics.jsonl``), so a rerun of the same command resumes exactly where the last complete checkpoint
stopped and ends bit-identical to an uninterrupted run. The planner trains on ``device``
(:func:`~adr1.train.device.resolve_device`; ``auto``: the GPU when there is one), the loss under bfloat16
autocast on a GPU (``TrainSettings.bf16``).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import replace
from functools import partial
from pathlib import Path
from typing import Any

import torch

from adr1.data.kinds import no_scenarios_message
from adr1.data.store import DatasetStore
from adr1.planning.diffusion.anchors import distinct_trajectories, fit_anchors
from adr1.planning.diffusion.base import DiffusionPlanner
from adr1.planning.diffusion.config import DiffusionConfig
from adr1.planning.diffusion.data import ExpertSet
from adr1.planning.diffusion.diffusion_drive import DiffusionDriveConfig, DiffusionDrivePlanner
from adr1.planning.diffusion.dit import DiTPlanner
from adr1.planning.registry import pretraining
from adr1.train.batches import draw_with_replacement
from adr1.train.curves import plot_training_curves
from adr1.train.device import DEFAULT_DEVICE, autocast, resolve_device
from adr1.train.loop import apply_update, fit
from adr1.train.settings import TrainSettings

CURVE_FILE = "loss_curve.png"

PLANNERS: dict[str, type[DiffusionPlanner]] = {DiffusionDrivePlanner.kind: DiffusionDrivePlanner, DiTPlanner.kind: DiTPlanner}
"""The diffusion planner kinds this trainer knows."""


def parameter_count(model: torch.nn.Module) -> int:
    """Trainable parameters of ``model`` (anchors and normaliser are buffers, not counted)."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad)


@torch.no_grad()
def plan_l1(planner: DiffusionPlanner, data: ExpertSet, batch_size: int = 64) -> float | None:
    """Mean absolute error (m and rad alike, over all 8·3 values) of the deterministic plans vs the experts; None if empty."""
    if not len(data):
        return None
    total, values = 0.0, 0
    for lo in range(0, len(data), batch_size):
        obs, expert = data.batch(slice(lo, lo + batch_size), planner.device)
        plans = planner.sample(obs, 1, stochastic=False).trajectories[:, 0]
        total += float((plans - expert).abs().sum())
        values += expert.numel()
    return total / values


def build_planner(kind: str, config: DiffusionConfig, train: ExpertSet, seed: int) -> DiffusionPlanner:
    """A freshly initialised planner (torch seeded by ``seed``) with normaliser and anchors fitted to ``train``."""
    torch.manual_seed(seed)
    planner = PLANNERS[kind](config)
    planner.normalizer.fit(train.expert, config.range_margin)
    if isinstance(planner, DiffusionDrivePlanner):
        planner.anchors.copy_(torch.from_numpy(fit_anchors(train.expert.numpy(), planner.config.num_anchors, seed)))
    return planner


def train_diffusion_planner(
    kind: str,
    store: DatasetStore,
    out_dir: str | os.PathLike[str],
    config: DiffusionConfig | None = None,
    settings: TrainSettings | None = None,
    preset: str = "tiny",
    progress: bool = True,
    device: str = DEFAULT_DEVICE,
    announce: Callable[[str], None] = print,
) -> dict[str, Any]:
    """Train (or resume) a ``kind`` planner to ``settings.steps`` steps on ``store``'s train split; returns a summary.

    The model sizes are the ``preset``'s (or ``config``'s) on the dataset's grid, the training
    settings ``settings`` (default: the preset's, ``pretraining(kind, preset)``); for
    ``diffusion-drive`` the anchor count is lowered (and announced) when the train split
    has fewer distinct expert trajectories. ``out_dir`` receives the checkpoint; one of
    other data, preset, model or training settings is an error.
    """
    if kind not in PLANNERS:
        raise ValueError(f"unknown diffusion planner {kind!r}; choose one of {sorted(PLANNERS)}")
    settings = pretraining(kind, preset) if settings is None else settings
    if settings.steps < 1:
        raise ValueError(f"--steps must be at least 1, got {settings.steps}")
    cls = PLANNERS[kind]
    out = Path(out_dir)
    train = ExpertSet.load(store, "train", progress)
    if not len(train):
        raise ValueError(no_scenarios_message(store, ["train"], " to learn from"))
    config = replace(cls.config_class.preset(preset) if config is None else config, grid=store.grid)
    if not isinstance(config, cls.config_class):
        raise ValueError(f"planner {kind!r} needs a {cls.config_class.__name__}, got a {type(config).__name__}")
    if isinstance(config, DiffusionDriveConfig):
        distinct = distinct_trajectories(train.expert.numpy())
        if distinct < config.num_anchors:
            announce(
                f"note: the train split of {store.root} has {distinct} distinct expert trajectories; "
                f"using {distinct} anchors instead of {config.num_anchors}"
            )
            config = replace(config, num_anchors=distinct)
    trainer = _DiffusionTrainer(kind, store, train, config, settings, preset, resolve_device(device))
    result = fit(trainer, out, settings, progress=progress)
    losses = [r["loss"] for r in result.records]
    return {
        "planner": kind,
        "out": str(out),
        "steps": result.step,
        "resumed_from": result.resumed_from,
        "losses": losses,
        "final_loss": losses[-1] if losses else None,
        "val_l1": result.config.get("val_l1") if result.config else None,
        "train_examples": len(train),
        "preset": preset,
        "parameters": trainer.count,
    }


class _DiffusionTrainer:
    """A diffusion planner's imitation loss as a :class:`~adr1.train.loop.Trainer`: batches drawn with replacement
    (generator ``batches``), the loss's noise from generator ``noise``."""

    kind_key = "planner"

    def __init__(
        self,
        kind: str,
        store: DatasetStore,
        train: ExpertSet,
        config: DiffusionConfig,
        settings: TrainSettings,
        preset: str,
        device: torch.device,
    ) -> None:
        self.kind, self.name = kind, f"pretrain {kind}"
        self.store, self.train, self.config, self.settings, self.preset, self.device = store, train, config, settings, preset, device
        seed = settings.seed
        self.model = build_planner(kind, config, train, seed).to(device)
        self.generators = {"batches": torch.Generator().manual_seed(2 * seed), "noise": torch.Generator().manual_seed(2 * seed + 1)}
        self.count = parameter_count(self.model)
        self.val_l1: float | None = None

    def parameters(self) -> Any:
        return self.model.parameters()

    def fingerprint(self) -> dict[str, Any]:
        return {
            "data": str(Path(self.store.root).resolve()),
            "split": "train",
            "preset": self.preset,
            "model": self.config.to_dict(),
        }

    def begin(self, start: int) -> None:
        self.model.train()

    def train_step(self, step: int, optimizer: torch.optim.Optimizer) -> dict[str, Any]:
        obs, expert = self.train.batch(
            draw_with_replacement(len(self.train), self.settings.batch_size, self.generators["batches"]), self.device
        )
        with autocast(self.device, self.settings.bf16):
            loss = self.model.imitation_loss(obs, expert, generator=self.generators["noise"]).float()
        apply_update(loss, optimizer, list(self.model.parameters()), self.settings.grad_clip)
        return {"loss": float(loss.detach())}

    def checkpoint_extra(self, step: int, record: dict[str, Any], final: bool) -> dict[str, Any]:
        if final:
            self.model.eval()
            self.val_l1 = plan_l1(self.model, ExpertSet.load(self.store, "val", progress=False))
        return {
            "target_steps": int(self.settings.steps),
            "train_examples": len(self.train),
            "parameters": self.count,
            "final_loss": record["loss"],
            "val_l1": self.val_l1 if final else None,
        }

    def postfix(self, record: dict[str, Any]) -> dict[str, str]:
        return {"loss": f"{record['loss']:.3f}"}

    def plot(self, records: Sequence[dict[str, Any]], out: Path) -> None:
        plot_training_curves(records, {"imitation loss": ("loss",)}, out / CURVE_FILE, log_scale=("imitation loss",))


train_diffusion_drive = partial(train_diffusion_planner, DiffusionDrivePlanner.kind)
"""``pretrain-policy --planner diffusion-drive``: :func:`train_diffusion_planner` of that kind."""

train_dit_ddim = partial(train_diffusion_planner, DiTPlanner.kind)
"""``pretrain-policy --planner dit-ddim``: :func:`train_diffusion_planner` of that kind."""
