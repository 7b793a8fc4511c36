"""Imitation pre-training of the diffusion planners (``adr1 pretrain-policy --planner diffusion-drive|dit-ddim``).

One loop for both kinds, in the manner of :func:`adr1.planning.ego_mlp.train_ego_mlp`: the
train split in memory, fixed-size random batches from a seeded generator, the planner's
:meth:`~adr1.planning.diffusion.base.DiffusionPlanner.imitation_loss` with its noise from a
second seeded generator, AdamW with a linear warm-up, gradient clipping. Before step 0 the
trajectory normaliser is fitted to the train experts and, for ``diffusion-drive``, the
k-means anchors (seeded by ``seed``); both are saved in the weights. A checkpoint every
``save_every`` steps holds model, optimiser moments, both generators' states and the loss
history, so a rerun of the same command resumes exactly where the last complete checkpoint
stopped and ends bit-identical to an uninterrupted run.
"""

from __future__ import annotations

import os
from dataclasses import replace
from pathlib import Path
from typing import Any
from collections.abc import Callable

import torch
from tqdm import tqdm

from adr1.data.store import DatasetStore
from adr1.planning.checkpoint import CONFIG_FILE, CheckpointError, optimizer_tensors, read_config, restore_optimizer
from adr1.planning.diffusion.anchors import distinct_trajectories, fit_anchors
from adr1.planning.diffusion.base import DiffusionPlanner
from adr1.planning.diffusion.config import DiffusionConfig
from adr1.planning.diffusion.data import ExpertSet
from adr1.planning.diffusion.diffusion_drive import DiffusionDriveConfig, DiffusionDrivePlanner
from adr1.planning.diffusion.dit import DiTPlanner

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


def train_diffusion_planner(kind: str, store: DatasetStore, out_dir: str | os.PathLike[str], steps: int, seed: int,
                            preset: str = "tiny", progress: bool = True, device: str = "cpu",
                            config: DiffusionConfig | None = None,
                            announce: Callable[[str], None] = print) -> dict[str, Any]:
    """Train (or resume) a ``kind`` planner to ``steps`` steps on ``store``'s train split; returns a summary.

    The model sizes are the ``preset``'s (or ``config``'s) on the dataset's grid; for
    ``diffusion-drive`` the anchor count is lowered (and announced) when the train split
    has fewer distinct expert trajectories. ``out_dir`` receives the checkpoint; one of
    other data, seed, preset or model settings is an error.
    """
    if kind not in PLANNERS:
        raise ValueError(f"unknown diffusion planner {kind!r}; choose one of {sorted(PLANNERS)}")
    if steps < 1:
        raise ValueError(f"--steps must be at least 1, got {steps}")
    cls = PLANNERS[kind]
    out = Path(out_dir)
    train = ExpertSet.load(store, "train", progress)
    if not len(train):
        raise ValueError(f"dataset {store.root}: the train split holds no scenarios to learn from")
    config = replace(cls.config_class.preset(preset) if config is None else config, grid=store.grid)
    if not isinstance(config, cls.config_class):
        raise ValueError(f"planner {kind!r} needs a {cls.config_class.__name__}, got a {type(config).__name__}")
    if isinstance(config, DiffusionDriveConfig):
        distinct = distinct_trajectories(train.expert.numpy())
        if distinct < config.num_anchors:
            announce(f"note: the train split of {store.root} has {distinct} distinct expert trajectories; "
                     f"using {distinct} anchors instead of {config.num_anchors}")
            config = replace(config, num_anchors=distinct)
    settings = {"data": str(Path(store.root).resolve()), "split": "train", "seed": int(seed), "preset": preset,
                "model": config.to_dict()}
    planner = build_planner(kind, config, train, seed).to(device)
    optimizer = torch.optim.AdamW(planner.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    batches = torch.Generator().manual_seed(2 * seed)
    noise = torch.Generator().manual_seed(2 * seed + 1)
    losses: list[float] = []
    start = 0
    if (out / CONFIG_FILE).is_file():
        meta = read_config(out)
        stored = {k: meta.get(k) for k in settings}
        if meta["planner"] != kind or stored != settings:
            raise CheckpointError(f"{out / CONFIG_FILE}: holds a checkpoint of other settings (planner {meta['planner']!r}, "
                                  f"{ {k: v for k, v in stored.items() if k != 'model'} }); "
                                  "use another --out or the same planner, data, seed, preset and model")
        start = meta["step"]
        planner.load_state_dict(cls.from_checkpoint(out).state_dict())
        state = cls.load_train_state(out)
        if state is None:
            raise CheckpointError(f"{out / CONFIG_FILE}: names no train_state file to resume from")
        restore_optimizer(optimizer, {k: v.to(device) for k, v in state.items() if k.startswith("adam.")})
        batches.set_state(state["rng.batches"])
        noise.set_state(state["rng.noise"])
        losses = state["losses"].tolist()
    count = parameter_count(planner)

    def save(step: int, val_l1: float | None = None) -> None:
        extra = {k: v for k, v in settings.items() if k != "model"}
        extra.update(target_steps=int(steps), train_examples=len(train), parameters=count,
                     final_loss=losses[-1] if losses else None, val_l1=val_l1)
        state = {**optimizer_tensors(optimizer), "rng.batches": batches.get_state(), "rng.noise": noise.get_state(),
                 "losses": torch.tensor(losses, dtype=torch.float64)}
        planner.save(out, step, state, extra)

    planner.train()
    bar = tqdm(total=steps, initial=min(start, steps), desc=f"pretrain {kind}", unit="step", disable=not progress)
    for step in range(start, steps):
        lr = config.lr * min(1.0, (step + 1) / config.warmup_steps) if config.warmup_steps else config.lr
        for group in optimizer.param_groups:
            group["lr"] = lr
        obs, expert = train.batch(torch.randint(len(train), (config.batch_size,), generator=batches), device)
        loss = planner.imitation_loss(obs, expert, generator=noise)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        if config.grad_clip:
            torch.nn.utils.clip_grad_norm_(planner.parameters(), config.grad_clip)
        optimizer.step()
        losses.append(float(loss.detach()))
        bar.update(1)
        bar.set_postfix(loss=f"{losses[-1]:.3f}")
        if (step + 1) % config.save_every == 0 and step + 1 < steps:
            save(step + 1)
    bar.close()
    planner.eval()
    val_l1 = plan_l1(planner, ExpertSet.load(store, "val", progress=False))
    save(max(start, steps), val_l1)
    return {"planner": kind, "out": str(out), "steps": max(start, steps), "resumed_from": start, "losses": losses,
            "final_loss": losses[-1] if losses else None, "val_l1": val_l1, "train_examples": len(train),
            "preset": preset, "parameters": count}


def train_diffusion_drive(store: DatasetStore, out_dir: str | os.PathLike[str], steps: int, seed: int, progress: bool = True,
                          preset: str = "tiny", device: str = "cpu", config: DiffusionConfig | None = None) -> dict[str, Any]:
    """``pretrain-policy --planner diffusion-drive``: :func:`train_diffusion_planner` of that kind."""
    return train_diffusion_planner(DiffusionDrivePlanner.kind, store, out_dir, steps, seed, preset, progress, device, config)


def train_dit_ddim(store: DatasetStore, out_dir: str | os.PathLike[str], steps: int, seed: int, progress: bool = True,
                   preset: str = "tiny", device: str = "cpu", config: DiffusionConfig | None = None) -> dict[str, Any]:
    """``pretrain-policy --planner dit-ddim``: :func:`train_diffusion_planner` of that kind."""
    return train_diffusion_planner(DiTPlanner.kind, store, out_dir, steps, seed, preset, progress, device, config)
