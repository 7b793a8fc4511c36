"""Trajectory-Aware Gating (TAG, paper §3.2): the commanded path as a gate on the scene features.

The F commanded poses are rasterised into a BEV mask at the tokenizer's latent resolution
(:func:`trajectory_mask`), a small CNN turns it into a gate ``A ∈ [0, 1]^{h'×w'}`` at the
forecaster's token resolution (:class:`TrajectoryAwareGate`), and the forecaster multiplies its
encoded history features by it: ``F_gated = F_scene ⊙ A``.
"""

from __future__ import annotations

import torch
from torch import nn

from adr1.occupancy.ego import NAVSIM_EGO, EgoSpec
from adr1.occupancy.grid import GridSpec


def latent_cell_centers(grid: GridSpec, latent_shape: tuple[int, int]) -> tuple[torch.Tensor, torch.Tensor]:
    """Centres ``(cx, cy)`` float32[h, w] in metres (anchor frame) of the latent cells covering ``grid``'s X-Y extent."""
    axes = []
    for axis, cells in enumerate(latent_shape):
        size = grid.shape[axis] * grid.voxel[axis] / cells
        axes.append(grid.range_min[axis] + (torch.arange(cells, dtype=torch.float32) + 0.5) * size)
    cx, cy = torch.meshgrid(axes[0], axes[1], indexing="ij")
    return cx, cy


def trajectory_mask(poses: torch.Tensor, grid: GridSpec, latent_shape: tuple[int, int], spec: EgoSpec = NAVSIM_EGO) -> torch.Tensor:
    """float32[B, 1, h, w]: 1 on latent cells the ego footprint covers at any of the poses, else 0.

    ``poses`` float[B, F, 3] rear-axle ``(x, y, yaw)`` in the anchor frame (m, rad). A cell
    counts when its centre lies inside a footprint grown by half a cell, so a path narrower
    than a cell still marks the cells it crosses.
    """
    if poses.ndim != 3 or poses.shape[-1] != 3:
        raise ValueError(f"trajectory_mask: poses must be [B, F, 3] (x, y, yaw), got {list(poses.shape)}")
    cx, cy = (c.to(poses.device) for c in latent_cell_centers(grid, latent_shape))
    margin = 0.5 * max(grid.shape[a] * grid.voxel[a] / latent_shape[a] for a in (0, 1))
    x, y, yaw = (poses[..., i, None, None].float() for i in range(3))
    cos, sin = torch.cos(yaw), torch.sin(yaw)
    forward = cos * (cx - x) + sin * (cy - y)
    left = -sin * (cx - x) + cos * (cy - y)
    front = spec.length - spec.rear_axle_to_rear
    inside = (forward >= -spec.rear_axle_to_rear - margin) & (forward <= front + margin) & (left.abs() <= 0.5 * spec.width + margin)
    return inside.any(dim=1, keepdim=True).float()


class TrajectoryAwareGate(nn.Module):
    """Mask float[B, 1, h, w] → gate float[B, 1, ceil(h/stride), ceil(w/stride)] in [0, 1].

    Two 3x3 convolutions (the second with ``stride`` = the forecaster's patch) and a 1x1
    projection, then a sigmoid. The projection's bias starts at +2, so an untrained gate passes
    about 88 % of every feature and training decides what to suppress.
    """

    def __init__(self, channels: int, stride: int) -> None:
        super().__init__()
        self.net = nn.Sequential(
            nn.Conv2d(1, channels, 3, padding=1),
            nn.SiLU(),
            nn.Conv2d(channels, channels, 3, stride=stride, padding=1),
            nn.SiLU(),
            nn.Conv2d(channels, 1, 1),
        )
        head = self.net[-1]
        assert isinstance(head, nn.Conv2d) and head.bias is not None
        nn.init.constant_(head.bias, 2.0)

    def forward(self, mask: torch.Tensor) -> torch.Tensor:
        return torch.sigmoid(self.net(mask))
