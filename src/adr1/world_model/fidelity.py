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


def ego_centroid(ego_logits: torch.Tensor, grid: GridSpec) -> torch.Tensor:
    """float[N, 2]: the soft centroid ``(x, y)`` (m, anchor frame) of decoded ego logits float[N, X, Y, Z].

    Each BEV column is weighted by the softmax over all columns of its highest ego logit
    (a spatial soft-argmax), so the centroid is that of the columns the decoder calls ego and
    the thousands of confidently empty columns do not pull it toward the grid centre, as a
    sigmoid-weighted mean would; every column still gets a gradient.
    """
    if ego_logits.ndim != 4 or tuple(ego_logits.shape[1:]) != grid.shape:
        raise ValueError(f"ego_centroid: ego logits must be [N, {', '.join(map(str, grid.shape))}], got {list(ego_logits.shape)}")
    weights = torch.softmax(ego_logits.amax(dim=-1).flatten(1), dim=1).view(ego_logits.shape[:3])
    cx = torch.as_tensor(grid.centers(0), dtype=weights.dtype, device=weights.device)
    cy = torch.as_tensor(grid.centers(1), dtype=weights.dtype, device=weights.device)
    return torch.stack([(weights.sum(dim=2) * cx).sum(dim=1), (weights.sum(dim=1) * cy).sum(dim=1)], dim=-1)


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
    return (error**2).sum(dim=-1).mean()
