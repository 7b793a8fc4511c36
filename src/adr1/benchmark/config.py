"""The benchmark's settings: margins, forecasting horizons, the risk threshold, the reward."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any

from adr1.data.clip import FRAME_DT
from adr1.occupancy.frames import check_frame
from adr1.reward import RewardConfig

DEFAULT_RISK_THRESHOLD = 1.0
"""Safety penalty above which a clip counts as flagged: one whole frame with 10 % of the
footprint off-road, or a twentieth of one collision (default reward weights)."""


@dataclass(frozen=True)
class RFBConfig:
    """How RFB measures (lengths in metres, times in seconds).

    ``crit_margin_m``: how far V_crit reaches beyond the swept ego footprint.
    ``daf_margin_m``: how far an agent's box is grown to collect its predicted voxels.
    ``horizons_s``: the times after t at which the 4D-forecasting numbers are reported
    (each must fall on a frame, a multiple of ``FRAME_DT``). ``risk_threshold``: a clip is
    flagged when the reward's safety penalty on the imagined future exceeds it.
    ``reward``: the reward whose safety penalty is the risk score (its ``ego`` also sweeps
    V_crit). ``frame``: the convention the future is scored in, ``"ego"`` (each future frame in
    the ego frame at its commanded pose, the default) or ``"anchor"`` (the clip's storage frame);
    see docs/benchmark.md.
    """

    crit_margin_m: float = 1.0
    daf_margin_m: float = 1.0
    horizons_s: tuple[float, ...] = (1.0, 2.0, 3.0)
    risk_threshold: float = DEFAULT_RISK_THRESHOLD
    reward: RewardConfig = field(default_factory=RewardConfig)
    frame: str = "ego"

    def __post_init__(self) -> None:
        check_frame(self.frame, "RFBConfig.frame")
        for name in ("crit_margin_m", "daf_margin_m", "risk_threshold"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"RFBConfig.{name} must be a finite number >= 0, got {value!r}")
        horizons = tuple(float(h) for h in self.horizons_s)
        for h in horizons:
            if not (h > 0 and abs(h / FRAME_DT - round(h / FRAME_DT)) < 1e-9):
                raise ValueError(f"RFBConfig.horizons_s: {h} s is not a positive multiple of the frame time {FRAME_DT} s")
        object.__setattr__(self, "horizons_s", horizons)

    @property
    def horizon_frames(self) -> dict[str, int]:
        """Label (``"1s"``) to 1-based future frame index (frame 2 for 1 s at 2 Hz)."""
        return {f"{h:g}s": round(h / FRAME_DT) for h in self.horizons_s}

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form; :meth:`from_dict` inverts it."""
        d = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "reward"}
        d["horizons_s"] = list(self.horizons_s)
        d["reward"] = self.reward.to_dict()
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> RFBConfig:
        """Build from :meth:`to_dict` output (missing keys take their defaults); names an unknown key."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"RFB config: unknown keys {unknown}; known keys are {sorted(known)}")
        values = dict(d)
        if "reward" in values:
            values["reward"] = RewardConfig.from_dict(values["reward"])
        if "horizons_s" in values:
            values["horizons_s"] = tuple(values["horizons_s"])
        return cls(**values)
