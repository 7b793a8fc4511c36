"""Planners by name or checkpoint folder, and the trainers of ``adr1 pretrain-policy``.

Built-in planners need no weights (``constant-velocity``, ``rule-based``). A trained
planner is named by its checkpoint folder, whose ``config.json`` key ``planner`` says
which class loads it. Entries are ``"module:attribute"`` strings so that torch is only
imported when a learned planner is actually used; a new planner kind adds one line to
:data:`CHECKPOINT_PLANNERS` and, if it is trained by ``pretrain-policy``, one to
:data:`TRAINERS` and its training defaults to :data:`PRETRAINING` (here, not beside the torch
trainer, so that ``--help`` shows them without importing torch).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

from adr1.errors import did_you_mean
from adr1.planning.interface import Planner
from adr1.train.checkpoint import CheckpointError, read_config
from adr1.train.settings import TrainSettings

BUILTIN_PLANNERS: dict[str, str] = {
    "constant-velocity": "adr1.planning.constant_velocity:ConstantVelocityPlanner",
    "rule-based": "adr1.planning.rule_based:RuleBasedPlanner",
}
"""Planners built without weights: name -> class."""
CHECKPOINT_PLANNERS: dict[str, str] = {
    "ego-mlp": "adr1.planning.ego_mlp:EgoMLPPlanner",
    "diffusion-drive": "adr1.planning.diffusion.diffusion_drive:DiffusionDrivePlanner",
    "dit-ddim": "adr1.planning.diffusion.dit:DiTPlanner",
}
"""Trained planner kinds: ``config.json`` ``planner`` value -> class with ``from_checkpoint(folder)``."""
TRAINERS: dict[str, str] = {
    "ego-mlp": "adr1.planning.ego_mlp:train_ego_mlp",
    "diffusion-drive": "adr1.planning.diffusion.train:train_diffusion_drive",
    "dit-ddim": "adr1.planning.diffusion.train:train_dit_ddim",
}
"""``pretrain-policy --planner`` choices -> ``train(store, out_dir, config=None, settings=..., progress=...) -> summary dict``."""

_DIFFUSION_TRAINING = TrainSettings(
    steps=2000,
    batch_size=32,
    lr=1e-3,
    schedule="warmup",
    warmup_steps=50,
    grad_clip=1.0,
    optimizer="adamw",
    weight_decay=1e-4,
    checkpoint_every=200,
)
PRETRAINING: dict[str, dict[str, TrainSettings]] = {
    "ego-mlp": {"tiny": TrainSettings(steps=2000, batch_size=64, lr=1e-3, optimizer="adam", checkpoint_every=200)},
    "diffusion-drive": {"tiny": _DIFFUSION_TRAINING, "paper": replace(_DIFFUSION_TRAINING, batch_size=64, lr=3e-4, checkpoint_every=1000)},
    "dit-ddim": {"tiny": _DIFFUSION_TRAINING, "paper": replace(_DIFFUSION_TRAINING, batch_size=64, lr=2e-4, checkpoint_every=1000)},
}
"""The training defaults of each :data:`TRAINERS` kind per model preset (the ego MLP has only ``tiny``):
Adam at a constant rate for the ego MLP; AdamW with a linear warm-up and clipping for the diffusion planners."""


def pretraining(kind: str, preset: str = "tiny") -> TrainSettings:
    """The training defaults of planner ``kind`` with model preset ``preset`` (:data:`PRETRAINING`)."""
    presets = PRETRAINING.get(kind)
    if presets is None:
        raise ValueError(f"no trainer for planner {kind!r}{did_you_mean(kind, PRETRAINING)}; choose one of {sorted(PRETRAINING)}")
    if preset not in presets:
        raise ValueError(f"planner {kind!r} has no preset {preset!r}{did_you_mean(preset, presets)}; choose one of {sorted(presets)}")
    return presets[preset]


def _resolve(target: str) -> Any:
    module, attribute = target.split(":")
    return getattr(importlib.import_module(module), attribute)


def trainer(kind: str) -> Callable[..., dict[str, Any]]:
    """The training function of a trained planner kind (a key of :data:`TRAINERS`)."""
    if kind not in TRAINERS:
        raise ValueError(f"no trainer for planner {kind!r}{did_you_mean(kind, TRAINERS)}; choose one of {sorted(TRAINERS)}")
    return _resolve(TRAINERS[kind])


def planner_by_name(name_or_checkpoint: str) -> Planner:
    """A planner from a built-in name or from a checkpoint folder."""
    name = str(name_or_checkpoint)
    if name in BUILTIN_PLANNERS:
        return _resolve(BUILTIN_PLANNERS[name])()
    if name in CHECKPOINT_PLANNERS:
        raise ValueError(
            f"planner {name!r} is trained: pass its checkpoint folder instead "
            f"(make one with: adr1 pretrain-policy --planner {name} --data DATASET --out DIR)"
        )
    folder = Path(name)
    if not folder.is_dir():
        known = [*sorted(BUILTIN_PLANNERS), f"a checkpoint folder ({', '.join(sorted(CHECKPOINT_PLANNERS))})"]
        raise ValueError(
            f"unknown planner {name!r}{did_you_mean(name, BUILTIN_PLANNERS)}: not a built-in name and no such folder; use one of {known}"
        )
    kind = read_config(folder)["planner"]
    if kind not in CHECKPOINT_PLANNERS:
        raise CheckpointError(f"{folder / 'config.json'}: key 'planner' is {kind!r}; known kinds: {sorted(CHECKPOINT_PLANNERS)}")
    return _resolve(CHECKPOINT_PLANNERS[kind]).from_checkpoint(folder)
