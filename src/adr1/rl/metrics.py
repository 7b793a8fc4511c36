"""What a GRPO run logs per step (``metrics.jsonl``) and its picture (``refine_curves.png``).

A record is computed from the whole step's batch (all ranks' rows), so it is the same
whatever the number of ranks. Keys:

- ``step`` (1-based: the record after the ``step``-th optimiser update), ``lr``;
- ``loss`` = ``l_rl`` + λ ``l_bc`` (``l_bc`` is ``null`` when λ = 0), ``grad_norm`` (global L2 norm
  before clipping);
- ``reward_mean``, ``reward_std`` (over all B·G candidates), ``reward_min``, ``reward_max``,
  ``reward_group_std`` (mean over groups of the within-group std: what GRPO learns from);
- ``collision``, ``offroad``, ``clearance``, ``stability``, ``progress``, ``velocity``,
  ``safety_penalty``: means over candidates of the reward components (non-negative
  magnitudes, see :mod:`adr1.reward`), switched-off components included;
- ``collision_share`` / ``offroad_share``: share of candidates with a collision (offroad) term > 0;
- ``advantage_range``: mean over groups of max A − min A; ``flat_groups``: share of groups
  whose rewards are all equal (their advantages are zero, they teach nothing);
- ``log_prob_mean``: mean log π_θ of the sampled chains (before the update);
- ``deterministic_reward``: mean over the batch's observations of the critic's reward of the
  deterministic plan (η = 0 from the argmax anchor: the plan ``adr1 evaluate`` scores);
- planners with a categorical choice (diffusion-drive) only: ``anchor_entropy``, mean over
  observations of the entropy (nats) of the tempered choice softmax(logits / τ), and
  ``distinct_anchors``, mean over groups of the number of distinct anchors the G chains drew;
- ``pdms_mean`` / ``deterministic_pdms``: the PDM score (×1, true future, NAVSIM v1 with its
  tracker) of the sampled chains / of the deterministic plans — what the judge says, logged
  beside what the critic says and never trained on;
- ``align_*``: the alignment diagnostic of the step's G + 1 candidates per observation
  (:mod:`adr1.rl.alignment`): ``align_collision_recall``, ``align_offroad_recall``, the two
  ``align_*_false_alarms`` shares, ``align_spearman`` (``null`` where undefined) and the counts
  they come from; :func:`run_alignment` sums a run's.

With ``include_deterministic`` the groups have G+1 members (the deterministic plan last), and
the reward, component, advantage and log π statistics are over those G+1.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import fields
from pathlib import Path
from typing import Any

import torch

from adr1.reward import COMPONENTS
from adr1.rl.alignment import AlignmentCounts
from adr1.table import Column
from adr1.train.curves import plot_training_curves

CURVES_FILE = "refine_curves.png"
ALIGNMENT_PREFIX = "align_"
"""Prefix of the alignment diagnostic's keys in a metrics record."""
LOGGED_COMPONENTS: tuple[str, ...] = (*COMPONENTS, "safety_penalty")
"""Reward breakdown fields logged per step, in this order (the columns of ``components`` in :func:`step_record`)."""


def step_record(
    step: int,
    lr: float,
    loss: float,
    l_rl: float,
    l_bc: float | None,
    grad_norm: float,
    rewards: torch.Tensor,
    components: torch.Tensor,
    advantages: torch.Tensor,
    log_probs: torch.Tensor,
    *,
    deterministic_rewards: torch.Tensor | None = None,
    anchor_entropy: torch.Tensor | None = None,
    distinct_anchors: torch.Tensor | None = None,
    pdms: torch.Tensor | None = None,
    alignment: AlignmentCounts | None = None,
) -> dict[str, Any]:
    """The metrics record of one step from the full batch.

    ``rewards``, ``advantages``, ``log_probs`` float[B, G]; ``components`` float[B, G, C] with the
    C = len(:data:`LOGGED_COMPONENTS`) breakdown fields in that order. ``deterministic_rewards``,
    ``anchor_entropy`` (nats) and ``distinct_anchors`` float[B], one per observation; ``pdms``
    float[B, G + 1] the PDM score of each chain, then of the deterministic plan; ``alignment`` the
    step's :class:`~adr1.rl.alignment.AlignmentCounts` (its shares and counts are logged under
    ``align_``). A key whose values are ``None`` is left out of the record.
    """
    r = rewards.double()
    record: dict[str, Any] = {
        "step": int(step),
        "lr": float(lr),
        "loss": float(loss),
        "l_rl": float(l_rl),
        "l_bc": None if l_bc is None else float(l_bc),
        "grad_norm": float(grad_norm),
        "reward_mean": float(r.mean()),
        "reward_std": float(r.std(unbiased=False)),
        "reward_min": float(r.min()),
        "reward_max": float(r.max()),
        "reward_group_std": float(r.std(dim=1, unbiased=False).mean()),
    }
    for k, name in enumerate(LOGGED_COMPONENTS):
        record[name] = float(components[..., k].double().mean())
    record["collision_share"] = float((components[..., LOGGED_COMPONENTS.index("collision")] > 0).double().mean())
    record["offroad_share"] = float((components[..., LOGGED_COMPONENTS.index("offroad")] > 0).double().mean())
    a = advantages.double()
    record["advantage_range"] = float((a.amax(dim=1) - a.amin(dim=1)).mean())
    record["flat_groups"] = float((r.amax(dim=1) == r.amin(dim=1)).double().mean())
    record["log_prob_mean"] = float(log_probs.double().mean())
    for name, values in (
        ("deterministic_reward", deterministic_rewards),
        ("anchor_entropy", anchor_entropy),
        ("distinct_anchors", distinct_anchors),
    ):
        if values is not None:
            record[name] = float(values.double().mean())
    if pdms is not None:
        record["pdms_mean"] = float(pdms[:, :-1].double().mean())
        record["deterministic_pdms"] = float(pdms[:, -1].double().mean())
    if alignment is not None:
        record.update({f"{ALIGNMENT_PREFIX}{k}": v for k, v in alignment.summary().items()})
    return record


def run_summary(records: Sequence[dict[str, Any]], last: int = 10) -> dict[str, Any]:
    """What a run's log says in a few numbers: ``steps``; the means over its first and last ``last`` steps of the
    deterministic plan's PDMS (``deterministic_pdms_first`` / ``_last``), the sampled chains' PDMS and the anchor entropy
    over the last steps (``None`` where not logged); and the run's ``alignment`` (:func:`run_alignment`'s summary)."""

    def mean(key: str, part: Sequence[dict[str, Any]]) -> float | None:
        values = [float(r[key]) for r in part if r.get(key) is not None]
        return sum(values) / len(values) if values else None

    head, tail = records[:last], records[-last:]
    return {
        "steps": len(records),
        "deterministic_pdms_first": mean("deterministic_pdms", head),
        "deterministic_pdms_last": mean("deterministic_pdms", tail),
        "sampled_pdms_last": mean("pdms_mean", tail),
        "anchor_entropy_last": mean("anchor_entropy", tail),
        "alignment": run_alignment(records).summary(),
    }


REFINE_COLUMNS: tuple[Column, ...] = (
    Column("steps", "steps", digits=0),
    Column("B", "batch_size", digits=0),
    Column("G", "group", digits=0),
    Column("train det. PDMS first 10", "deterministic_pdms_first", 100.0),
    Column("train det. PDMS last 10", "deterministic_pdms_last", 100.0),
    Column("train sampled PDMS last 10", "sampled_pdms_last", 100.0),
    Column("anchor entropy (nats)", "anchor_entropy_last", digits=2),
    Column("collision recall %", "alignment.collision_recall", 100.0, digits=0),
    Column("DA recall %", "alignment.offroad_recall", 100.0, digits=0),
    Column("collision false alarms %", "alignment.collision_false_alarms", 100.0, digits=0),
    Column("Spearman reward–PDMS", "alignment.spearman", digits=2),
)
"""The columns of a table of refinement runs (:func:`run_summary` plus the run's ``batch_size`` and ``group``), one row per run."""


def run_alignment(records: Sequence[dict[str, Any]]) -> AlignmentCounts:
    """The alignment counts of a whole run: the sum of every step's ``align_`` counts (steps logged before it existed count 0)."""
    total = AlignmentCounts()
    for record in records:
        counts = {f.name: record.get(f"{ALIGNMENT_PREFIX}{f.name}", 0) for f in fields(AlignmentCounts) if f.name != "spearman_sum"}
        rho, ranked = record.get(f"{ALIGNMENT_PREFIX}spearman"), counts["ranked_groups"]
        total = total + AlignmentCounts(**counts, spearman_sum=float(rho) * ranked if rho is not None else 0.0)
    return total


SMOOTHING = 10
"""Steps of the trailing mean drawn over the per-step reward (batches differ, so the raw mean is noisy)."""
CURVE_PANELS: dict[str, tuple[str, ...]] = {
    "GRPO loss L_RL": ("l_rl",),
    "BC loss L_BC (before λ)": ("l_bc",),
    "critic reward": ("reward_mean", f"reward_mean, mean of last {SMOOTHING} steps", "reward_group_std", "deterministic_reward"),
    "PDM score of the candidates (true future)": ("pdms_mean", "deterministic_pdms"),
    "reward alignment with PDM": (
        f"{ALIGNMENT_PREFIX}collision_recall",
        f"{ALIGNMENT_PREFIX}offroad_recall",
        f"{ALIGNMENT_PREFIX}spearman",
    ),
    "share of candidates / groups": ("collision_share", "offroad_share", "flat_groups"),
}
"""The panels of ``refine_curves.png``: title -> metrics keys."""


def plot_curves(records: Sequence[dict[str, Any]], path: Path, title: str) -> Path:
    """Losses, reward (raw and trailing mean) and collision / off-road / flat-group shares per step, as a PNG at ``path``."""
    smooth = f"reward_mean, mean of last {SMOOTHING} steps"
    rewards = [r["reward_mean"] for r in records]
    shown = [{**r, smooth: sum(rewards[max(0, n + 1 - SMOOTHING) : n + 1]) / min(n + 1, SMOOTHING)} for n, r in enumerate(records)]
    return plot_training_curves(shown, CURVE_PANELS, path, suptitle=title)
