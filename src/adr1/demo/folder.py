"""The demo's folder: :class:`Demo` (config, seed, log, and the path of every artefact) and what the demo runs.

Shared by the stages (:mod:`adr1.demo.pipeline`) and the report (:mod:`adr1.demo.results`).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from adr1.demo.config import DEMO_PRESETS, REFINE_CRITICS, DemoConfig
from adr1.errors import Adr1Error
from adr1.planning.reference import ProgressReferences
from adr1.train.device import DEFAULT_DEVICE

STATE_FILE = "demo.json"
"""The demo's log: seed, config and every finished stage with its wall time."""


class DemoError(Adr1Error, ValueError):
    """The demo folder belongs to another configuration or a stage's inputs are missing."""


RFB_MODELS = ("copy-last", "warp-last", "constant-velocity", "oracle", "optimistic", "iwm")
PROBED_MODELS = ("copy-last", "warp-last", "optimistic", "iwm")
"""The RFB rows that also get the command probe (``rfb/<name>/probe.json``): the learned models and the trivial ones beside them."""
BASELINE_PLANNERS = ("constant-velocity", "rule-based", "expert")
UNCURATED_ROWS = ("constant-velocity", "ego-mlp", "rule-based", "expert")
"""Rows also scored on every test window, to show what curation changes (docs/pdm.md has NAVSIM's navtest beside them)."""


def preset_of(config: dict[str, Any]) -> str | None:
    """The name of the :data:`~adr1.demo.config.DEMO_PRESETS` entry equal to ``config`` (a ``DemoConfig`` as a dict), if any."""
    plain = json.loads(json.dumps(config))
    return next((name for name, preset in DEMO_PRESETS.items() if json.loads(json.dumps(preset.to_dict())) == plain), None)


def preset_flag(name: str) -> str:
    """The ``adr1 demo`` flag that picks preset ``name``."""
    return "--minimal" if name == "minimal" else f"--preset {name}"


@dataclass
class Demo:
    """The demo's folder, config, seed and log; paths of every artefact are properties.

    ``references``: EP's progress references of ``data/``'s scenarios, planned once per
    scenario in this process and shared by the curation and every evaluation.
    """

    out: Path
    config: DemoConfig
    seed: int
    progress: bool = True
    say: Callable[[str], None] = print
    references: ProgressReferences = field(default_factory=ProgressReferences)
    device: str = DEFAULT_DEVICE

    data = property(lambda self: self.out / "data")
    counterfactual = property(lambda self: self.out / "counterfactual")
    tokenizer = property(lambda self: self.out / "world_models" / "tokenizer")
    """The IWM's tokenizer, trained on real and counterfactual frames."""
    pictures = property(lambda self: self.out / "pictures")

    def tokenizer_for(self, counterfactual: bool) -> Path:
        """The tokenizer trained on real and counterfactual frames (the IWM's), or on real frames only (the optimistic model's)."""
        return self.tokenizer if counterfactual else self.out / "world_models" / "tokenizer-real"

    def world_model(self, name: str) -> Path:
        return self.out / "world_models" / name

    def policy(self, kind: str) -> Path:
        return self.out / "policies" / kind

    def refined(self, planner: str, variant: str) -> Path:
        return self.out / "refined" / f"{planner}-{variant}"

    def rfb(self, name: str) -> Path:
        return self.out / "rfb" / name

    def pdm(self, name: str) -> Path:
        return self.out / "pdm" / name

    def pdm_uncurated(self, name: str) -> Path:
        return self.out / "pdm-uncurated" / name

    def critic(self, variant: str) -> str:
        """The ``--world-model`` of a refinement variant: a demo world model's folder, or a registered name."""
        name = REFINE_CRITICS[variant]["world_model"]
        return str(self.world_model(name)) if name in ("optimistic", "iwm") else name

    def evaluated_planners(self) -> dict[str, str]:
        """Row name → planner argument of ``evaluate`` for every row of the PDM table."""
        rows = {name: name for name in BASELINE_PLANNERS}
        rows["ego-mlp"] = str(self.policy("ego-mlp"))
        rows.update({kind: str(self.policy(kind)) for kind in self.config.planners})
        rows.update({f"{p}+{v}": str(self.refined(p, v)) for p, v in self.config.refinements})
        return rows
