"""Counterfactual Synthesis: safe driving clips turned into verified failure clips (AD-R1 §3.2, supp. B).

The pipeline, one module per step: :mod:`~adr1.counterfactual.decompose` (static world,
agents, ego of the current frame), :mod:`~adr1.counterfactual.targets` (off-road, static and
dynamic target points), :mod:`~adr1.counterfactual.kinematics` (the blending kinematic model
and its limits), :mod:`~adr1.counterfactual.rerender` (the non-reactive re-rendered clip),
:mod:`~adr1.counterfactual.verify` (geometric failure checks); :mod:`~adr1.counterfactual.synthesize`
runs them for one clip and :mod:`~adr1.counterfactual.pools` fills the training pool and the
Risk Foreseeing Benchmark. :mod:`~adr1.counterfactual.sampler` (PyTorch; imported on first
use) mixes real and counterfactual clips for training; :mod:`~adr1.counterfactual.gallery`
draws them.
"""

import importlib
from typing import Any

from adr1.counterfactual.config import FAILURE_MODES, PAPER_MIX, KinematicLimits, SynthesisConfig, check_mix, quotas
from adr1.counterfactual.decompose import SceneDecomposition, decompose, ego_state
from adr1.counterfactual.kinematics import (
    EgoState,
    MotionProfile,
    blend_positions,
    blend_trajectory,
    blend_weights,
    inertial_positions,
    intercept_positions,
    limit_violation,
    motion_profile,
    path_headings,
)
from adr1.counterfactual.pools import DEFAULT_SPLITS, format_summary, source_groups, synthesize
from adr1.counterfactual.rerender import counterfactual_clip, drivable_base_z
from adr1.counterfactual.synthesize import Attempt, StepTimer, counterfactual_id, synthesize_clip
from adr1.counterfactual.targets import Target, candidate_targets, dynamic_targets, offroad_targets, static_targets
from adr1.counterfactual.verify import REJECTION_REASONS, FailureFrames, failure_frames, judge

_TORCH_NAMES = ("MixedSampler", "mixed_dataset")


def __getattr__(name: str) -> Any:
    """Import the PyTorch sampler names from :mod:`adr1.counterfactual.sampler` on first use."""
    if name in _TORCH_NAMES:
        return getattr(importlib.import_module("adr1.counterfactual.sampler"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "FAILURE_MODES",
    "PAPER_MIX",
    "KinematicLimits",
    "SynthesisConfig",
    "check_mix",
    "quotas",
    "SceneDecomposition",
    "decompose",
    "ego_state",
    "EgoState",
    "MotionProfile",
    "blend_positions",
    "blend_trajectory",
    "blend_weights",
    "inertial_positions",
    "intercept_positions",
    "limit_violation",
    "motion_profile",
    "path_headings",
    "DEFAULT_SPLITS",
    "format_summary",
    "source_groups",
    "synthesize",
    "counterfactual_clip",
    "drivable_base_z",
    "Attempt",
    "StepTimer",
    "counterfactual_id",
    "synthesize_clip",
    "Target",
    "candidate_targets",
    "dynamic_targets",
    "offroad_targets",
    "static_targets",
    "REJECTION_REASONS",
    "FailureFrames",
    "failure_frames",
    "judge",
    "MixedSampler",
    "mixed_dataset",
]
