"""One counterfactual clip from one safe source clip: decompose, target, trajectory, re-render, verify.

:func:`synthesize_clip` tries the candidates of one failure mode (targets x impact frames, in
a seeded random order, at most ``max_candidates``) and returns the first that passes every
check; each rejected candidate is counted by reason. The random stream is a function of
``(seed, source id, mode)`` alone, so a clip never depends on what else a run did.
"""

from __future__ import annotations

import dataclasses
import time
import zlib
from collections import Counter
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import cast

import numpy as np

from adr1.counterfactual.config import FAILURE_MODES, SynthesisConfig
from adr1.counterfactual.decompose import SceneDecomposition, decompose
from adr1.counterfactual.kinematics import blend_trajectory, limit_violation, motion_profile
from adr1.counterfactual.rerender import counterfactual_clip
from adr1.counterfactual.targets import Target, candidate_targets
from adr1.counterfactual.verify import FailureFrames, failure_frames, judge
from adr1.data.clip import FRAME_DT, Clip, Failure, FailureType
from adr1.occupancy.ego import NAVSIM_EGO, EgoSpec

STEPS: tuple[str, ...] = ("load", "decompose", "targets", "trajectory", "render", "verify", "write")
"""The timed steps of synthesis: read the source, decompose it, select targets, build and
limit-check trajectories, re-stamp the ego channel, verify the failure, write the clip."""
COUNTERFACTUAL_TAG = "counterfactual"
OFFROAD_LEAD_IN_TAG = "offroad-lead-in"
"""Tag of a collision clip whose ego left the drivable area at or before the collision frame."""
_SOURCE_ONLY_TAGS = frozenset({"future_leaves_grid"})


class StepTimer:
    """Wall-clock seconds accumulated per named step (``with timer("verify"): ...``)."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = {}

    @contextmanager
    def __call__(self, step: str) -> Iterator[None]:
        start = time.perf_counter()
        try:
            yield
        finally:
            self.seconds[step] = self.seconds.get(step, 0.0) + time.perf_counter() - start


def counterfactual_id(source_id: str, mode: str) -> str:
    """Id of the ``mode`` counterfactual made from source clip ``source_id``."""
    return f"{source_id}-cf-{mode}"


def clip_rng(seed: int, source_id: str, mode: str) -> np.random.Generator:
    """The random stream of one (seed, source clip, failure mode)."""
    if seed < 0:
        raise ValueError(f"seed must be >= 0, got {seed}")
    return np.random.default_rng([seed, zlib.crc32(source_id.encode("utf-8")), FAILURE_MODES.index(mode)])


@dataclass
class Attempt:
    """The outcome of one (source, mode) search: the accepted ``clip`` (or ``None``), its
    ``target`` and ``frames`` (first failure frames), and the candidates rejected by reason and
    by the kinematic limit they broke."""

    mode: str
    clip: Clip | None = None
    target: Target | None = None
    frames: FailureFrames | None = None
    rejections: Counter[str] = field(default_factory=Counter)
    limit_violations: Counter[str] = field(default_factory=Counter)

    @property
    def candidates_tried(self) -> int:
        """Candidates that got a trajectory (the accepted one included)."""
        return sum(n for reason, n in self.rejections.items() if reason != "no_target") + (self.clip is not None)


def synthesize_clip(
    source: Clip,
    mode: str,
    seed: int,
    config: SynthesisConfig = SynthesisConfig(),
    spec: EgoSpec = NAVSIM_EGO,
    timer: StepTimer | None = None,
    decomposition: SceneDecomposition | None = None,
) -> Attempt:
    """Search for a ``mode`` counterfactual of the safe clip ``source``; see the module docstring.

    ``decomposition`` lets a caller reuse one :func:`decompose` across modes.
    """
    if mode not in FAILURE_MODES:
        raise ValueError(f"unknown failure mode {mode!r}; choose one of {FAILURE_MODES}")
    timer = timer if timer is not None else StepTimer()
    rng = clip_rng(seed, source.id, mode)
    attempt = Attempt(mode=mode)
    if decomposition is None:
        with timer("decompose"):
            decomposition = decompose(source)
    state, horizon = decomposition.ego, source.future
    with timer("targets"):
        targets = candidate_targets(decomposition, mode, source.grid, config, horizon, FRAME_DT, rng, spec)
    if not targets:
        attempt.rejections["no_target"] += 1
        return attempt
    clip_id = counterfactual_id(source.id, mode)
    for n in rng.permutation(len(targets))[: config.max_candidates]:
        target = targets[int(n)]
        with timer("trajectory"):
            poses = blend_trajectory(state, np.asarray(target.aim), target.impact_frame, horizon, FRAME_DT, config.noise_sigma, rng).astype(
                np.float32
            )
            violation = limit_violation(motion_profile(state, poses, FRAME_DT), config.limits)
            inside = bool(source.grid.contains_xy(spec.footprint_corners(poses)).all())
        if violation is not None:
            attempt.rejections["limits"] += 1
            attempt.limit_violations[violation] += 1
            continue
        if not inside:
            attempt.rejections["leaves_grid"] += 1
            continue
        with timer("render"):
            clip = counterfactual_clip(source, state, poses, clip_id, spec)
        with timer("verify"):
            frames = failure_frames(clip, config.offroad_threshold, spec)
            reason = judge(mode, frames, config.allow_offroad_before_collision)
        if reason is not None:
            attempt.rejections[reason] += 1
            continue
        frame = frames.of(mode)
        assert frame is not None  # judge accepted the clip: the failure happens
        tags = [t for t in source.tags if t not in _SOURCE_ONLY_TAGS] + [COUNTERFACTUAL_TAG, f"cf-{mode}"]
        if mode != "offroad" and frames.offroad is not None and frames.offroad <= frame:
            tags.append(OFFROAD_LEAD_IN_TAG)
        attempt.clip = dataclasses.replace(
            clip, failure=Failure(type=cast(FailureType, mode), frame=int(frame), target=target.point), tags=tuple(tags)
        )
        attempt.target, attempt.frames = target, frames
        return attempt
    return attempt
