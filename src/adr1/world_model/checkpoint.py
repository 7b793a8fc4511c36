"""Loading the Impartial World Model's checkpoints (safetensors + JSON, the format of :mod:`adr1.train.checkpoint`).

:func:`~adr1.world_model.train_world_model.train_world_model` writes them through
:func:`adr1.train.loop.fit`. ``config.json`` holds ``world_model: "iwm"``, the step, the
forecaster and tokenizer configs, the training settings and the data it was trained on. The
``model`` file holds every weight of tokenizer and forecaster (``tokenizer.*``,
``forecaster.*``), so the folder alone is a usable world model; the ``train_state`` file holds
the AdamW moments and the torch RNG state.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import torch

from adr1.train.checkpoint import CONFIG_FILE, CheckpointError, load_model, read_config
from adr1.world_model.iwm import ImpartialWorldModel
from adr1.world_model.presets import ForecasterConfig, TokenizerConfig
from adr1.world_model.tokenizer import SceneTokenizer

KIND_KEY = "world_model"
KIND = "iwm"
LEGACY_FORECASTER = {"frame": "anchor", "prior": "none"}
"""What a forecaster config written before these fields existed (issue 13) was: anchor frame, no prior."""


class WorldModelCheckpointError(CheckpointError):
    """A world-model checkpoint is unreadable, of another kind, or belongs to other settings."""


def read_iwm_config(folder: str | os.PathLike[str]) -> dict[str, Any]:
    """The checkpoint's ``config.json``, checked to be an IWM checkpoint."""
    try:
        config = read_config(folder, kind_key=KIND_KEY)
    except CheckpointError as err:
        raise WorldModelCheckpointError(str(err)) from None
    if config[KIND_KEY] != KIND:
        raise WorldModelCheckpointError(f"{Path(folder) / CONFIG_FILE}: key {KIND_KEY!r} is {config[KIND_KEY]!r}, expected {KIND!r}")
    for key in ("forecaster", "tokenizer"):
        if not isinstance(config.get(key), dict):
            raise WorldModelCheckpointError(f"{Path(folder) / CONFIG_FILE}: missing object field {key!r}")
    return config


def load_iwm(folder: str | os.PathLike[str], device: str | torch.device = "cpu", name: str | None = None) -> ImpartialWorldModel:
    """The world model saved in ``folder``, in eval mode on ``device``; ``name`` defaults to the folder's name."""
    folder = Path(folder)
    config = read_iwm_config(folder)
    where = folder / CONFIG_FILE
    try:
        tokenizer_config = TokenizerConfig.from_dict(config["tokenizer"], where=f"{where}: field 'tokenizer'")
        forecaster_config = ForecasterConfig.from_dict({**LEGACY_FORECASTER, **config["forecaster"]}, where=f"{where}: field 'forecaster'")
    except ValueError as err:
        raise WorldModelCheckpointError(str(err)) from None
    name = name or folder.resolve().name
    try:
        model = load_model(folder, config, lambda: ImpartialWorldModel(SceneTokenizer(tokenizer_config), forecaster_config, name=name))
    except CheckpointError as err:
        raise WorldModelCheckpointError(str(err)) from None
    return model.to(device).eval()


def checkpoint_loader(path: Path) -> ImpartialWorldModel | None:
    """:func:`load_iwm` for a folder whose ``config.json`` says ``world_model: "iwm"``; ``None`` for anything else."""
    if not (path.is_dir() and (path / CONFIG_FILE).is_file()):
        return None
    try:
        kind = read_config(path, kind_key=KIND_KEY)[KIND_KEY]
    except CheckpointError:
        return None
    return load_iwm(path) if kind == KIND else None
