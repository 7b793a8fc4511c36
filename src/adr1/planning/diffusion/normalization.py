"""The planners' trajectory space: metric anchor-frame poses ↔ normalised diffusion states.

A trajectory is ``float[..., 8, 3]`` rear-axle poses ``(x, y, yaw)`` at 0.5 s .. 4 s in the
anchor frame (metres, radians). Its normalised state has the same shape, ``[..., 8, D]``
with ``D = STATE_DIM = 3``, but row ``m`` holds the coefficients of the m-th *temporal
mode* of x, y and yaw rather than the m-th pose: each coordinate's 8 values, minus the
train split's mean trajectory, are expressed in the principal components of the train
experts' values of that coordinate (an orthonormal 8 x 8 basis per coordinate, modes
ordered by variance), and each coefficient's train range, widened by a margin on both
sides, is mapped to [-1, 1]. Ranges narrower than :data:`MIN_HALF_RANGE` (modes the
experts hardly use: high-frequency wiggles) are widened to it.

Why modes, not poses: unit Gaussian noise in this space is noise with the experts'
temporal correlations — a smooth change of speed or of lateral offset — and a network's
error spread evenly over the coefficients barely touches the jerky modes, whose metric
scale is small. Per-pose noise of the same size would make every sample, and every plan,
fail the comfort checks.
"""

from __future__ import annotations

import torch
from torch import nn

from adr1.data.clip import PLAN_POSES

STATE_DIM = 3
"""D: values per row of a normalised state (one coefficient each of x, y and yaw)."""
MIN_HALF_RANGE = (0.1, 0.1, 0.01)
"""m, m, rad: the smallest half-range of a mode coefficient of x, y and yaw."""


class TrajectoryNormalizer(nn.Module):
    """``state = (modesᵀ (pose - mean) - mid) / half_range`` per coordinate; the buffers travel with the weights.

    Buffers: ``mean`` float[8, 3] (the mean expert trajectory), ``modes`` float[3, 8, 8]
    (``modes[d][:, m]`` the m-th temporal mode of coordinate d, unit length), ``mid`` and
    ``half_range`` float[8, 3] (per mode and coordinate). The identity until :meth:`fit`.
    """

    mean: torch.Tensor
    modes: torch.Tensor
    mid: torch.Tensor
    half_range: torch.Tensor

    def __init__(self) -> None:
        super().__init__()
        self.register_buffer("mean", torch.zeros(PLAN_POSES, STATE_DIM))
        self.register_buffer("modes", torch.eye(PLAN_POSES).repeat(STATE_DIM, 1, 1))
        self.register_buffer("mid", torch.zeros(PLAN_POSES, STATE_DIM))
        self.register_buffer("half_range", torch.ones(PLAN_POSES, STATE_DIM))

    @torch.no_grad()
    def fit(self, trajectories: torch.Tensor, margin: float) -> None:
        """Fit to expert trajectories float[N, 8, 3]; each coefficient range is widened by ``margin`` x itself per side."""
        if trajectories.ndim != 3 or tuple(trajectories.shape[1:]) != (PLAN_POSES, STATE_DIM) or trajectories.shape[0] < 1:
            raise ValueError(f"TrajectoryNormalizer.fit: expected float[N >= 1, {PLAN_POSES}, {STATE_DIM}], got {list(trajectories.shape)}")
        traj = trajectories.double()
        mean = traj.mean(0)
        centred = traj - mean
        modes = torch.empty(STATE_DIM, PLAN_POSES, PLAN_POSES, dtype=torch.float64)
        for d in range(STATE_DIM):
            values, vectors = torch.linalg.eigh(centred[:, :, d].T @ centred[:, :, d])
            vectors = vectors[:, values.argsort(descending=True, stable=True)]
            # eigh's signs are arbitrary: make each mode's largest entry positive.
            sign = vectors.gather(0, vectors.abs().argmax(0, keepdim=True)).sign()
            modes[d] = vectors * torch.where(sign == 0, 1.0, sign)
        coeff = torch.einsum("npd,dpm->nmd", centred, modes)
        low, high = coeff.amin(0), coeff.amax(0)
        floor = torch.tensor(MIN_HALF_RANGE, dtype=torch.float64)
        self.mean.copy_(mean)
        self.modes.copy_(modes)
        self.mid.copy_((low + high) / 2)
        self.half_range.copy_(torch.maximum((high - low) / 2 * (1 + 2 * margin), floor))

    def encode(self, trajectories: torch.Tensor) -> torch.Tensor:
        """Metric poses float[..., 8, 3] → normalised states float[..., 8, 3]."""
        coeff = torch.einsum("...pd,dpm->...md", trajectories - self.mean, self.modes)
        return (coeff - self.mid) / self.half_range

    def decode(self, states: torch.Tensor) -> torch.Tensor:
        """Normalised states float[..., 8, 3] → metric poses (m, m, rad)."""
        return torch.einsum("...md,dpm->...pd", states * self.half_range + self.mid, self.modes) + self.mean
