"""The result of one batched reward call: per-rollout components, total, per-frame detail."""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from adr1.reward.config import COMPONENTS, RISK_COMPONENTS, RewardConfig

FRAME_DETAIL: tuple[str, ...] = (
    "collision_frames",
    "offroad_frames",
    "clearance_frames",
    "stability_frames",
    "ttc_frames",
    "collision_hits",
    "footprint_columns",
    "ego_fallback",
)
"""Per-frame arrays [G, F] kept for logging."""


@dataclass(frozen=True)
class RewardBreakdown:
    """Reward of G rollouts of F future frames.

    ``collision``, ``offroad``, ``clearance``, ``stability``, ``ttc``, ``comfort``, ``progress``,
    ``velocity``: float64[G] non-negative magnitudes (the first four summed over frames; ``ttc``
    1 when any frame's projection meets an obstacle, ``comfort`` 1 when the plan fails a
    comfort check, as measured by the caller). ``total`` float64[G]: the config's aggregation
    (weighted sum, or gated) with its effective weights (disabled components count 0).
    ``safety_penalty`` float64[G] >= 0: ``|w_coll| collision + |w_off| offroad + |w_clr|
    clearance`` with the configured weights, whether or not they are disabled (the risk score
    RFB ranks clips by). ``*_frames`` float64[G, F]: the per-frame terms that sum to the first
    four (``ttc_frames``: 1 where the frame flags); ``collision_hits`` int64[G, F]: obstacle components touching the
    ego box per frame; ``footprint_columns`` int64[G, F]: footprint columns inside the grid
    (0: the pose is off the grid and its frame's safety terms are 0, nothing being known);
    ``ego_fallback`` bool[G, F]: an imagined ego was given but is empty in that frame, so its
    collision and off-road terms read the commanded box (:mod:`adr1.reward.imagined`).
    """

    collision: np.ndarray
    offroad: np.ndarray
    clearance: np.ndarray
    stability: np.ndarray
    ttc: np.ndarray
    comfort: np.ndarray
    progress: np.ndarray
    velocity: np.ndarray
    total: np.ndarray
    safety_penalty: np.ndarray
    collision_frames: np.ndarray
    offroad_frames: np.ndarray
    clearance_frames: np.ndarray
    stability_frames: np.ndarray
    ttc_frames: np.ndarray
    collision_hits: np.ndarray
    footprint_columns: np.ndarray
    ego_fallback: np.ndarray

    @classmethod
    def assemble(
        cls, frames: dict[str, np.ndarray], comfort: np.ndarray, progress: np.ndarray, velocity: np.ndarray, config: RewardConfig
    ) -> RewardBreakdown:
        """Sum the per-frame terms over frames (``ttc``: their maximum) and aggregate everything with ``config``.

        ``frames`` holds the five ``*_frames`` arrays float64[G, F], ``collision_hits``, ``footprint_columns`` and
        optionally ``ego_fallback`` (absent: no imagined ego was read, all false); ``comfort``, ``progress``, ``velocity``
        are float64[G].
        """
        frames = {"ego_fallback": np.zeros(frames["collision_frames"].shape, dtype=bool), **frames}
        values = {name: frames[f"{name}_frames"].sum(axis=1) for name in ("collision", "offroad", "clearance", "stability")}
        values["ttc"] = frames["ttc_frames"].max(axis=1)
        values["comfort"] = np.asarray(comfort, dtype=np.float64)
        values["progress"] = np.asarray(progress, dtype=np.float64)
        values["velocity"] = np.asarray(velocity, dtype=np.float64)
        total = aggregate(values, config)
        raw = config.weights
        safety = sum(abs(raw[name]) * values[name] for name in RISK_COMPONENTS)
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


GATES: tuple[str, ...] = ("collision", "offroad")
"""Components that zero the task part of a ``gated`` total, as NC and DAC multiply the PDM score."""
TASK_TERMS: tuple[str, ...] = ("ttc", "comfort", "progress", "velocity")
"""Components averaged into the task part of a ``gated`` total (penalties enter as ``1 - penalty``)."""


def aggregate(values: dict[str, np.ndarray], config: RewardConfig) -> np.ndarray:
    """float64[G]: the total of the components ``values`` (float64[G] each) by ``config.aggregation``, effective weights."""
    weights = config.effective_weights
    if config.aggregation == "sum":
        return np.asarray(sum(weights[name] * values[name] for name in COMPONENTS), dtype=np.float64)
    gate = np.ones_like(values["progress"])
    for name in GATES:
        if weights[name] != 0:
            gate = gate * (values[name] == 0)
    task = sum(abs(weights[n]) * (1.0 - values[n] if weights[n] < 0 else values[n]) for n in TASK_TERMS)
    norm = sum(abs(weights[n]) for n in TASK_TERMS)
    rest = sum(weights[n] * values[n] for n in COMPONENTS if n not in GATES and n not in TASK_TERMS)
    return np.asarray(gate * (task / norm if norm > 0 else 0.0) + rest, dtype=np.float64)
