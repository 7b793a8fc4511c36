"""What ``adr1 demo`` runs: dataset sizes, training budgets and which rows its tables hold.

``DemoConfig()`` is the README's main job at the ``tiny`` presets on a 2-core CPU (budgets set by
measurement, see docs/demo.md); :meth:`DemoConfig.minimal` is the same pipeline at the smallest
sizes that still exercise every stage (the test suite runs it).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from typing import Any

REFINE_CRITICS: dict[str, dict[str, Any]] = {
    "optimistic": {"world_model": "optimistic"},
    "iwm-no-4d": {"world_model": "iwm", "no_4d": True},
    "iwm": {"world_model": "iwm"},
    "oracle": {"world_model": "oracle"},
    "iwm-without-safety": {"world_model": "iwm", "without": ("safety",)},
    "iwm-without-comfort": {"world_model": "iwm", "without": ("comfort",)},
    "iwm-without-progress": {"world_model": "iwm", "without": ("progress",)},
}
"""Refinement variants by name: the critic's world model (a demo world model or a registered name) and reward switches."""


@dataclass(frozen=True)
class DemoConfig:
    """Sizes and budgets of every stage (see the module docstring).

    ``refinements`` are ``(planner kind, variant)`` pairs, variants being keys of
    :data:`REFINE_CRITICS`.
    """

    logs: int = 30
    test_logs: int = 250
    """Extra held-out test logs, cut into non-overlapping windows: the PDM test split before curation (about 240 kept)."""
    workers: int = 2
    train_clips: int = 150
    rfb_clips: int = 50
    tokenizer_steps: int = 120
    tokenizer_batch: int = 8
    world_model_steps: int = 120
    world_model_batch: int = 4
    mlp_steps: int = 1000
    policy_steps: int = 400
    planners: tuple[str, ...] = ("diffusion-drive", "dit-ddim")
    refine_steps: int = 10
    refine_group: int = 8
    refine_batch: int = 2
    refinements: tuple[tuple[str, str], ...] = (
        ("diffusion-drive", "optimistic"), ("diffusion-drive", "iwm"), ("diffusion-drive", "oracle"),
        ("dit-ddim", "iwm"), ("dit-ddim", "oracle"),
    )

    def __post_init__(self) -> None:
        object.__setattr__(self, "planners", tuple(self.planners))
        object.__setattr__(self, "refinements", tuple((str(p), str(v)) for p, v in self.refinements))
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, int) and value < 1:
                raise ValueError(f"DemoConfig.{f.name} must be at least 1, got {value}")
        for planner, variant in self.refinements:
            if planner not in self.planners:
                raise ValueError(f"DemoConfig.refinements: planner {planner!r} is not pre-trained (planners: {self.planners})")
            if variant not in REFINE_CRITICS:
                raise ValueError(f"DemoConfig.refinements: unknown variant {variant!r}; choose from {sorted(REFINE_CRITICS)}")

    @classmethod
    def minimal(cls) -> DemoConfig:
        """Every stage at the smallest useful size (a few minutes on a CPU)."""
        return cls(logs=3, test_logs=1, workers=1, train_clips=6, rfb_clips=4, tokenizer_steps=2, tokenizer_batch=2, world_model_steps=2,
                   world_model_batch=2, mlp_steps=5, policy_steps=3, refine_steps=1, refine_group=2, refine_batch=1,
                   refinements=(("diffusion-drive", "iwm"), ("dit-ddim", "oracle")))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        d = asdict(self)
        d["planners"] = list(self.planners)
        d["refinements"] = [list(r) for r in self.refinements]
        return d
