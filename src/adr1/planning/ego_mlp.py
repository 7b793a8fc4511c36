"""The ego-status MLP baseline (NAVSIM's ``EgoStatusMLPAgent``, with the history poses added).

Input (ego status only — no occupancy, no agents, no map): current speed (m/s) and
acceleration (m/s²), the driving command one-hot (left, straight, right) and the H
history rear-axle poses ``(x, y, yaw)`` in the anchor frame, each scaled by a fixed
constant. Output: the 8×3 trajectory. Trained on the expert trajectories of a
:class:`~adr1.data.DatasetStore`'s ``train`` split with the L1 loss (metres and radians,
as NAVSIM), Adam (defaults ``PRETRAINING["ego-mlp"]`` of :mod:`adr1.planning.registry`),
fixed-size random batches drawn from a seeded generator, so a seed fixes the run and a
resumed run continues exactly where it stopped (:mod:`adr1.train.loop`).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import torch
from torch import nn
from tqdm import tqdm

from adr1.config import Config, require_positive
from adr1.data.clip import COMMANDS, HISTORY, PLAN_POSES
from adr1.data.kinds import no_scenarios_message
from adr1.data.store import DatasetStore
from adr1.planning.interface import PlannerInput
from adr1.planning.registry import pretraining
from adr1.train.batches import draw_with_replacement
from adr1.train.checkpoint import CONFIG_FILE, CheckpointError, load_model, read_config
from adr1.train.curves import plot_training_curves
from adr1.train.device import DEFAULT_DEVICE, autocast, resolve_device
from adr1.train.loop import apply_update, fit
from adr1.train.settings import TrainSettings

KIND = "ego-mlp"
CURVE_FILE = "loss_curve.png"


@dataclass(frozen=True)
class EgoMLPConfig(Config):
    """Network size and input scales (the training settings are a :class:`~adr1.train.settings.TrainSettings`)."""

    hidden: int = 256
    """Units per hidden layer."""
    depth: int = 2
    """Hidden layers."""
    history: int = HISTORY
    """History poses read (the current one included)."""
    speed_scale: float = 10.0
    """m/s: the ego speed is divided by this."""
    accel_scale: float = 2.0
    """m/s²: the ego acceleration is divided by this."""
    position_scale: float = 10.0
    """m: history and output positions are divided / multiplied by this."""
    yaw_scale: float = 0.5
    """rad: history and output yaws are divided / multiplied by this."""

    LEGACY_KEYS: ClassVar[frozenset[str]] = frozenset({"lr", "batch_size", "save_every"})
    """Training settings that checkpoints written before :class:`~adr1.train.settings.TrainSettings` kept here."""

    def __post_init__(self) -> None:
        require_positive(self, *(f.name for f in fields(self)))

    @property
    def in_features(self) -> int:
        """2 (speed, acceleration) + 3 (command) + 3 per history pose."""
        return 2 + len(COMMANDS) + 3 * self.history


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
            raise ValueError(
                f"planner input {inp.id}: field 'history_poses' must be float[{config.history}, 3] for this ego-mlp, got shape {hist.shape}"
            )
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
        config = EgoMLPConfig.from_dict(meta.get("model"), f"{Path(folder) / CONFIG_FILE}: key 'model'")
        return cls(load_model(folder, meta, lambda: EgoMLP(config)), config)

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


class _EgoMLPTrainer:
    """The ego-status MLP as a :class:`~adr1.train.loop.Trainer`: L1 to the expert on batches drawn with replacement."""

    kind_key, kind, name = "planner", KIND, "pretrain ego-mlp"

    def __init__(
        self, store: DatasetStore, x: torch.Tensor, y: torch.Tensor, config: EgoMLPConfig, settings: TrainSettings, device: torch.device
    ) -> None:
        self.store, self.x, self.y, self.config, self.settings, self.device = store, x.to(device), y.to(device), config, settings, device
        torch.manual_seed(settings.seed)
        self.model = EgoMLP(config).to(device)
        self.generators = {"batches": torch.Generator().manual_seed(settings.seed)}
        self.val_l1: float | None = None

    def parameters(self) -> Any:
        return self.model.parameters()

    def fingerprint(self) -> dict[str, Any]:
        return {"data": str(Path(self.store.root).resolve()), "split": "train", "model": self.config.to_dict()}

    def begin(self, start: int) -> None:
        self.model.train()

    def train_step(self, step: int, optimizer: torch.optim.Optimizer) -> dict[str, Any]:
        idx = draw_with_replacement(self.x.shape[0], self.settings.batch_size, self.generators["batches"]).to(self.device)
        with autocast(self.device, self.settings.bf16):
            plans = self.model(self.x[idx])
        loss = (plans.float() - self.y[idx]).abs().mean()
        apply_update(loss, optimizer, list(self.model.parameters()), grad_clip=None)
        return {"loss": float(loss.detach())}

    def checkpoint_extra(self, step: int, record: dict[str, Any], final: bool) -> dict[str, Any]:
        if final:
            val_x, val_y = expert_examples(self.store, "val", self.config, progress=False)
            if val_x.shape[0]:
                with torch.no_grad():
                    plans = self.model.eval()(torch.from_numpy(val_x).to(self.device)).cpu()
                    self.val_l1 = float((plans - torch.from_numpy(val_y)).abs().mean())
        return {
            "target_steps": int(self.settings.steps),
            "train_examples": int(self.x.shape[0]),
            "final_loss": record["loss"],
            "val_l1": self.val_l1 if final else None,
        }

    def postfix(self, record: dict[str, Any]) -> dict[str, str]:
        return {"l1": f"{record['loss']:.3f}"}

    def plot(self, records: Sequence[dict[str, Any]], out: Path) -> None:
        plot_training_curves(records, {"L1 to the expert (m, rad)": ("loss",)}, out / CURVE_FILE, log_scale=("L1 to the expert (m, rad)",))


def train_ego_mlp(
    store: DatasetStore,
    out_dir: str | os.PathLike[str],
    config: EgoMLPConfig | None = None,
    settings: TrainSettings | None = None,
    progress: bool = True,
    device: str = DEFAULT_DEVICE,
) -> dict[str, Any]:
    """Train (or resume) an ego-status MLP to ``settings.steps`` steps on ``device`` (:func:`~adr1.train.device.resolve_device`;
    a GPU runs its forward under bf16 autocast); returns a summary with the loss history.

    ``config`` defaults to ``EgoMLPConfig()``, ``settings`` to ``pretraining("ego-mlp")`` (Adam,
    constant rate). Runs through :func:`adr1.train.loop.fit`: ``out_dir`` receives the
    checkpoint (see :mod:`adr1.train.checkpoint`) every ``settings.checkpoint_every`` steps and
    at the end, ``metrics.jsonl`` and ``loss_curve.png``. A folder that already holds a
    checkpoint of the same data, model and training settings continues from its step (after a
    crash: from the last checkpoint that was written completely) and ends bit-identical to an uninterrupted
    run; one of other settings is an error naming the differing fields.
    """
    config = EgoMLPConfig() if config is None else config
    settings = pretraining("ego-mlp") if settings is None else settings
    if settings.steps < 1:
        raise ValueError(f"--steps must be at least 1, got {settings.steps}")
    out = Path(out_dir)
    feats, targets = expert_examples(store, "train", config, progress)
    if feats.shape[0] == 0:
        raise ValueError(no_scenarios_message(store, ["train"], " to learn from"))
    trainer = _EgoMLPTrainer(store, torch.from_numpy(feats), torch.from_numpy(targets), config, settings, resolve_device(device))
    result = fit(trainer, out, settings, progress=progress)
    losses = [r["loss"] for r in result.records]
    val_l1 = result.config.get("val_l1") if result.config else None
    return {
        "planner": KIND,
        "out": str(out),
        "steps": result.step,
        "resumed_from": result.resumed_from,
        "losses": losses,
        "final_loss": losses[-1] if losses else None,
        "val_l1": val_l1,
        "train_examples": int(feats.shape[0]),
    }
