"""What a learned planner reads for B inputs, as torch tensors on one device.

An :class:`Observation` holds what a perfect-perception stack gives the planner at the
current time t: the world's occupancy class ids at t on the anchor
grid, the ego status, and the driving command. The ego status is, per row,
``[speed / SPEED_SCALE, accel / ACCEL_SCALE, x_0 / POSITION_SCALE, y_0 / POSITION_SCALE,
yaw_0 / YAW_SCALE, ..., yaw_{H-1} / YAW_SCALE]``: the speed (m/s) and acceleration (m/s²)
along the heading at t and the H history rear-axle poses ``(x, y, yaw)`` in the anchor
frame (m, rad; the last is the origin), each divided by a fixed constant — the same scales
as the ego-status MLP baseline (:class:`~adr1.planning.ego_mlp.EgoMLPConfig` defaults).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from adr1.data.clip import HISTORY
from adr1.occupancy.classes import check_class_ids
from adr1.occupancy.grid import GridSpec
from adr1.planning.interface import PlannerInput

SPEED_SCALE = 10.0
"""m/s: the speed is divided by this."""
ACCEL_SCALE = 2.0
"""m/s²: the acceleration is divided by this."""
POSITION_SCALE = 10.0
"""m: history positions are divided by this."""
YAW_SCALE = 0.5
"""rad: history yaws are divided by this."""
EGO_STATUS_SIZE = 2 + 3 * HISTORY
"""S: speed, acceleration and H = 4 history poses of 3 values."""


@dataclass(frozen=True)
class Observation:
    """B planner inputs as tensors on one device.

    ``occupancy`` int64[B, X, Y, Z] class ids 0..17 at t (anchor frame, ego excluded) on
    ``grid``; ``ego_status`` float32[B, S] the scaled ego status (module docstring);
    ``command`` int64[B] the index in :data:`~adr1.data.clip.COMMANDS` (0 left, 1 straight,
    2 right).
    """

    occupancy: torch.Tensor
    ego_status: torch.Tensor
    command: torch.Tensor
    grid: GridSpec

    def __post_init__(self) -> None:
        b = self.occupancy.shape[0] if self.occupancy.ndim else -1
        if self.occupancy.dtype != torch.int64 or tuple(self.occupancy.shape[1:]) != self.grid.shape or self.occupancy.ndim != 4:
            raise ValueError(
                f"Observation: occupancy must be int64[B, {', '.join(map(str, self.grid.shape))}] on grid "
                f"{self.grid.name!r}, got {self.occupancy.dtype}{list(self.occupancy.shape)}"
            )
        if self.ego_status.dtype != torch.float32 or self.ego_status.ndim != 2 or self.ego_status.shape[0] != b:
            raise ValueError(f"Observation: ego_status must be float32[{b}, S], got {self.ego_status.dtype}{list(self.ego_status.shape)}")
        if self.command.dtype != torch.int64 or tuple(self.command.shape) != (b,):
            raise ValueError(f"Observation: command must be int64[{b}], got {self.command.dtype}{list(self.command.shape)}")
        devices = {self.occupancy.device, self.ego_status.device, self.command.device}
        if len(devices) != 1:
            raise ValueError(f"Observation: tensors must share one device, got {sorted(map(str, devices))}")

    def __len__(self) -> int:
        return int(self.occupancy.shape[0])

    @property
    def device(self) -> torch.device:
        """The device of every tensor."""
        return self.occupancy.device

    def to(self, device: torch.device | str) -> Observation:
        """The same rows on ``device``."""
        return Observation(self.occupancy.to(device), self.ego_status.to(device), self.command.to(device), self.grid)

    def index(self, rows: torch.Tensor | slice) -> Observation:
        """The rows ``rows`` (an index tensor or a slice), in that order."""
        if isinstance(rows, torch.Tensor):
            rows = rows.to(self.device)
        return Observation(self.occupancy[rows], self.ego_status[rows], self.command[rows], self.grid)

    def repeat_interleave(self, n: int) -> Observation:
        """Each row ``n`` times in a row: rows ``0, 0, .., 1, 1, ..`` (B·n rows)."""
        return Observation(
            self.occupancy.repeat_interleave(n, 0), self.ego_status.repeat_interleave(n, 0), self.command.repeat_interleave(n, 0), self.grid
        )


def ego_status(inp: PlannerInput) -> np.ndarray:
    """float32[S]: the scaled ego status of one input (module docstring); errors name the input."""
    hist = np.asarray(inp.history_poses, dtype=np.float64)
    if hist.shape != (HISTORY, 3):
        raise ValueError(f"planner input {inp.id}: field 'history_poses' must be float[{HISTORY}, 3], got shape {hist.shape}")
    values = np.concatenate(
        [[inp.ego_speed / SPEED_SCALE, inp.ego_accel / ACCEL_SCALE], (hist / np.array([POSITION_SCALE, POSITION_SCALE, YAW_SCALE])).ravel()]
    )
    if not np.isfinite(values).all():
        raise ValueError(f"planner input {inp.id}: ego status (ego_speed, ego_accel, history_poses) holds NaN or infinity")
    return values.astype(np.float32)


def occupancy_ids(inp: PlannerInput, grid: GridSpec) -> np.ndarray:
    """uint8[X, Y, Z]: the input's occupancy, checked to lie on ``grid`` and to hold class ids 0..17."""
    grid.require_same(inp.grid, f"planner input {inp.id}")
    occ = np.asarray(inp.occupancy)
    if occ.shape != grid.shape:
        raise ValueError(
            f"planner input {inp.id}: field 'occupancy' must be [{', '.join(map(str, grid.shape))}] on its grid, got shape {occ.shape}"
        )
    check_class_ids(occ, f"planner input {inp.id}: field 'occupancy'")
    return occ.astype(np.uint8, copy=False)


def observations(inputs: Sequence[PlannerInput], device: torch.device | str = "cpu") -> Observation:
    """The :class:`Observation` of ``inputs`` (all on one grid) on ``device``."""
    if not inputs:
        raise ValueError("observations: no planner inputs given")
    grid = inputs[0].grid
    occupancy = np.stack([occupancy_ids(inp, grid) for inp in inputs])
    status = np.stack([ego_status(inp) for inp in inputs])
    command = np.array([inp.command_index for inp in inputs], dtype=np.int64)
    return Observation(
        torch.from_numpy(occupancy).to(device).long(), torch.from_numpy(status).to(device), torch.from_numpy(command).to(device), grid
    )


__all__ = [
    "Observation",
    "observations",
    "ego_status",
    "occupancy_ids",
    "EGO_STATUS_SIZE",
    "SPEED_SCALE",
    "ACCEL_SCALE",
    "POSITION_SCALE",
    "YAW_SCALE",
]
