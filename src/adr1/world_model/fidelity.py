"""The ego-trajectory fidelity loss (paper §3.2): the imagined ego must be where it was commanded.

For each decoded future frame, the predicted ego position is the centroid of the decoded ego
probabilities, and the loss is its squared distance to the commanded ego position:
``L_fid = Σ_k w_k ‖p̂_k − p_k‖²`` with ``w_k = 1/F``. Positions are box centres ``(x, y)`` in
metres in the anchor frame (the pose is the rear axle; the box centre lies
``EgoSpec.rear_axle_to_center`` ahead of it along the heading).
"""

from __future__ import annotations

import torch

from adr1.occupancy.ego import NAVSIM_EGO, EgoSpec
from adr1.occupancy.grid import GridSpec

_EPS = 1e-6


def ego_centroid(ego_logits: torch.Tensor, grid: GridSpec) -> torch.Tensor:
    """float[N, 2]: probability-weighted centroid ``(x, y)`` (m, anchor frame) of decoded ego logits float[N, X, Y, Z].

    Each column weighs ``sigmoid(max_z logit)``, the probability that the ego occupies it; taking
    the column maximum keeps the faint probability of the many empty voxels from pulling the
    centroid toward the grid centre. An all-empty frame gives the grid centre.
    """
    if ego_logits.ndim != 4 or tuple(ego_logits.shape[1:]) != grid.shape:
        raise ValueError(f"ego_centroid: ego logits must be [N, {', '.join(map(str, grid.shape))}], got {list(ego_logits.shape)}")
    p = torch.sigmoid(ego_logits.amax(dim=-1))
    cx = torch.as_tensor(grid.centers(0), dtype=p.dtype, device=p.device)
    cy = torch.as_tensor(grid.centers(1), dtype=p.dtype, device=p.device)
    mass = p.sum(dim=(1, 2)) + _EPS
    x = (p.sum(dim=2) * cx).sum(dim=1) / mass
    y = (p.sum(dim=1) * cy).sum(dim=1) / mass
    return torch.stack([x, y], dim=-1)


def commanded_centers(poses: torch.Tensor, spec: EgoSpec = NAVSIM_EGO) -> torch.Tensor:
    """Box centres float[..., 2] (m) of rear-axle poses float[..., 3] ``(x, y, yaw)``."""
    d = spec.rear_axle_to_center
    return torch.stack([poses[..., 0] + d * torch.cos(poses[..., 2]), poses[..., 1] + d * torch.sin(poses[..., 2])], dim=-1)


def fidelity_loss(ego_logits: torch.Tensor, poses: torch.Tensor, grid: GridSpec, spec: EgoSpec = NAVSIM_EGO) -> torch.Tensor:
    """Mean over N decoded frames of ``‖ego_centroid − commanded centre‖²`` (m²).

    ``ego_logits`` float[N, X, Y, Z] decoded from the forecast, ``poses`` float[N, 3] the
    commanded rear-axle pose of each frame. Averaging over all N = B·F frames of a batch is
    ``Σ_k w_k ‖·‖²`` with ``w_k = 1/F`` averaged over the batch; averaging over a uniformly drawn
    subset of the frames is an unbiased estimate of it.
    """
    if poses.shape != (ego_logits.shape[0], 3):
        raise ValueError(f"fidelity_loss: poses must be [{ego_logits.shape[0]}, 3] (one per decoded frame), got {list(poses.shape)}")
    error = ego_centroid(ego_logits, grid) - commanded_centers(poses.to(ego_logits.dtype), spec)
    return (error ** 2).sum(dim=-1).mean()
