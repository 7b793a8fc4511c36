"""Settings of Counterfactual Synthesis: kinematic limits, the trajectory model, targets, checks.

Every number here is in SI units (metres, seconds, radians) and in the clip's anchor frame.
A :class:`SynthesisConfig` is stored in each pool's ``dataset.json`` so a pool can be
reproduced from its own folder.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from adr1.config import Config, ConfigError
from adr1.occupancy.ego import NAVSIM_EGO

FAILURE_MODES: tuple[str, ...] = ("dynamic", "static", "offroad")
"""The three failure modes, in the order of the pool mix (paper: 40 / 30 / 30 %)."""
PAPER_MIX: tuple[float, float, float] = (0.4, 0.3, 0.3)
"""Shares of dynamic, static and off-road clips in a pool (supplementary B)."""


@dataclass(frozen=True)
class KinematicLimits(Config):
    """Bounds every synthesised trajectory obeys; a candidate that breaks one is rejected (never clipped).

    The curvature bound is ``tan(max_steer) / wheelbase`` (rear-axle bicycle model with the
    NAVSIM ego's 3.089 m wheelbase: 35 degrees give a 4.4 m minimum radius).
    """

    max_speed: float = 15.0
    """m/s: the highest speed."""
    max_long_accel: float = 4.0
    """m/s²: the largest |acceleration| along the path (braking and speeding up)."""
    max_lat_accel: float = 6.0
    """m/s²: the largest lateral acceleration (v² times curvature)."""
    max_steer: float = 0.61
    """rad: the largest steering angle at the front wheels."""
    wheelbase: float = NAVSIM_EGO.wheelbase
    """m: rear axle to front axle."""

    def __post_init__(self) -> None:
        for name in ("max_speed", "max_long_accel", "max_lat_accel", "wheelbase"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f"KinematicLimits.{name} must be a positive number, got {value!r}")
        if not 0 < self.max_steer < math.pi / 2:
            raise ConfigError(f"KinematicLimits.max_steer must be in (0, pi/2) rad, got {self.max_steer!r}")

    @property
    def max_curvature(self) -> float:
        """1 / minimum turning radius of the rear axle (1/m)."""
        return math.tan(self.max_steer) / self.wheelbase


@dataclass(frozen=True)
class SynthesisConfig(Config):
    """How candidates are generated and checked (SI units, the clip's anchor frame)."""

    limits: KinematicLimits = field(default_factory=KinematicLimits)
    """Kinematic bounds every synthesised trajectory obeys."""
    noise_sigma: float = 0.05
    """m: standard deviation of the i.i.d. Gaussian noise added to each coordinate of each future position (seeded)."""
    offroad_threshold: float = 0.10
    """The ego is off-road at a frame when at least this fraction of its footprint columns has a non-drivable surface (classes 12, 13,
    14, 16)."""
    offroad_depth: tuple[float, float] = (0.4, 1.6)
    """m (low, high): off-road targets lie this far outside the drivable area (distance from the nearest drivable column centre)."""
    max_targets: int = 8
    """The nearest this-many target objects (agents, obstacles, boundary points) of a mode are considered per source clip."""
    max_candidates: int = 48
    """(target, impact frame) candidates tried per source clip and mode."""
    min_boundary_spacing: float = 3.0
    """m: off-road target points are at least this far apart."""
    max_bearing: float = math.radians(90.0)
    """rad: targets lie within this angle of the current heading."""
    allow_offroad_before_collision: bool = True
    """A static or dynamic collision may be preceded by an off-road excursion (mounting a curb on the way to a building or a pedestrian
    on a sidewalk); false demands that the collision is the very first failure."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.noise_sigma) and self.noise_sigma >= 0):
            raise ConfigError(f"noise_sigma must be >= 0 m, got {self.noise_sigma!r}")
        if not 0 < self.offroad_threshold <= 1:
            raise ConfigError(f"offroad_threshold must be in (0, 1], got {self.offroad_threshold!r}")
        lo, hi = self.offroad_depth
        if not 0 <= lo < hi:
            raise ConfigError(f"offroad_depth must be (low, high) metres with 0 <= low < high, got {self.offroad_depth!r}")
        for name in ("max_targets", "max_candidates"):
            if int(getattr(self, name)) < 1:
                raise ConfigError(f"{name} must be at least 1, got {getattr(self, name)!r}")
        if not (math.isfinite(self.min_boundary_spacing) and self.min_boundary_spacing > 0):
            raise ConfigError(f"min_boundary_spacing must be > 0 m, got {self.min_boundary_spacing!r}")
        if not 0 < self.max_bearing <= math.pi:
            raise ConfigError(f"max_bearing must be in (0, pi] rad, got {self.max_bearing!r}")


def check_mix(mix: tuple[float, ...] | list[float]) -> tuple[float, float, float]:
    """The pool mix (dynamic, static, off-road) as three non-negative shares summing to 1."""
    values = tuple(float(v) for v in mix)
    if len(values) != 3 or any(not math.isfinite(v) or v < 0 for v in values) or sum(values) <= 0:
        raise ValueError(f"mix must be three non-negative shares (dynamic, static, offroad), got {mix!r}")
    if abs(sum(values) - 1.0) > 1e-6:
        raise ValueError(f"mix shares must sum to 1, got {mix!r} (sum {sum(values):.4f})")
    return values


def quotas(total: int, mix: tuple[float, float, float]) -> dict[str, int]:
    """Clips per failure mode for a pool of ``total`` clips (largest-remainder rounding)."""
    if total < 0:
        raise ValueError(f"a pool size must be >= 0, got {total}")
    raw = [total * m for m in mix]
    counts = [math.floor(r) for r in raw]
    order = sorted(range(3), key=lambda i: (-(raw[i] - counts[i]), i))
    for i in order[: total - sum(counts)]:
        counts[i] += 1
    return dict(zip(FAILURE_MODES, counts))
