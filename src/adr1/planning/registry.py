"""Planners by name or checkpoint folder, and the trainers of ``adr1 pretrain-policy``.

Built-in planners need no weights (``constant-velocity``, ``rule-based``). A trained
planner is named by its checkpoint folder, whose ``config.json`` key ``planner`` says
which class loads it. Entries are ``"module:attribute"`` strings so that torch is only
imported when a learned planner is actually used; a new planner kind adds one line to
:data:`CHECKPOINT_PLANNERS` and, if it is trained by ``pretrain-policy``, one to
:data:`TRAINERS`.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from pathlib import Path
from typing import Any

from adr1.planning.interface import Planner
from adr1.train.checkpoint import CheckpointError, read_config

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
"""``pretrain-policy --planner`` choices -> ``train(store, out_dir, steps, seed, progress=...) -> summary dict``."""


def _resolve(target: str) -> Any:
    module, attribute = target.split(":")
    return getattr(importlib.import_module(module), attribute)


def trainer(kind: str) -> Callable[..., dict[str, Any]]:
    """The training function of a trained planner kind (a key of :data:`TRAINERS`)."""
    if kind not in TRAINERS:
        raise ValueError(f"no trainer for planner {kind!r}; choose one of {sorted(TRAINERS)}")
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
        raise ValueError(f"unknown planner {name!r}: not a built-in name and no such folder; use one of {known}")
    kind = read_config(folder)["planner"]
    if kind not in CHECKPOINT_PLANNERS:
        raise CheckpointError(f"{folder / 'config.json'}: key 'planner' is {kind!r}; known kinds: {sorted(CHECKPOINT_PLANNERS)}")
    return _resolve(CHECKPOINT_PLANNERS[kind]).from_checkpoint(folder)
