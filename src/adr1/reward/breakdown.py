"""The result of one batched reward call: per-rollout components, total, per-frame detail."""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from adr1.reward.config import COMPONENTS, GROUPS, RewardConfig

FRAME_DETAIL: tuple[str, ...] = (
    "collision_frames",
    "offroad_frames",
    "clearance_frames",
    "stability_frames",
    "collision_hits",
    "footprint_columns",
)
"""Per-frame arrays [G, F] kept for logging."""


@dataclass(frozen=True)
class RewardBreakdown:
    """Reward of G rollouts of F future frames.

    ``collision``, ``offroad``, ``clearance``, ``stability``, ``progress``, ``velocity``:
    float64[G] non-negative magnitudes (the first four summed over frames). ``total``
    float64[G]: the weighted sum with the config's effective weights (disabled components
    count 0). ``safety_penalty`` float64[G] >= 0: ``|w_coll| collision + |w_off| offroad +
    |w_clr| clearance`` with the configured weights, whether or not they are disabled (the
    risk score RFB ranks clips by). ``*_frames`` float64[G, F]: the per-frame terms that
    sum to the first four; ``collision_hits`` int64[G, F]: obstacle components touching the
    ego box per frame; ``footprint_columns`` int64[G, F]: footprint columns inside the grid
    (0: the pose is off the grid and its frame's safety terms are 0, nothing being known).
    """

    collision: np.ndarray
    offroad: np.ndarray
    clearance: np.ndarray
    stability: np.ndarray
    progress: np.ndarray
    velocity: np.ndarray
    total: np.ndarray
    safety_penalty: np.ndarray
    collision_frames: np.ndarray
    offroad_frames: np.ndarray
    clearance_frames: np.ndarray
    stability_frames: np.ndarray
    collision_hits: np.ndarray
    footprint_columns: np.ndarray

    @classmethod
    def assemble(cls, frames: dict[str, np.ndarray], progress: np.ndarray, velocity: np.ndarray, config: RewardConfig) -> RewardBreakdown:
        """Sum the per-frame terms over frames and weight everything with ``config``.

        ``frames`` holds the four ``*_frames`` arrays float64[G, F], ``collision_hits`` and ``footprint_columns``.
        """
        values = {name: frames[f"{name}_frames"].sum(axis=1) for name in ("collision", "offroad", "clearance", "stability")}
        values["progress"] = np.asarray(progress, dtype=np.float64)
        values["velocity"] = np.asarray(velocity, dtype=np.float64)
        weights = config.effective_weights
        total = sum(weights[name] * values[name] for name in COMPONENTS)
        raw = config.weights
        safety = sum(abs(raw[name]) * values[name] for name in GROUPS["safety"])
        return cls(
            **values,
            total=np.asarray(total, dtype=np.float64),
            safety_penalty=np.asarray(safety, dtype=np.float64),
            **{name: frames[name] for name in FRAME_DETAIL},
        )

    def __len__(self) -> int:
        return int(self.total.shape[0])

    def as_dict(self) -> dict[str, np.ndarray]:
        """Every array by name: the six components, ``total``, ``safety_penalty`` and the per-frame detail."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    def mean(self) -> dict[str, float]:
        """Mean over the G rollouts of each component, the total and the safety penalty (for logging)."""
        return {name: float(getattr(self, name).mean()) for name in (*COMPONENTS, "total", "safety_penalty")}
