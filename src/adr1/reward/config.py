"""Configuration of the 4D reward: weights, collision constants, class sets, ablation switches.

Every component is a non-negative magnitude; the weights carry the sign (penalties < 0,
rewards > 0), as in the paper's Table "Reward Coefficients Configuration".
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

from adr1.config import Config, ConfigError, choices
from adr1.data.clip import FRAME_DT
from adr1.errors import did_you_mean
from adr1.occupancy.classes import CLASS_ID, DRIVABLE, DYNAMIC, NON_DRIVABLE, NUM_CLASSES, STATIC_OBSTACLE
from adr1.occupancy.ego import NAVSIM_EGO, EgoSpec
from adr1.occupancy.grid import GridSpec

COMPONENTS: tuple[str, ...] = ("collision", "offroad", "clearance", "stability", "ttc", "comfort", "progress", "velocity")
"""The reward components, in the order they are reported: the paper's six, plus ``ttc`` and ``comfort`` (NAVSIM's sub-scores)."""
PENALTIES: tuple[str, ...] = ("collision", "offroad", "clearance", "stability", "ttc", "comfort")
"""Components whose weight must be <= 0."""
RISK_COMPONENTS: tuple[str, ...] = ("collision", "offroad", "clearance")
"""The components of the safety penalty, the risk score the RFB ranks clips by."""
GROUPS: dict[str, tuple[str, ...]] = {
    "safety": ("collision", "offroad", "clearance", "ttc"),
    "comfort": ("stability", "comfort"),
    "progress": ("progress", "velocity"),
}
"""The paper's reward-ablation groups (supplementary, "Ablation on Reward Components"), with ``ttc`` among the safety
terms and ``comfort`` beside stability."""
AGGREGATIONS: tuple[str, ...] = ("sum", "gated")
"""How the components make the total: the paper's weighted ``sum``, or PDMS-style ``gated`` (see :class:`RewardConfig`)."""
TTC_LOOKAHEAD_S: tuple[float, ...] = (0.0, 0.3, 0.6, 0.9)
"""s: NAVSIM's time-to-collision projections (its 10 Hz steps 0, 3, 6, 9)."""
TTC_STOPPED_SPEED = 5e-3
"""m/s: NAVSIM's TTC never flags an ego at or below this speed."""
PAPER_NON_DRIVABLE: frozenset[int] = frozenset({CLASS_ID["sidewalk"], CLASS_ID["vegetation"]})
"""The paper's literal off-road classes, {13 sidewalk, 16 vegetation}."""
MANMADE: frozenset[int] = frozenset({CLASS_ID["manmade"]})
"""The paper's "Building": the classes that violate the clearance bubble by default."""


def _class_set(value: Any, name: str) -> frozenset[int]:
    try:
        ids = frozenset(int(v) for v in value)
    except TypeError:
        raise ConfigError(f"RewardConfig.{name} must be a set of class ids, got {value!r}") from None
    bad = sorted(i for i in ids if not 0 <= i < NUM_CLASSES)
    if bad:
        raise ConfigError(f"RewardConfig.{name}: class ids {bad} are out of range 0..{NUM_CLASSES - 1}")
    return ids


@dataclass(frozen=True)
class RewardConfig(Config):
    """Weights and definitions of the 4D reward (frames: anchor frame, metres, seconds).

    The collision penalty per component touching the ego per frame is
    ``c_base * 1(VC-IoU > 0) + c_iou * VC-IoU``. Build ``disabled`` with :meth:`without`.
    """

    collision_weight: float = -20.0
    """Weight of the collision penalty (<= 0)."""
    offroad_weight: float = -10.0
    """Weight of the off-road penalty (<= 0)."""
    clearance_weight: float = -15.0
    """Weight of the clearance penalty (<= 0)."""
    stability_weight: float = -2.0
    """Weight of the stability penalty (<= 0)."""
    progress_weight: float = 1.0
    """Weight of the progress reward (>= 0)."""
    velocity_weight: float = 0.5
    """Weight of the velocity reward (>= 0)."""
    ttc_weight: float = -1.0
    """Weight of the time-to-collision penalty (<= 0; 0 is the paper's reward). PDMS weighs TTC like ego progress (5 of 12)."""
    comfort_weight: float = -0.5
    """Weight of the comfort penalty (<= 0; 0 is the paper's reward). PDMS weighs comfort 2 of 12, 2/5 of progress."""
    ttc_lookahead_s: tuple[float, ...] = TTC_LOOKAHEAD_S
    """s: the ego box is moved on at its speed along its heading by each of these; an obstacle in any projection flags the pose."""
    aggregation: str = field(default="sum", metadata=choices(AGGREGATIONS))
    """sum: the weighted sum of every component (the paper's). gated: as PDMS, a collision or off-road pose zeroes the task part,
    ``total = 1(collision = 0) 1(offroad = 0) (Σ_task w (1 - penalty or reward)) / Σ_task |w| + w_clr clearance + w_stab stability``
    over the task terms ttc, comfort, progress, velocity (each in [0, 1])."""
    c_base: float = 1.0
    """Collision penalty of any contact of a component with the ego in a frame."""
    c_iou: float = 1.0
    """Collision penalty per unit VC-IoU of a component with the ego in a frame."""
    static_obstacles_collide: bool = True
    """Obstacle voxels are the dynamic classes plus the static obstacles (false: dynamic classes only, the paper's literal wording)."""
    non_drivable: frozenset[int] = NON_DRIVABLE
    """Surface classes that count as off-road (default {12, 13, 14, 16}; PAPER_NON_DRIVABLE is the paper's {13, 16}; add 17 to count
    empty columns as off-road too)."""
    drivable: frozenset[int] = DRIVABLE
    """Surface classes whose heights enter the stability variance."""
    clearance_classes: frozenset[int] = MANMADE
    """Classes that may not occupy the clearance bubble above the roof."""
    clearance_margin: float = 0.5
    """m: height of the clearance bubble above the roof."""
    horizon_s: float | None = None
    """s that progress is normalised by (none: F * frame_dt)."""
    frame_dt: float = FRAME_DT
    """s between future frames."""
    ego: EgoSpec = NAVSIM_EGO
    """The ego vehicle's dimensions."""
    contact_margin: float | None = None
    """m added on every side of the ego footprint for every footprint term (collision, off-road, TTC, clearance, stability);
    none: half the grid's voxel side. A contact the PDM score's polygons see can lie up to half a voxel inside a voxel whose centre
    is outside the box; 0 is the box as it is (the paper's)."""
    disabled: frozenset[str] = field(default_factory=frozenset)
    """Components whose weight is taken as 0 (they are still computed and reported)."""

    def __post_init__(self) -> None:
        for name in COMPONENTS:
            w = getattr(self, f"{name}_weight")
            if not math.isfinite(w):
                raise ConfigError(f"RewardConfig.{name}_weight must be finite, got {w}")
            if (w > 0) if name in PENALTIES else (w < 0):
                sign = "<= 0 (a penalty)" if name in PENALTIES else ">= 0 (a reward)"
                raise ConfigError(f"RewardConfig.{name}_weight must be {sign}: magnitudes are non-negative, got {w}")
        for name in ("c_base", "c_iou"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ConfigError(f"RewardConfig.{name} must be finite and >= 0, got {v}")
        for name in ("clearance_margin", "frame_dt"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(
                    f"RewardConfig.{name} must be a positive number of {'metres' if 'margin' in name else 'seconds'}, got {v}"
                )
        looks = tuple(float(v) for v in self.ttc_lookahead_s)
        if not looks or not all(math.isfinite(v) and v >= 0 for v in looks):
            raise ConfigError(f"RewardConfig.ttc_lookahead_s must be one or more non-negative times in s, got {self.ttc_lookahead_s!r}")
        object.__setattr__(self, "ttc_lookahead_s", looks)
        if self.aggregation not in AGGREGATIONS:
            raise ConfigError(f"RewardConfig.aggregation must be one of {AGGREGATIONS}, got {self.aggregation!r}")
        if self.contact_margin is not None and not (math.isfinite(self.contact_margin) and self.contact_margin >= 0):
            raise ConfigError(f"RewardConfig.contact_margin must be None or a non-negative number of metres, got {self.contact_margin}")
        if self.horizon_s is not None and not (math.isfinite(self.horizon_s) and self.horizon_s > 0):
            raise ConfigError(f"RewardConfig.horizon_s must be None or a positive number of seconds, got {self.horizon_s}")
        for name in ("non_drivable", "drivable", "clearance_classes"):
            object.__setattr__(self, name, _class_set(getattr(self, name), name))
        disabled = frozenset(self.disabled)
        unknown = sorted(disabled - set(COMPONENTS))
        if unknown:
            raise ConfigError(f"RewardConfig.disabled: unknown components {unknown}; choose from {list(COMPONENTS)}")
        object.__setattr__(self, "disabled", disabled)

    @property
    def collision_classes(self) -> frozenset[int]:
        """Class ids of obstacle voxels for the collision term."""
        return DYNAMIC | STATIC_OBSTACLE if self.static_obstacles_collide else DYNAMIC

    @property
    def weights(self) -> dict[str, float]:
        """The configured weight of every component."""
        return {name: float(getattr(self, f"{name}_weight")) for name in COMPONENTS}

    @property
    def effective_weights(self) -> dict[str, float]:
        """The weights the total uses: 0 for a disabled component."""
        return {name: 0.0 if name in self.disabled else w for name, w in self.weights.items()}

    def footprint(self, grid: GridSpec) -> EgoSpec:
        """The ego as the footprint terms see it on ``grid``: grown by ``contact_margin`` (default half a voxel side)."""
        margin = 0.5 * min(grid.voxel[:2]) if self.contact_margin is None else self.contact_margin
        return self.ego.grown(margin) if margin else self.ego

    def horizon(self, frames: int) -> float:
        """Seconds that progress is normalised by for ``frames`` future frames."""
        return self.horizon_s if self.horizon_s is not None else frames * self.frame_dt

    def without(self, *names: str) -> RewardConfig:
        """A copy with the named groups (``safety``, ``comfort``, ``progress``) or components disabled."""
        off = set(self.disabled)
        for name in names:
            if name in GROUPS:
                off.update(GROUPS[name])
            elif name in COMPONENTS:
                off.add(name)
            else:
                raise ConfigError(
                    f"RewardConfig.without: unknown group or component {name!r}; choose from {sorted(GROUPS)} or {list(COMPONENTS)}"
                )
        return replace(self, disabled=frozenset(off))

    @classmethod
    def paper(cls, **overrides: Any) -> RewardConfig:
        """The paper's literal reward: its six terms (no TTC, no comfort), dynamic-only collisions, off-road = {sidewalk, vegetation}."""
        literal = {
            "static_obstacles_collide": False,
            "non_drivable": PAPER_NON_DRIVABLE,
            "ttc_weight": 0.0,
            "comfort_weight": 0.0,
            "contact_margin": 0.0,
        }
        return cls(**{**literal, **overrides})

    @classmethod
    def preset(cls, name: str, **overrides: Any) -> RewardConfig:
        """The named reward of :data:`REWARD_PRESETS` (with ``overrides``)."""
        if name not in REWARD_PRESETS:
            raise ConfigError(f"unknown reward preset {name!r}{did_you_mean(name, REWARD_PRESETS)}; choose one of {list(REWARD_PRESETS)}")
        return replace(REWARD_PRESETS[name](), **overrides)


REWARD_PRESETS: dict[str, Callable[[], RewardConfig]] = {
    "aligned": RewardConfig,
    "six-terms": lambda: RewardConfig(ttc_weight=0.0, comfort_weight=0.0, contact_margin=0.0),
    "paper": RewardConfig.paper,
}
"""Named rewards: ``aligned`` (the default: the paper's six terms with its weights, plus TTC and comfort, a half-voxel contact
margin), ``six-terms`` (the six terms, the box as it is: this project's reward before TTC and comfort were added) and ``paper``
(the paper's literal definitions)."""
