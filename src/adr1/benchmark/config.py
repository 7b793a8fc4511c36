"""The benchmark's settings: margins, forecasting horizons, the risk threshold, the reward."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from adr1.config import Config, ConfigError, choices
from adr1.data.clip import FRAME_DT
from adr1.occupancy.frames import FRAMES, check_frame
from adr1.reward import EGO_SOURCES, RewardConfig

DEFAULT_RISK_THRESHOLD = 1.0
"""Safety penalty above which a clip counts as flagged: one whole frame with 10 % of the
footprint off-road, or a twentieth of one collision (default reward weights)."""


@dataclass(frozen=True)
class RFBConfig(Config):
    """How RFB measures (lengths in metres, times in seconds); see docs/benchmark.md."""

    crit_margin_m: float = 1.0
    """m: how far V_crit reaches beyond the swept ego footprint."""
    daf_margin_m: float = 1.0
    """m: how far an agent's box is grown to collect its predicted voxels (DAF)."""
    horizons_s: tuple[float, ...] = (1.0, 2.0, 3.0)
    """s after t at which the 4D-forecasting numbers are reported (each a multiple of the 0.5 s frame time)."""
    risk_threshold: float = DEFAULT_RISK_THRESHOLD
    """A clip is flagged when the reward's safety penalty on the imagined future exceeds this."""
    reward: RewardConfig = field(default_factory=lambda: RewardConfig(contact_margin=0.0))
    """The reward whose safety penalty is the risk score (its ego also sweeps V_crit). The box as it is (no contact margin):
    a counterfactual failure is a true overlap, and an expert's near pass is not one; the margin is for ranking plans as the PDM
    score does (docs/reward.md)."""
    frame: str = field(default="ego", metadata=choices(FRAMES))
    """Frame the future is scored in: ego (each future frame in the ego frame at its commanded pose) or anchor (the clip's storage
    frame)."""
    ego_source: str = field(default="imagined", metadata=choices(EGO_SOURCES))
    """Which ego the risk score's collision and off-road terms read: imagined (the model's imagined ego, the commanded box in frames
    where it imagines none) or commanded (the commanded box everywhere); docs/reward.md."""

    def __post_init__(self) -> None:
        check_frame(self.frame, "RFBConfig.frame")
        if self.ego_source not in EGO_SOURCES:
            raise ConfigError(f"RFBConfig.ego_source must be one of {EGO_SOURCES}, got {self.ego_source!r}")
        for name in ("crit_margin_m", "daf_margin_m", "risk_threshold"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ConfigError(f"RFBConfig.{name} must be a finite number >= 0, got {value!r}")
        horizons = tuple(float(h) for h in self.horizons_s)
        for h in horizons:
            if not (h > 0 and abs(h / FRAME_DT - round(h / FRAME_DT)) < 1e-9):
                raise ConfigError(f"RFBConfig.horizons_s: {h} s is not a positive multiple of the frame time {FRAME_DT} s")
        object.__setattr__(self, "horizons_s", horizons)

    @property
    def horizon_frames(self) -> dict[str, int]:
        """Label (``"1s"``) to 1-based future frame index (frame 2 for 1 s at 2 Hz)."""
        return {f"{h:g}s": round(h / FRAME_DT) for h in self.horizons_s}
