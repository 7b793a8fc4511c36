"""What both planners read of an observation: BEV tokens, a BEV feature map and one condition vector.

The BEV encoder first turns the class ids into a class-and-height histogram per
``patch_size`` x ``patch_size`` patch of columns: channel ``c·Z + z`` is the fraction of the
patch's voxels at height index z that hold class c (the one-hot class embedding with
height folded into channels, average-pooled over the patch — computed by counting, so no
per-voxel tensor is ever stored for the backward pass). A 1x1 conv to ``encoder_widths[0]``
is then the patch embedding; each further width is a stride-2 3x3 conv stage, and a 1x1
conv maps to ``d_model``. The result is a feature map ``[B, d, h, w]`` over (x, y) of the
anchor grid and, with a learnt position embedding, ``N = h·w`` context tokens (13 x 13 = 169
on the tiny grid with the tiny preset), row-major over (x, y).

The condition vector adds an MLP of the scaled ego status, an embedding of the command and
a projection of the mean BEV token.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import pairwise

import torch
import torch.nn.functional as F
from torch import nn

from adr1.data.clip import COMMANDS
from adr1.occupancy.classes import NUM_CLASSES
from adr1.planning.diffusion.config import DiffusionConfig
from adr1.planning.observation import EGO_STATUS_SIZE, Observation


def token_grid(config: DiffusionConfig) -> tuple[int, int]:
    """``(h, w)``: the BEV token grid (the patch grid, halved per further stage, rounding up)."""
    h, w = (s // config.patch_size for s in config.grid.bev_shape)
    for _ in config.encoder_widths[1:]:
        h, w = (h + 1) // 2, (w + 1) // 2
    return h, w


def token_centers(config: DiffusionConfig, axis: int) -> tuple[float, float]:
    """Metric coordinate (m) along ``axis`` (0 = x, 1 = y) of the first and the last token's centre.

    A stride-2 3x3 conv with padding 1 centres output cell i on input cell 2i, so token i
    sits on patch ``2**S · i`` for S further stages, whose centre is ``range_min + (2**S · i + 0.5) · patch · voxel``.
    """
    cell = config.patch_size * config.grid.voxel[axis]
    stride = 2 ** (len(config.encoder_widths) - 1)
    last = token_grid(config)[axis] - 1
    low = config.grid.range_min[axis]
    return low + 0.5 * cell, low + (stride * last + 0.5) * cell


def class_histogram(occupancy: torch.Tensor, patch: int) -> torch.Tensor:
    """float[B, C·Z, X/patch, Y/patch]: per patch, the fraction of voxels at each height holding each class (channel c·Z + z)."""
    b, x, y, z = occupancy.shape
    h, w = x // patch, y // patch
    dev = occupancy.device
    cell = (torch.arange(x, device=dev) // patch)[:, None] * w + (torch.arange(y, device=dev) // patch)[None, :]
    column = torch.arange(b, device=dev)[:, None, None] * (h * w) + cell
    index = ((column[..., None] * z + torch.arange(z, device=dev)) * NUM_CLASSES + occupancy).reshape(-1)
    counts = torch.bincount(index, minlength=b * h * w * z * NUM_CLASSES).view(b, h, w, z, NUM_CLASSES)
    return counts.permute(0, 4, 3, 1, 2).reshape(b, NUM_CLASSES * z, h, w).float() / (patch * patch)


@dataclass(frozen=True)
class Context:
    """B observations as the trajectory networks read them.

    ``tokens`` float[B, N, d] BEV tokens; ``features`` float[B, d, h, w] the BEV feature map
    they were flattened from (before the position embedding); ``cond`` float[B, d].
    """

    tokens: torch.Tensor
    features: torch.Tensor
    cond: torch.Tensor


class BEVEncoder(nn.Module):
    """Occupancy int64[B, X, Y, Z] → ``(feature map float[B, d, h, w], tokens float[B, N, d])`` (module docstring)."""

    def __init__(self, config: DiffusionConfig) -> None:
        super().__init__()
        self.patch = config.patch_size
        widths = config.encoder_widths
        layers: list[nn.Module] = [nn.Conv2d(NUM_CLASSES * config.grid.shape[2], widths[0], 1), nn.GroupNorm(8, widths[0]), nn.SiLU()]
        for previous, width in pairwise(widths):
            layers += [nn.Conv2d(previous, width, 3, stride=2, padding=1), nn.GroupNorm(8, width), nn.SiLU()]
        layers.append(nn.Conv2d(widths[-1], config.d_model, 1))
        self.convs = nn.Sequential(*layers)
        h, w = token_grid(config)
        self.position = nn.Parameter(torch.randn(h * w, config.d_model) * 0.02)

    def forward(self, occupancy: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        features = self.convs(class_histogram(occupancy, self.patch))
        return features, features.flatten(2).transpose(1, 2) + self.position


class ContextEncoder(nn.Module):
    """Observation → :class:`Context`: BEV features and tokens, and ego status + command + pooled BEV as one vector."""

    def __init__(self, config: DiffusionConfig) -> None:
        super().__init__()
        d = config.d_model
        self.bev = BEVEncoder(config)
        self.ego = nn.Sequential(nn.Linear(EGO_STATUS_SIZE, d), nn.SiLU(), nn.Linear(d, d))
        self.command = nn.Embedding(len(COMMANDS), d)
        self.pool = nn.Linear(d, d)

    def forward(self, obs: Observation) -> Context:
        features, tokens = self.bev(obs.occupancy)
        cond = self.ego(obs.ego_status) + self.command(obs.command) + self.pool(tokens.mean(1))
        return Context(tokens, features, cond)


def sample_points(features: torch.Tensor, xy: torch.Tensor, config: DiffusionConfig) -> torch.Tensor:
    """float[B, R, P, d]: the feature map [B, d, h, w] bilinearly read at metric points xy float[B, R, P, 2] (anchor frame).

    Points between the first and last token centres interpolate; points beyond read zeros
    (as DiffusionDrive's deformable attention reads nothing off the map).
    """
    b, r, p, _ = xy.shape
    normalised = []
    for axis in (0, 1):
        first, last = token_centers(config, axis)
        normalised.append(2 * (xy[..., axis] - first) / (last - first) - 1)
    # grid_sample's last grid axis is (width, height) = (y, x) of a [B, d, X', Y'] map.
    grid = torch.stack([normalised[1], normalised[0]], dim=-1).reshape(b, r * p, 1, 2)
    out = F.grid_sample(features, grid, mode="bilinear", padding_mode="zeros", align_corners=True)
    return out.view(b, -1, r, p).permute(0, 2, 3, 1)
