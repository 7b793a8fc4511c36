"""What ``adr1 demo`` runs: dataset sizes, training budgets and which rows its tables hold.

``DemoConfig()`` is the README's main job at the ``tiny`` presets on a 2-core CPU (budgets set by
measurement, see docs/demo.md); :meth:`DemoConfig.minimal` is the same pipeline at the smallest
sizes that still exercise every stage (the test suite runs it). :data:`DEMO_PRESETS` names both
for ``adr1 demo --preset``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Any

from adr1.config import Config, ConfigError, choices
from adr1.rl.config import TRAIN_SCENARIOS

REFINE_CRITICS: dict[str, dict[str, Any]] = {
    "oracle": {"world_model": "oracle"},
    "null": {"world_model": "oracle", "shuffle_advantages": True},
    "optimistic": {"world_model": "optimistic", "budget": "short"},
    "iwm": {"world_model": "iwm", "budget": "short"},
    "oracle-short": {"world_model": "oracle", "budget": "short"},
    "null-short": {"world_model": "oracle", "shuffle_advantages": True, "budget": "short"},
    "iwm-no-4d": {"world_model": "iwm", "no_4d": True, "budget": "short"},
    "iwm-without-safety": {"world_model": "iwm", "without": ("safety",), "budget": "short"},
    "iwm-without-comfort": {"world_model": "iwm", "without": ("comfort",), "budget": "short"},
    "iwm-without-progress": {"world_model": "iwm", "without": ("progress",), "budget": "short"},
}
"""Refinement variants by name: the critic's world model (a demo world model or a registered name), RefineConfig switches and
the ``budget`` (``full``, the default, or ``short``: the learned critics', whose imagination costs seconds per observation).
``null`` is the null control: the oracle run with its advantages shuffled over the batch; ``oracle-short`` and
``null-short`` are the oracle and its null control at the short budget, the learned critics' like-for-like references."""
NULL_VARIANTS: frozenset[str] = frozenset({"null", "null-short"})
"""The variants that are null controls."""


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
    refine_steps: int = 100
    """GRPO steps of each refinement at the full budget (the oracle and its null control)."""
    refine_group: int = 16
    """G: rollouts per observation in GRPO at the full budget."""
    refine_batch: int = 4
    """B: observations per GRPO step at the full budget."""
    short_refine_steps: int = 30
    """GRPO steps at the short budget (the learned critics, and the oracle and null control beside them)."""
    short_refine_group: int = 8
    """G at the short budget."""
    short_refine_batch: int = 2
    """B at the short budget."""
    refine_scenarios: str = field(default="curated", metadata=choices(TRAIN_SCENARIOS))
    """Train scenarios GRPO samples: curated (those NAVSIM's rule keeps) or all."""
    refinements: tuple[tuple[str, str], ...] = (
        ("diffusion-drive", "oracle"),
        ("diffusion-drive", "null"),
        ("diffusion-drive", "optimistic"),
        ("diffusion-drive", "iwm"),
        ("diffusion-drive", "oracle-short"),
        ("diffusion-drive", "null-short"),
        ("dit-ddim", "oracle"),
        ("dit-ddim", "null"),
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
        if self.refine_scenarios not in TRAIN_SCENARIOS:
            raise ConfigError(f"DemoConfig.refine_scenarios must be one of {TRAIN_SCENARIOS}, got {self.refine_scenarios!r}")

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
            short_refine_steps=1,
            short_refine_group=2,
            short_refine_batch=1,
            refine_scenarios="all",
            refinements=(("diffusion-drive", "iwm"), ("diffusion-drive", "null"), ("dit-ddim", "oracle")),
        )


DEMO_PRESETS: dict[str, DemoConfig] = {"main": DemoConfig(), "minimal": DemoConfig.minimal()}
"""``adr1 demo --preset``: ``main`` is the README's main job, ``minimal`` the smoke test."""


def demo_preset(name: str) -> DemoConfig:
    """The preset ``name`` of :data:`DEMO_PRESETS`."""
    try:
        return DEMO_PRESETS[name]
    except KeyError:
        raise ConfigError(f"unknown demo preset {name!r}; choose one of {sorted(DEMO_PRESETS)}") from None
