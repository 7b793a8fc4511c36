"""Planner checkpoints: a folder of safetensors weights plus a JSON config, never a pickle.

Layout::

    config.json              {"planner": kind, "format": 1, "step": N, ...planner-specific keys}
    model.safetensors        the weights (metadata: {"step": N})
    train_state.safetensors  optimiser moments, RNG states, loss history (metadata: {"step": N})

Every file is written atomically; ``config.json`` last. A reader checks that the step in
the config matches the step recorded inside each safetensors file, so a run interrupted
between two writes is reported instead of silently mixing two steps.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from adr1.data.npz import atomic_write_bytes

CHECKPOINT_FORMAT = 1
CONFIG_FILE = "config.json"
MODEL_FILE = "model.safetensors"
TRAIN_STATE_FILE = "train_state.safetensors"


class CheckpointError(ValueError):
    """A checkpoint folder is missing a file, malformed or inconsistent; the message names the file."""


def read_config(folder: str | os.PathLike[str]) -> dict[str, Any]:
    """The checkpoint's ``config.json`` (checked for ``planner``, ``format`` and ``step``)."""
    path = Path(folder) / CONFIG_FILE
    if not path.is_file():
        raise FileNotFoundError(2, "not a planner checkpoint (no config.json)", str(path))
    try:
        config = json.loads(path.read_text(encoding="utf-8"))
    except (ValueError, UnicodeDecodeError) as err:
        raise CheckpointError(f"{path}: not valid JSON: {err}") from None
    if not isinstance(config, dict):
        raise CheckpointError(f"{path}: expected a JSON object")
    for key, kind in (("planner", str), ("format", int), ("step", int)):
        if not isinstance(config.get(key), kind):
            raise CheckpointError(f"{path}: key {key!r} must be a {kind.__name__}, got {config.get(key)!r}")
    if config["format"] != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{path}: unknown checkpoint format {config['format']} (this adr1 reads {CHECKPOINT_FORMAT})")
    return config


def save_checkpoint(folder: str | os.PathLike[str], config: dict[str, Any], weights: dict[str, Any],
                    train_state: dict[str, Any] | None = None) -> Path:
    """Write a checkpoint of ``config`` (must hold ``planner`` and ``step``) and torch tensors; returns the folder."""
    from safetensors.torch import save

    folder = Path(folder)
    step = int(config["step"])
    meta = {"step": str(step), "planner": str(config["planner"])}
    atomic_write_bytes(folder / MODEL_FILE, save({k: v.contiguous() for k, v in weights.items()}, metadata=meta))
    if train_state is not None:
        atomic_write_bytes(folder / TRAIN_STATE_FILE, save({k: v.contiguous() for k, v in train_state.items()}, metadata=meta))
    body = {**config, "format": CHECKPOINT_FORMAT}
    atomic_write_bytes(folder / CONFIG_FILE, (json.dumps(body, indent=2, sort_keys=True, allow_nan=False) + "\n").encode("utf-8"))
    return folder


def load_tensors(folder: str | os.PathLike[str], name: str, step: int) -> dict[str, Any]:
    """The tensors of ``name`` (``MODEL_FILE`` or ``TRAIN_STATE_FILE``), checked to be from ``step``."""
    from safetensors import SafetensorError, safe_open

    path = Path(folder) / name
    if not path.is_file():
        raise FileNotFoundError(2, "checkpoint file missing", str(path))
    try:
        with safe_open(str(path), framework="pt") as f:
            meta = f.metadata() or {}
            tensors = {k: f.get_tensor(k) for k in f.keys()}
    except (SafetensorError, OSError, ValueError) as err:
        raise CheckpointError(f"{path}: not a readable safetensors file: {err}") from None
    if meta.get("step") != str(step):
        raise CheckpointError(f"{path}: holds step {meta.get('step')!r} but {CONFIG_FILE} says step {step}; "
                              "the checkpoint was interrupted mid-write — rerun training to rewrite it")
    return tensors
