"""The imitation data of the diffusion planners: every scenario of one split, held in memory.

Occupancy stays uint8 (480 tiny-grid scenarios are 38 MB) and becomes an int64
:class:`~adr1.planning.observation.Observation` one batch at a time.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from tqdm import tqdm

from adr1.data.store import DatasetStore
from adr1.occupancy.grid import GridSpec
from adr1.planning.interface import PlannerInput, check_trajectories
from adr1.planning.observation import EGO_STATUS_SIZE, Observation, ego_status, occupancy_ids


@dataclass(frozen=True)
class ExpertSet:
    """N scenarios: ``occupancy`` uint8[N, X, Y, Z], ``ego_status`` float32[N, S], ``command`` int64[N],
    ``expert`` float32[N, 8, 3] (anchor frame, m, rad), ``ids`` the scenario ids, on ``grid``."""

    ids: list[str]
    occupancy: torch.Tensor
    ego_status: torch.Tensor
    command: torch.Tensor
    expert: torch.Tensor
    grid: GridSpec

    @classmethod
    def load(cls, store: DatasetStore, split: str, progress: bool = True) -> ExpertSet:
        """Every scenario of ``split`` of ``store``; a bad expert trajectory is an error naming its file."""
        entries = [e for e in store.entries(split) if e["kind"] == "scenario"]
        grid = store.grid
        ids, occupancy, status, command, expert = [], [], [], [], []
        for e in tqdm(entries, desc=f"load {split}", unit="scenario", disable=not progress):
            scenario = store.load_scenario(e["id"])
            inp = PlannerInput.from_scenario(scenario)
            ids.append(e["id"])
            occupancy.append(occupancy_ids(inp, grid))
            status.append(ego_status(inp))
            command.append(inp.command_index)
            expert.append(check_trajectories(scenario.expert_trajectory, f"{store.path_of(e['id'])}: field 'expert_trajectory'")[0])
        n = len(ids)
        return cls(
            ids=ids,
            occupancy=torch.from_numpy(np.stack(occupancy) if n else np.zeros((0, *grid.shape), np.uint8)),
            ego_status=torch.from_numpy(np.stack(status) if n else np.zeros((0, EGO_STATUS_SIZE), np.float32)),
            command=torch.tensor(command, dtype=torch.int64),
            expert=torch.from_numpy(np.stack(expert).astype(np.float32) if n else np.zeros((0, 8, 3), np.float32)),
            grid=grid,
        )

    def __len__(self) -> int:
        return len(self.ids)

    def batch(self, rows: torch.Tensor | slice, device: torch.device | str = "cpu") -> tuple[Observation, torch.Tensor]:
        """``(observation, expert float32[B, 8, 3])`` of ``rows`` on ``device``."""
        obs = Observation(
            self.occupancy[rows].to(device).long(), self.ego_status[rows].to(device), self.command[rows].to(device), self.grid
        )
        return obs, self.expert[rows].to(device)
