"""A ``torch.utils.data.Dataset`` over the clips of a :class:`DatasetStore`.

Each item is a dict of tensors in the clip's anchor frame (metres, radians, m/s):

==================  ===========================  =================================================
key                 tensor                       meaning
==================  ===========================  =================================================
``semantics``       uint8[T, X, Y, Z]            class ids (``.long()`` them for a loss)
``ego``             bool[T, X, Y, Z]             ego body
``valid``           bool[T, X, Y, Z]             voxels observed
``instances``       int32[T, X, Y, Z]            agent ids, 0 = none
``ego_poses``       float32[T, 3]                rear-axle (x, y, yaw)
``ego_speed``       float32[T]                   m/s
``ego_accel``       float32[T]                   m/s^2 along the heading
``command``         int64[]                      index into ``COMMANDS``
``failure``         int64[]                      index into ``FAILURE_TYPES`` (0 = none)
``failure_frame``   int64[]                      first failing frame, -1 for a safe clip
``failure_target``  float32[2]                   failure target (x, y), zeros for a safe clip
``history``         int64[]                      H
``speed_limit``     float32[]                    m/s
``route``           float32[N, 2]                centreline polyline (N varies)
``agents``          dict of AgentTable columns   ``frame`` int32[M], ``id`` int32[M], ``cls``
                                                 uint8[M], ``center`` / ``size`` float32[M, 3],
                                                 ``yaw`` float32[M], ``velocity`` float32[M, 2]
``id``              str                          clip id
==================  ===========================  =================================================

``route`` and ``agents`` have a length per clip, so batch with :func:`collate`.
"""

from __future__ import annotations

import os
from typing import Any

import torch
from torch.utils.data import Dataset

from adr1.data.clip import COMMANDS, FAILURE_TYPES, AgentTable, Clip
from adr1.data.store import DatasetStore

VARIABLE_LENGTH_KEYS: tuple[str, ...] = ("route", "agents", "id")
"""Item keys :func:`collate` keeps as per-clip lists instead of stacking."""


def clip_tensors(clip: Clip) -> dict[str, Any]:
    """The item dict (see the module docstring) of one clip; arrays are shared, not copied."""
    failure = clip.failure
    return {
        "semantics": torch.from_numpy(clip.semantics),
        "ego": torch.from_numpy(clip.ego),
        "valid": torch.from_numpy(clip.valid),
        "instances": torch.from_numpy(clip.instances),
        "ego_poses": torch.from_numpy(clip.ego_poses),
        "ego_speed": torch.from_numpy(clip.ego_speed),
        "ego_accel": torch.from_numpy(clip.ego_accel),
        "command": torch.tensor(COMMANDS.index(clip.command), dtype=torch.int64),
        "failure": torch.tensor(FAILURE_TYPES.index(clip.failure_type), dtype=torch.int64),
        "failure_frame": torch.tensor(-1 if failure is None else int(failure.frame), dtype=torch.int64),
        "failure_target": torch.tensor((0.0, 0.0) if failure is None else failure.target, dtype=torch.float32),
        "history": torch.tensor(int(clip.history), dtype=torch.int64),
        "speed_limit": torch.tensor(float(clip.speed_limit), dtype=torch.float32),
        "route": torch.from_numpy(clip.route),
        "agents": {f: torch.from_numpy(getattr(clip.agents, f)) for f in AgentTable.FIELDS},
        "id": clip.id,
    }


def collate(items: list[dict[str, Any]]) -> dict[str, Any]:
    """Batch items: fixed-shape tensors are stacked on a new leading axis B; ``route``,
    ``agents`` and ``id`` become lists of length B. All clips of a batch must share T and grid.
    """
    batch: dict[str, Any] = {}
    for key in items[0]:
        values = [item[key] for item in items]
        batch[key] = values if key in VARIABLE_LENGTH_KEYS else torch.stack(values)
    return batch


class ClipDataset(Dataset):
    """The clips of a store, optionally only one split and / or one failure type.

    ``store`` is a :class:`DatasetStore` or the path of one. Scenario items contribute their
    clip. Items are read from disk on each access (safe with ``DataLoader`` workers).
    """

    def __init__(self, store: DatasetStore | str | os.PathLike[str], split: str | None = None, failure: str | None = None) -> None:
        self.store = store if isinstance(store, DatasetStore) else DatasetStore.open(store)
        self.ids: list[str] = [e["id"] for e in self.store.entries(split=split, failure=failure)]

    def __len__(self) -> int:
        return len(self.ids)

    def __getitem__(self, index: int) -> dict[str, Any]:
        return clip_tensors(self.store.load_clip(self.ids[index]))
