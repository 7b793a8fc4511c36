"""Planners and the PDM score (NAVSIM v1) they are measured with.

* :mod:`~adr1.planning.interface` — :class:`PlannerInput` (what a planner sees at t) and
  the :class:`Planner` protocol (8 poses at 0.5 s, anchor frame).
* :mod:`~adr1.planning.pdm` — the batched PDM scorer (NC, DAC, TTC, EP, C, PDMS) over a
  :class:`~adr1.planning.scene.PDMScene`, judging what NAVSIM's LQR tracker and kinematic
  bicycle (:mod:`~adr1.planning.tracking`) make of a plan's 10 Hz reference
  (:mod:`~adr1.planning.trajectory`), with the comfort checks of :mod:`~adr1.planning.comfort`.
* Planners: :mod:`~adr1.planning.constant_velocity`, :mod:`~adr1.planning.rule_based`
  (PDM-Closed style, also EP's reference: :mod:`~adr1.planning.reference`, computed once per
  scenario set) and :mod:`~adr1.planning.ego_mlp` (torch,
  imported on first use); :func:`planner_by_name` finds one by name or checkpoint.
* :mod:`~adr1.planning.evaluate` — ``adr1 evaluate``.
"""

import importlib
from typing import Any

from adr1.planning.comfort import COMFORT_CHECKS, comfort_checks
from adr1.planning.constant_velocity import ConstantVelocityPlanner
from adr1.planning.interface import PLAN_TIMES, Planner, PlannerInput, SequentialPlanner, check_trajectories
from adr1.planning.pdm import SUB_SCORES, PDMConfig, PDMResult, scene_progress, score_scene, score_trajectories
from adr1.planning.reference import ProgressReferences
from adr1.planning.registry import planner_by_name, trainer
from adr1.planning.rule_based import RuleBasedConfig, RuleBasedPlanner
from adr1.planning.scene import PDMScene
from adr1.planning.tracking import TrackerConfig, track_trajectories
from adr1.planning.trajectory import NUM_STATES, STATE_TIMES, EgoStates, reference_poses

_TORCH_NAMES = ("EgoMLP", "EgoMLPConfig", "EgoMLPPlanner", "train_ego_mlp")


def __getattr__(name: str) -> Any:
    """Import the torch-based names from :mod:`adr1.planning.ego_mlp` on first use."""
    if name in _TORCH_NAMES:
        return getattr(importlib.import_module("adr1.planning.ego_mlp"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "COMFORT_CHECKS",
    "comfort_checks",
    "ConstantVelocityPlanner",
    "PLAN_TIMES",
    "Planner",
    "PlannerInput",
    "SequentialPlanner",
    "check_trajectories",
    "SUB_SCORES",
    "PDMConfig",
    "PDMResult",
    "scene_progress",
    "score_scene",
    "score_trajectories",
    "planner_by_name",
    "trainer",
    "ProgressReferences",
    "RuleBasedConfig",
    "RuleBasedPlanner",
    "PDMScene",
    "TrackerConfig",
    "track_trajectories",
    "NUM_STATES",
    "STATE_TIMES",
    "EgoStates",
    "reference_poses",
    "EgoMLP",
    "EgoMLPConfig",
    "EgoMLPPlanner",
    "train_ego_mlp",
]
