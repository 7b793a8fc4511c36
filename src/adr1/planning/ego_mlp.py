"""The ego-status MLP baseline (NAVSIM's ``EgoStatusMLPAgent``, with the history poses added).

Input (ego status only — no occupancy, no agents, no map): current speed (m/s) and
acceleration (m/s²), the driving command one-hot (left, straight, right) and the H
history rear-axle poses ``(x, y, yaw)`` in the anchor frame, each scaled by a fixed
constant. Output: the 8×3 trajectory. Trained on the expert trajectories of a
:class:`~adr1.data.DatasetStore`'s ``train`` split with the L1 loss (metres and radians,
as NAVSIM), Adam, fixed-size random batches drawn from a seeded generator, so a seed
fixes the run and a resumed run continues exactly where it stopped.
"""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any
from collections.abc import Sequence

import numpy as np
import torch
from torch import nn
from tqdm import tqdm

from adr1.data.clip import COMMANDS, HISTORY, PLAN_POSES
from adr1.data.store import DatasetStore
from adr1.planning.checkpoint import (CONFIG_FILE, MODEL, TRAIN_STATE, CheckpointError, load_tensors, optimizer_tensors, read_config,
                                     restore_optimizer, save_checkpoint)
from adr1.planning.interface import PlannerInput

KIND = "ego-mlp"


@dataclass(frozen=True)
class EgoMLPConfig:
    """Network size, input scales and training settings."""

    hidden: int = 256
    depth: int = 2
    """Hidden layers."""
    history: int = HISTORY
    speed_scale: float = 10.0
    accel_scale: float = 2.0
    position_scale: float = 10.0
    """m: history and output positions are divided / multiplied by this."""
    yaw_scale: float = 0.5
    lr: float = 1e-3
    batch_size: int = 64
    save_every: int = 200

    @property
    def in_features(self) -> int:
        """2 (speed, acceleration) + 3 (command) + 3 per history pose."""
        return 2 + len(COMMANDS) + 3 * self.history

    @classmethod
    def from_dict(cls, d: Any, where: str) -> EgoMLPConfig:
        """Rebuild from :meth:`to_dict` output; unknown or missing keys are an error naming ``where``."""
        fields = set(cls.__dataclass_fields__)
        if not isinstance(d, dict) or set(d) != fields:
            raise CheckpointError(f"{where}: key 'model' must hold exactly {sorted(fields)}, got {d!r}")
        return cls(**d)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return asdict(self)


class EgoMLP(nn.Module):
    """Features float[B, in_features] → trajectory float[B, 8, 3] (m, m, rad)."""

    output_scale: torch.Tensor

    def __init__(self, config: EgoMLPConfig) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        width = config.in_features
        for _ in range(config.depth):
            layers += [nn.Linear(width, config.hidden), nn.ReLU()]
            width = config.hidden
        layers.append(nn.Linear(width, PLAN_POSES * 3))
        self.net = nn.Sequential(*layers)
        scale = torch.tensor([config.position_scale, config.position_scale, config.yaw_scale], dtype=torch.float32)
        self.register_buffer("output_scale", scale, persistent=False)

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        return self.net(features).view(-1, PLAN_POSES, 3) * self.output_scale


def ego_features(inputs: Sequence[PlannerInput], config: EgoMLPConfig) -> np.ndarray:
    """float32[B, in_features]: the scaled ego status of each input."""
    rows = []
    for inp in inputs:
        hist = np.asarray(inp.history_poses, dtype=np.float64)
        if hist.shape != (config.history, 3):
            raise ValueError(f"planner input {inp.id}: field 'history_poses' must be float[{config.history}, 3] for this "
                             f"ego-mlp, got shape {hist.shape}")
        onehot = np.zeros(len(COMMANDS))
        onehot[inp.command_index] = 1.0
        scaled = hist / np.array([config.position_scale, config.position_scale, config.yaw_scale])
        rows.append(np.concatenate([[inp.ego_speed / config.speed_scale, inp.ego_accel / config.accel_scale], onehot, scaled.ravel()]))
    return np.asarray(rows, dtype=np.float32).reshape(len(rows), config.in_features)


class EgoMLPPlanner:
    """A trained :class:`EgoMLP` as a planner."""

    name = KIND

    def __init__(self, model: EgoMLP, config: EgoMLPConfig) -> None:
        self.model = model.eval()
        self.config = config

    @classmethod
    def from_checkpoint(cls, folder: str | os.PathLike[str]) -> EgoMLPPlanner:
        """Load the weights and config written by :func:`train_ego_mlp`."""
        meta = read_config(folder)
        if meta["planner"] != KIND:
            raise CheckpointError(f"{Path(folder) / CONFIG_FILE}: key 'planner' is {meta['planner']!r}, not {KIND!r}")
        config = EgoMLPConfig.from_dict(meta.get("model"), str(Path(folder) / CONFIG_FILE))
        model = EgoMLP(config)
        try:
            model.load_state_dict(load_tensors(folder, meta, MODEL))
        except RuntimeError as err:
            raise CheckpointError(f"{Path(folder) / meta['files'][MODEL]}: weights do not fit the config: {err}") from None
        return cls(model, config)

    @torch.no_grad()
    def plan_batch(self, inputs: Sequence[PlannerInput]) -> np.ndarray:
        """float[B, 8, 3]."""
        if not inputs:
            return np.zeros((0, PLAN_POSES, 3))
        return self.model(torch.from_numpy(ego_features(inputs, self.config))).double().numpy()

    def plan(self, inp: PlannerInput) -> np.ndarray:
        """float[8, 3]."""
        return self.plan_batch([inp])[0]


def expert_examples(store: DatasetStore, split: str, config: EgoMLPConfig, progress: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """``(features float32[N, F], expert trajectories float32[N, 8, 3])`` of the scenarios of ``split``."""
    entries = [e for e in store.entries(split) if e["kind"] == "scenario"]
    feats, targets = [], []
    for e in tqdm(entries, desc=f"load {split}", unit="scenario", disable=not progress):
        scenario = store.load_scenario(e["id"])
        feats.append(ego_features([PlannerInput.from_scenario(scenario)], config)[0])
        targets.append(np.asarray(scenario.expert_trajectory, dtype=np.float32))
    if not feats:
        return np.zeros((0, config.in_features), np.float32), np.zeros((0, PLAN_POSES, 3), np.float32)
    return np.stack(feats), np.stack(targets)


def _run_settings(store: DatasetStore, seed: int, config: EgoMLPConfig) -> dict[str, Any]:
    return {"data": str(Path(store.root).resolve()), "split": "train", "seed": int(seed), "model": config.to_dict()}


def train_ego_mlp(store: DatasetStore, out_dir: str | os.PathLike[str], steps: int, seed: int,
                  config: EgoMLPConfig = EgoMLPConfig(), progress: bool = True) -> dict[str, Any]:
    """Train (or resume) an ego-status MLP to ``steps`` steps; returns a summary with the loss history.

    ``out_dir`` receives the checkpoint (see :mod:`adr1.planning.checkpoint`) every
    ``config.save_every`` steps and at the end. A folder that already holds a checkpoint of
    the same data, seed and model continues from its step (after a crash: from the last
    checkpoint that was written completely) and ends bit-identical to an uninterrupted run;
    one of other settings is an error.
    """
    if steps < 1:
        raise ValueError(f"--steps must be at least 1, got {steps}")
    out = Path(out_dir)
    settings = _run_settings(store, seed, config)
    feats, targets = expert_examples(store, "train", config, progress)
    if feats.shape[0] == 0:
        raise ValueError(f"dataset {store.root}: the train split holds no scenarios to learn from")
    x, y = torch.from_numpy(feats), torch.from_numpy(targets)
    torch.manual_seed(seed)
    model = EgoMLP(config)
    optimizer = torch.optim.Adam(model.parameters(), lr=config.lr)
    generator = torch.Generator().manual_seed(seed)
    losses: list[float] = []
    start = 0
    if (out / CONFIG_FILE).is_file():
        meta = read_config(out)
        stored = {k: meta.get(k) for k in settings}
        if meta["planner"] != KIND or stored != settings:
            raise CheckpointError(f"{out / CONFIG_FILE}: holds a checkpoint of other settings ({stored}); "
                                  f"use another --out or the same data, seed and model")
        start = meta["step"]
        model.load_state_dict(load_tensors(out, meta, MODEL))
        state = load_tensors(out, meta, TRAIN_STATE)
        restore_optimizer(optimizer, state)
        generator.set_state(state["rng.batches"])
        losses = state["losses"].tolist()

    def save(step: int, val_l1: float | None = None) -> None:
        meta = {"planner": KIND, "step": step, **settings, "target_steps": int(steps), "train_examples": int(x.shape[0]),
                "final_loss": losses[-1] if losses else None, "val_l1": val_l1}
        train_state = {**optimizer_tensors(optimizer), "rng.batches": generator.get_state(),
                       "losses": torch.tensor(losses, dtype=torch.float64)}
        save_checkpoint(out, meta, model.state_dict(), train_state)

    model.train()
    bar = tqdm(total=steps, initial=min(start, steps), desc="pretrain ego-mlp", unit="step", disable=not progress)
    for step in range(start, steps):
        idx = torch.randint(x.shape[0], (config.batch_size,), generator=generator)
        loss = (model(x[idx]) - y[idx]).abs().mean()
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        losses.append(float(loss.detach()))
        bar.update(1)
        bar.set_postfix(l1=f"{losses[-1]:.3f}")
        if (step + 1) % config.save_every == 0 and step + 1 < steps:
            save(step + 1)
    bar.close()
    val_x, val_y = expert_examples(store, "val", config, progress=False)
    val_l1 = None
    if val_x.shape[0]:
        with torch.no_grad():
            val_l1 = float((model.eval()(torch.from_numpy(val_x)) - torch.from_numpy(val_y)).abs().mean())
    save(max(start, steps), val_l1)
    return {"planner": KIND, "out": str(out), "steps": max(start, steps), "resumed_from": start, "losses": losses,
            "final_loss": losses[-1] if losses else None, "val_l1": val_l1, "train_examples": int(x.shape[0])}
