"""Settings of Counterfactual Synthesis: kinematic limits, the trajectory model, targets, checks.

Every number here is in SI units (metres, seconds, radians) and in the clip's anchor frame.
A :class:`SynthesisConfig` is stored in each pool's ``dataset.json`` so a pool can be
reproduced from its own folder.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

from adr1.occupancy.ego import NAVSIM_EGO

FAILURE_MODES: tuple[str, ...] = ("dynamic", "static", "offroad")
"""The three failure modes, in the order of the pool mix (paper: 40 / 30 / 30 %)."""
PAPER_MIX: tuple[float, float, float] = (0.4, 0.3, 0.3)
"""Shares of dynamic, static and off-road clips in a pool (supplementary B)."""


@dataclass(frozen=True)
class KinematicLimits:
    """Bounds every synthesised trajectory obeys; a candidate that breaks one is rejected (never clipped).

    ``max_speed`` m/s, ``max_long_accel`` |m/s^2| along the path (braking and speeding up),
    ``max_lat_accel`` m/s^2 (v^2 times curvature), ``max_steer`` rad at the front wheels;
    the curvature bound is ``tan(max_steer) / wheelbase`` (rear-axle bicycle model with the
    NAVSIM ego's 3.089 m wheelbase: 35 degrees give a 4.4 m minimum radius).
    """

    max_speed: float = 15.0
    max_long_accel: float = 4.0
    max_lat_accel: float = 6.0
    max_steer: float = 0.61
    wheelbase: float = NAVSIM_EGO.wheelbase

    def __post_init__(self) -> None:
        for name in ("max_speed", "max_long_accel", "max_lat_accel", "wheelbase"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"KinematicLimits.{name} must be a positive number, got {value!r}")
        if not 0 < self.max_steer < math.pi / 2:
            raise ValueError(f"KinematicLimits.max_steer must be in (0, pi/2) rad, got {self.max_steer!r}")

    @property
    def max_curvature(self) -> float:
        """1 / minimum turning radius of the rear axle (1/m)."""
        return math.tan(self.max_steer) / self.wheelbase


@dataclass(frozen=True)
class SynthesisConfig:
    """How candidates are generated and checked.

    * ``noise_sigma`` (m): standard deviation of the i.i.d. Gaussian noise added to each
      coordinate of each future position (seeded).
    * ``offroad_threshold``: the ego is off-road at a frame when at least this fraction of
      its footprint columns has a non-drivable surface (classes 12, 13, 14, 16).
    * ``offroad_depth`` (m): off-road targets lie this far outside the drivable area
      (distance from the nearest drivable column centre).
    * ``max_targets``: the nearest this-many target objects (agents, obstacles, boundary
      points) of a mode are considered per source clip; ``max_candidates`` bounds the
      (target, impact frame) pairs tried per source clip and mode.
    * ``min_boundary_spacing`` (m): off-road target points are at least this far apart.
    * ``max_bearing`` (rad): targets lie within this angle of the current heading.
    * ``allow_offroad_before_collision``: a static or dynamic collision may be preceded by
      an off-road excursion (mounting a curb on the way to a building or a pedestrian on a
      sidewalk); ``False`` demands that the collision is the very first failure.
    """

    limits: KinematicLimits = field(default_factory=KinematicLimits)
    noise_sigma: float = 0.05
    offroad_threshold: float = 0.10
    offroad_depth: tuple[float, float] = (0.4, 1.6)
    max_targets: int = 8
    max_candidates: int = 48
    min_boundary_spacing: float = 3.0
    max_bearing: float = math.radians(90.0)
    allow_offroad_before_collision: bool = True

    def __post_init__(self) -> None:
        if not (math.isfinite(self.noise_sigma) and self.noise_sigma >= 0):
            raise ValueError(f"noise_sigma must be >= 0 m, got {self.noise_sigma!r}")
        if not 0 < self.offroad_threshold <= 1:
            raise ValueError(f"offroad_threshold must be in (0, 1], got {self.offroad_threshold!r}")
        lo, hi = self.offroad_depth
        if not 0 <= lo < hi:
            raise ValueError(f"offroad_depth must be (low, high) metres with 0 <= low < high, got {self.offroad_depth!r}")
        for name in ("max_targets", "max_candidates"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name} must be at least 1, got {getattr(self, name)!r}")
        if not 0 < self.max_bearing <= math.pi:
            raise ValueError(f"max_bearing must be in (0, pi] rad, got {self.max_bearing!r}")

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (stored in the pools' ``dataset.json``)."""
        d = asdict(self)
        d["offroad_depth"] = list(self.offroad_depth)
        return d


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
