"""EP's progress reference, computed once per scenario set and handed to the PDM scorer.

NAVSIM scores a prediction's ego progress (EP) against the PDM-Closed proposal's progress
on the same scene, which it reads from its metric cache instead of re-planning for every
evaluated agent. Here the reference of a scenario is the rule-based planner's trajectory,
planned from the scenario's :class:`~adr1.planning.interface.PlannerInput` (its own
constant-velocity forecast, no future), scored against the scenario's true future: its
route progress (m) times its own NC·DAC (:func:`~adr1.planning.pdm.scene_progress`).
:class:`ProgressReferences` keeps those by scenario id, so evaluating several planners on
one scenario set plans the reference once per scenario; the scorer
(:func:`~adr1.planning.pdm.score_trajectories`) only takes the number.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np

from adr1.data.clip import Scenario
from adr1.planning.interface import Planner, PlannerInput
from adr1.planning.pdm import PDMConfig, scene_progress
from adr1.planning.rule_based import RuleBasedPlanner
from adr1.planning.scene import PDMScene


class ProgressReferences:
    """EP's reference progress (m) per scenario id of one scenario set (one dataset), each computed once.

    ``config`` is the scorer's settings and ``planner`` the reference planner (default: the
    rule-based planner with its default settings, scoring with ``config``). :meth:`of`
    computes a scenario's reference on first use and returns the kept one afterwards;
    :meth:`compute` fills them for a list of scenarios up front. Ids are clip ids, so one
    object serves one dataset.
    """

    def __init__(self, config: PDMConfig = PDMConfig(), planner: RuleBasedPlanner | None = None) -> None:
        self.config = config
        self.planner = RuleBasedPlanner(scorer=config) if planner is None else planner
        self.progress: dict[str, float] = {}

    @property
    def scoring(self) -> dict[str, Any]:
        """The scorer and reference-planner settings as JSON (what ``pdm.json`` and ``curation.json`` record)."""
        return {"scorer": self.config.to_dict(), "reference_planner": {"name": self.planner.name, **self.planner.config.to_dict()}}

    def plans_like(self, planner: Planner | None) -> bool:
        """Whether ``planner`` plans exactly as the reference planner does (its trajectories are then the reference's)."""
        return isinstance(planner, RuleBasedPlanner) and planner.config == self.planner.config and planner.scorer == self.config

    def of(self, scenario: Scenario, scene: PDMScene | None = None, reference_plan: np.ndarray | None = None) -> float:
        """The reference progress (m) of ``scenario``, computed on first use.

        ``scene`` (``PDMScene.from_scenario(scenario)``) saves building it again;
        ``reference_plan`` float[8, 3] is the reference planner's own trajectory for the
        scenario when the caller already has it (see :meth:`plans_like`).
        """
        sid = scenario.clip.id
        if sid not in self.progress:
            scene = PDMScene.from_scenario(scenario) if scene is None else scene
            if reference_plan is None:
                reference_plan = self.planner.plan(PlannerInput.from_scenario(scenario))
            self.progress[sid] = scene_progress(scene, reference_plan, self.config)
        return self.progress[sid]

    def compute(self, scenarios: Iterable[Scenario]) -> ProgressReferences:
        """Fill the references of ``scenarios`` (an iterable, so a store can stream them); returns ``self``."""
        for scenario in scenarios:
            self.of(scenario)
        return self
