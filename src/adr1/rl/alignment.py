"""Does the critic's reward see what the judge sees? The alignment of a reward with the PDM score.

GRPO can only learn what its reward ranks. So for every group of candidate trajectories the
critic rewarded, the same trajectories are PDM-scored against the scenario's true, non-reactive
future (:func:`~adr1.planning.pdm.score_trajectories`, NAVSIM v1 with its tracker) and compared:

- ``collision_recall``: of the candidates with a PDM at-fault collision (NC < 1), the share whose
  reward carries a collision penalty (component ``collision`` > 0);
- ``offroad_recall``: of the candidates that leave the drivable area (DAC = 0), the share with an
  off-road penalty (``offroad`` > 0);
- ``collision_false_alarms`` / ``offroad_false_alarms``: of the candidates PDM finds free of that
  failure, the share the reward penalises for it anyway;
- ``spearman``: the mean over groups of the rank correlation (Spearman, ties averaged) of the
  reward total and PDMS within the group, over the groups where both vary (``ranked_groups``);
  the rank within a group is all GRPO's group-standardised advantage uses.

With the oracle critic this measures the reward alone; with a learned critic, the reward and
the world model's imagination together. :class:`AlignmentCounts` adds up over groups, steps and
ranks (its fields are sums, so partial counts merge by addition).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from typing import Any

import numpy as np
from scipy.stats import spearmanr

from adr1.planning.pdm import PDMResult
from adr1.reward import RewardBreakdown

SUMMARY_KEYS: tuple[str, ...] = (
    "collision_recall",
    "offroad_recall",
    "collision_false_alarms",
    "offroad_false_alarms",
    "spearman",
)
"""What :meth:`AlignmentCounts.summary` reports (besides the counts), in this order."""


def group_spearman(reward: np.ndarray, pdms: np.ndarray) -> float | None:
    """Spearman's rank correlation of one group's rewards and PDM scores float[G]; ``None`` if either is constant."""
    reward, pdms = np.asarray(reward, dtype=np.float64), np.asarray(pdms, dtype=np.float64)
    if reward.shape != pdms.shape or reward.ndim != 1:
        raise ValueError(f"group_spearman: reward {list(reward.shape)} and pdms {list(pdms.shape)} must both be float[G]")
    if np.ptp(reward) == 0 or np.ptp(pdms) == 0:
        return None
    return float(spearmanr(reward, pdms).statistic)


def _share(part: int, whole: int) -> float | None:
    return part / whole if whole else None


@dataclass
class AlignmentCounts:
    """Sums over the groups seen so far (module docstring); :meth:`summary` turns them into shares."""

    candidates: int = 0
    collisions: int = 0
    collisions_seen: int = 0
    collision_free: int = 0
    false_collisions: int = 0
    offroad: int = 0
    offroad_seen: int = 0
    on_road: int = 0
    false_offroad: int = 0
    ranked_groups: int = 0
    spearman_sum: float = 0.0

    def add_group(self, reward: RewardBreakdown, pdm: PDMResult) -> AlignmentCounts:
        """Count one group: the critic's breakdown and the PDM result of the same G trajectories (in order)."""
        if len(reward) != len(pdm):
            raise ValueError(f"alignment: the reward scored {len(reward)} trajectories but PDM {len(pdm)}")
        collided, penalised = pdm.nc < 1.0, reward.collision > 0
        off, flagged = pdm.dac < 1.0, reward.offroad > 0
        self.candidates += len(pdm)
        self.collisions += int(collided.sum())
        self.collisions_seen += int((collided & penalised).sum())
        self.collision_free += int((~collided).sum())
        self.false_collisions += int((~collided & penalised).sum())
        self.offroad += int(off.sum())
        self.offroad_seen += int((off & flagged).sum())
        self.on_road += int((~off).sum())
        self.false_offroad += int((~off & flagged).sum())
        rho = group_spearman(reward.total, pdm.pdms)
        if rho is not None and math.isfinite(rho):
            self.ranked_groups += 1
            self.spearman_sum += rho
        return self

    def __add__(self, other: AlignmentCounts) -> AlignmentCounts:
        return AlignmentCounts(**{f.name: getattr(self, f.name) + getattr(other, f.name) for f in fields(self)})

    def as_vector(self) -> np.ndarray:
        """The sums as float64[N] (field order), to be summed over ranks."""
        return np.array([float(getattr(self, f.name)) for f in fields(self)])

    @classmethod
    def from_vector(cls, values: np.ndarray) -> AlignmentCounts:
        """The inverse of :meth:`as_vector`."""
        named = {f.name: float(v) for f, v in zip(fields(cls), values)}
        spearman_sum = named.pop("spearman_sum")
        return cls(**{name: round(v) for name, v in named.items()}, spearman_sum=spearman_sum)

    def summary(self) -> dict[str, Any]:
        """Recall, false-alarm shares and mean within-group Spearman (``None`` where nothing was there to count), plus the counts."""
        out: dict[str, Any] = {
            "collision_recall": _share(self.collisions_seen, self.collisions),
            "offroad_recall": _share(self.offroad_seen, self.offroad),
            "collision_false_alarms": _share(self.false_collisions, self.collision_free),
            "offroad_false_alarms": _share(self.false_offroad, self.on_road),
            "spearman": self.spearman_sum / self.ranked_groups if self.ranked_groups else None,
        }
        counts = asdict(self)
        del counts["spearman_sum"]
        return {**out, **counts}
