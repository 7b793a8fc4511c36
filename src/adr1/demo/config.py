"""What ``adr1 demo`` runs: dataset sizes, training budgets and which rows its tables hold.

``DemoConfig()`` is the README's main job at the ``tiny`` presets on a 2-core CPU (budgets set by
measurement, see docs/demo.md); :meth:`DemoConfig.minimal` is the same pipeline at the smallest
sizes that still exercise every stage (the test suite runs it). :data:`DEMO_PRESETS` names both
for ``adr1 demo --preset``.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any

from adr1.config import Config, ConfigError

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
class DemoConfig(Config):
    """Sizes and budgets of every stage (see the module docstring)."""

    logs: int = 30
    """Procedural logs generated (train and val)."""
    test_logs: int = 250
    """Extra held-out test logs, cut into non-overlapping windows: the PDM test split before curation (about 240 kept)."""
    workers: int = 2
    """Worker processes of generation."""
    train_clips: int = 150
    """Counterfactual clips of the world model's training pool."""
    rfb_clips: int = 50
    """Counterfactual failure clips of the Risk Foreseeing Benchmark."""
    tokenizer_steps: int = 120
    """Training steps of the scene tokenizer."""
    tokenizer_batch: int = 8
    """Frames per tokenizer training step."""
    world_model_steps: int = 120
    """Training steps of each world model (the IWM and the optimistic baseline)."""
    world_model_batch: int = 4
    """Clips per world-model training step."""
    mlp_steps: int = 1000
    """Imitation steps of the ego-MLP planner."""
    policy_steps: int = 400
    """Imitation steps of each diffusion planner."""
    planners: tuple[str, ...] = ("diffusion-drive", "dit-ddim")
    """Diffusion planner kinds pre-trained by imitation."""
    refine_steps: int = 10
    """GRPO steps of each refinement."""
    refine_group: int = 8
    """G: rollouts per observation in GRPO."""
    refine_batch: int = 2
    """B: observations per GRPO step."""
    refinements: tuple[tuple[str, str], ...] = (
        ("diffusion-drive", "optimistic"),
        ("diffusion-drive", "iwm"),
        ("diffusion-drive", "oracle"),
        ("dit-ddim", "iwm"),
        ("dit-ddim", "oracle"),
    )
    """(planner kind, variant) pairs refined with GRPO, variants being keys of REFINE_CRITICS."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "planners", tuple(self.planners))
        object.__setattr__(self, "refinements", tuple((str(p), str(v)) for p, v in self.refinements))
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, int) and value < 1:
                raise ConfigError(f"DemoConfig.{f.name} must be at least 1, got {value}")
        for planner, variant in self.refinements:
            if planner not in self.planners:
                raise ConfigError(f"DemoConfig.refinements: planner {planner!r} is not pre-trained (planners: {self.planners})")
            if variant not in REFINE_CRITICS:
                raise ConfigError(f"DemoConfig.refinements: unknown variant {variant!r}; choose from {sorted(REFINE_CRITICS)}")

    @classmethod
    def minimal(cls) -> DemoConfig:
        """Every stage at the smallest useful size (a few minutes on a CPU)."""
        return cls(
            logs=3,
            test_logs=1,
            workers=1,
            train_clips=6,
            rfb_clips=4,
            tokenizer_steps=2,
            tokenizer_batch=2,
            world_model_steps=2,
            world_model_batch=2,
            mlp_steps=5,
            policy_steps=3,
            refine_steps=1,
            refine_group=2,
            refine_batch=1,
            refinements=(("diffusion-drive", "iwm"), ("dit-ddim", "oracle")),
        )


DEMO_PRESETS: dict[str, DemoConfig] = {"main": DemoConfig(), "minimal": DemoConfig.minimal()}
"""``adr1 demo --preset``: ``main`` is the README's main job, ``minimal`` the smoke test."""


def demo_preset(name: str) -> DemoConfig:
    """The preset ``name`` of :data:`DEMO_PRESETS`."""
    try:
        return DEMO_PRESETS[name]
    except KeyError:
        raise ConfigError(f"unknown demo preset {name!r}; choose one of {sorted(DEMO_PRESETS)}") from None
