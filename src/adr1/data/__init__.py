"""The data model and its storage.

:class:`Clip` / :class:`Scenario` (in a clip's anchor frame: x forward, y left, z up,
metres, radians), their validation, their pickle-free ``.npz`` files, the
:class:`DatasetStore` folder format and a PyTorch dataset over a store (Occ3D-nuScenes
reading and writing is :mod:`adr1.occ3d`). The PyTorch names (``ClipDataset``, ``clip_tensors``,
``collate``) are imported on first use, so ``import adr1.data`` does not load torch.
"""

import importlib
from typing import Any

from adr1.data.clip import (
    COMMAND_LATERAL_THRESHOLD_M,
    COMMANDS,
    FAILURE_TYPES,
    FRAME_DT,
    FUTURE,
    HISTORY,
    PLAN_POSES,
    SIM_DT,
    AgentTable,
    Clip,
    Failure,
    FailureType,
    Scenario,
    driving_command,
)
from adr1.data.clip_io import CLIP_SCHEMA_VERSION, load_clip, load_scenario, save_clip, save_scenario
from adr1.data.store import SPLITS, STORE_SCHEMA_VERSION, DatasetStore, StoreError, write_item
from adr1.data.validation import (
    SCENARIO_FUTURE_STEPS,
    ClipValidationError,
    validate_agent_table,
    validate_clip,
    validate_scenario,
)
from adr1.io.npz import ClipFileError

_TORCH_NAMES = ("ClipDataset", "clip_tensors", "collate")


def __getattr__(name: str) -> Any:
    """Import the PyTorch dataset names from :mod:`adr1.data.torch_dataset` on first use."""
    if name in _TORCH_NAMES:
        return getattr(importlib.import_module("adr1.data.torch_dataset"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "COMMAND_LATERAL_THRESHOLD_M",
    "COMMANDS",
    "FAILURE_TYPES",
    "FRAME_DT",
    "FUTURE",
    "HISTORY",
    "PLAN_POSES",
    "SIM_DT",
    "AgentTable",
    "Clip",
    "Failure",
    "FailureType",
    "Scenario",
    "driving_command",
    "CLIP_SCHEMA_VERSION",
    "load_clip",
    "load_scenario",
    "save_clip",
    "save_scenario",
    "ClipFileError",
    "SPLITS",
    "STORE_SCHEMA_VERSION",
    "DatasetStore",
    "StoreError",
    "write_item",
    "ClipDataset",
    "clip_tensors",
    "collate",
    "SCENARIO_FUTURE_STEPS",
    "ClipValidationError",
    "validate_agent_table",
    "validate_clip",
    "validate_scenario",
]
