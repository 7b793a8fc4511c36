"""GRPO refinement of a diffusion planner with a world model as critic (paper §3.3; docs/refine.md).

One step (:func:`grpo_step`): take the step's batch of B train scenarios, sample G stochastic
denoising chains per observation from the policy (under the run's
:class:`~adr1.planning.diffusion.base.Exploration`), let the critic imagine and reward each
chain's trajectory together with the observation's deterministic plan, standardise the rewards
per group (or over the batch) into advantages, and take one AdamW step on
``L = L_RL + λ L_BC - β H`` (gradients clipped to a global norm). The BC term reads a
frozen copy of the pre-trained policy. :func:`refine` runs the steps through
:func:`adr1.train.loop.fit`, which logs, checkpoints and resumes.

``out_dir`` is a planner checkpoint (``config.json`` + safetensors, written by the policy's
``save``; ``adr1 evaluate --planner out_dir`` scores it) whose ``config.json`` key ``refine``
holds what the run was made of, plus ``refine.json`` (the resolved settings),
``metrics.jsonl`` and ``refine_curves.png``. The train state holds the AdamW moments (and torch's
global generator, which no draw uses: every draw is seeded by ``(seed, step)``, :mod:`adr1.rl.batches`).
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import numpy as np
import torch

from adr1.data.store import DatasetStore, open_store
from adr1.io.atomic import atomic_write_bytes
from adr1.planning.diffusion.base import DiffusionPlanner, Exploration
from adr1.planning.diffusion.chains import Chains
from adr1.planning.interface import check_trajectories
from adr1.planning.observation import Observation, observations
from adr1.planning.pdm import score_scene
from adr1.planning.registry import planner_by_name
from adr1.reward import RewardBreakdown
from adr1.rl.advantages import step_advantages
from adr1.rl.alignment import AlignmentCounts
from adr1.rl.batches import BC_STREAM, POLICY_STREAM, ScenarioSampler, TrainItem, stream_seed
from adr1.rl.config import RefineConfig
from adr1.rl.critics import WorldModelCritic, refine_critic
from adr1.rl.losses import bc_loss, grpo_loss, rl_loss
from adr1.rl.metrics import CURVES_FILE, LOGGED_COMPONENTS, plot_curves, step_record
from adr1.train.checkpoint import CONFIG_FILE, MODEL, read_config
from adr1.train.device import to_device
from adr1.train.distributed import DistributedContext
from adr1.train.loop import apply_update, fit
from adr1.train.settings import TrainSettings
from adr1.world_model.protocol import world_model_names

REFINE_FILE = "refine.json"


@dataclass
class RefineResult:
    """What :func:`refine` leaves: the refined ``policy`` (on every rank), its ``step``, the
    step it ``resumed_from`` (0 for a fresh run), the ``out`` folder and the metrics ``records``."""

    policy: DiffusionPlanner
    out: Path
    step: int
    resumed_from: int
    records: list[dict[str, Any]]

    @property
    def last(self) -> dict[str, Any] | None:
        """The last metrics record, or ``None`` when no step was logged."""
        return self.records[-1] if self.records else None


def load_policy(checkpoint: str | os.PathLike[str]) -> DiffusionPlanner:
    """The planner of a checkpoint folder, refused unless it is a :class:`DiffusionPlanner` (a stochastic policy)."""
    planner = planner_by_name(os.fspath(checkpoint))
    if not isinstance(planner, DiffusionPlanner):
        raise ValueError(
            f"{checkpoint}: planner {planner.name!r} cannot be refined by GRPO: it needs a diffusion planner "
            "with a stochastic sampler and log_prob (kinds diffusion-drive, dit-ddim)"
        )
    return planner


def checkpoint_fingerprint(folder: str | os.PathLike[str]) -> dict[str, Any]:
    """``path`` (resolved), ``kind``, ``step`` and ``model_sha256`` of a planner checkpoint folder."""
    meta = read_config(folder)
    weights = Path(folder) / meta["files"][MODEL]
    return {
        "path": str(Path(folder).resolve()),
        "kind": meta["planner"],
        "step": meta["step"],
        "model_sha256": hashlib.sha256(weights.read_bytes()).hexdigest(),
    }


def concat_chains(parts: Sequence[Chains], dim: int = 0) -> Chains:
    """Chains stacked along B (``dim=0``: several observations) or G (``dim=1``: more members of the same groups)."""
    choices = None if parts[0].choices is None else torch.cat([cast(torch.Tensor, c.choices) for c in parts], dim)
    return Chains(
        states=torch.cat([c.states for c in parts], dim), choices=choices, trajectories=torch.cat([c.trajectories for c in parts], dim)
    )


def exploration_of(config: RefineConfig) -> Exploration:
    """The behaviour policy of a run's training chains (its τ, start-noise scale and η)."""
    return Exploration(config.anchor_temperature, config.start_noise_scale, config.eta)


def _checked(chains: Chains, batch: int, group: int, where: str) -> Chains:
    want = (batch, group, 8, 3)
    if tuple(chains.trajectories.shape) != want:
        raise ValueError(f"{where}: sample() returned trajectories of shape {list(chains.trajectories.shape)}, expected {list(want)}")
    for i in range(batch):
        check_trajectories(chains.trajectories[i].detach().double().cpu().numpy(), where=f"{where}, observation {i}")
    return chains


def sample_groups(
    policy: DiffusionPlanner, obs: Observation, group: int, seeds: Sequence[int], where: str, exploration: Exploration | None = None
) -> Chains:
    """G stochastic chains for each of the B observations, observation ``i`` drawn from a generator seeded ``seeds[i]``.

    One ``sample`` call per observation (under ``exploration``; ``None``: the policy's own), so
    its draws do not depend on which other observations share the batch (or the rank). Raises
    ``ValueError`` naming ``where`` for chains of the wrong shape or with a non-finite trajectory.
    """
    parts = []
    for i, seed in enumerate(seeds):
        generator = torch.Generator(device=obs.device).manual_seed(seed)
        parts.append(policy.sample(obs.index(slice(i, i + 1)), group, generator, stochastic=True, exploration=exploration))
    return _checked(concat_chains(parts), len(obs), group, where)


def deterministic_chains(policy: DiffusionPlanner, obs: Observation, where: str) -> Chains:
    """float[B, 1, ...]: each observation's deterministic chain, whose trajectory is the plan ``adr1 evaluate`` scores."""
    return _checked(policy.sample(obs, 1, stochastic=False), len(obs), 1, where + " (deterministic plan)")


def judge(
    items: Sequence[TrainItem], trajectories: Sequence[np.ndarray], scores: Sequence[RewardBreakdown], ranks: DistributedContext
) -> tuple[torch.Tensor, AlignmentCounts]:
    """What the PDM score says of this rank's candidates float[b, G + 1, 8, 3] (chains, then the deterministic plan), beside the
    critic's ``scores``: their PDMS float[b, G + 1] and the alignment counts of the whole batch (summed over ranks). Only logged."""
    judged = [score_scene(it.scene, plans, it.reference_progress) for it, plans in zip(items, trajectories)]
    counts = sum((AlignmentCounts().add_group(s, pdm) for s, pdm in zip(scores, judged)), AlignmentCounts())
    pdms = torch.from_numpy(np.stack([pdm.pdms for pdm in judged]))
    return pdms, AlignmentCounts.from_vector(ranks.sum(torch.from_numpy(counts.as_vector())).numpy())


def grpo_step(
    step: int,
    items: Sequence[TrainItem],
    policy: DiffusionPlanner,
    reference: DiffusionPlanner,
    critic: WorldModelCritic,
    optimizer: torch.optim.Optimizer,
    config: RefineConfig,
    ranks: DistributedContext,
    device: torch.device,
) -> dict[str, Any]:
    """One GRPO update on the step's whole batch ``items`` (this rank takes its shard); returns the metrics record.

    The critic scores each observation's G chains and its deterministic plan in one call; the
    plan joins the group as member G+1 only with ``include_deterministic``. Advantages are
    standardised (and, for the null control, permuted) on the full batch's rewards, the same on
    every rank, and each rank takes its rows.
    """
    rows = ranks.shard(len(items))
    mine, share, total = items[rows.start : rows.stop], len(rows) / len(items), len(items)
    where = f"refine step {step + 1}: policy {policy.name} sampling scenarios {[it.id for it in mine]}"
    obs = observations([it.input for it in mine], device)
    explore = exploration_of(config)
    chains = sample_groups(policy, obs, config.group, [stream_seed(config.seed, step, i, POLICY_STREAM) for i in rows], where, explore)
    plans = deterministic_chains(policy, obs, where)
    members = config.group + int(config.include_deterministic)
    trajectories = [torch.cat([chains.trajectories[j], plans.trajectories[j]]).double().cpu().numpy() for j in range(len(mine))]
    scores = [critic.score(it.history, trajectories[j]) for j, it in enumerate(mine)]
    rewards = torch.from_numpy(np.stack([s.total[:members] for s in scores]))  # [b, G or G+1]
    plan_rewards = torch.from_numpy(np.stack([s.total[config.group] for s in scores]))  # [b]
    full_rewards = ranks.gather_rows(rewards, rows, total)
    full_advantages = step_advantages(full_rewards, config, step)
    advantages = full_advantages[rows.start : rows.stop]  # [b, G or G+1]
    trained = concat_chains([chains, plans], dim=1) if config.include_deterministic else chains
    log_probs = policy.log_prob(obs, trained, explore)  # [b, G or G+1], differentiable
    if tuple(log_probs.shape) != tuple(rewards.shape) or not bool(torch.isfinite(log_probs).all()):
        raise ValueError(f"{where}: log_prob() returned {list(log_probs.shape)} values, not finite float[{len(mine)}, {members}]")
    l_rl = rl_loss(log_probs, advantages)
    entropy = None
    if policy.has_choices:
        with torch.set_grad_enabled(config.entropy_weight > 0):
            entropy = policy.choice_entropy(obs, config.anchor_temperature)  # [b], nats
    l_bc = None
    if config.bc_weight > 0:
        seeds = [stream_seed(config.seed, step, i, BC_STREAM) for i in rows]
        if config.bc == "reference-chains":
            l_bc = bc_loss(
                policy,
                obs,
                "reference-chains",
                reference_chains=sample_groups(reference, obs, config.bc_group, seeds, where + " (reference policy)"),
            )
        else:
            l_bc = bc_loss(
                policy,
                obs,
                "expert-denoising",
                expert=torch.from_numpy(np.stack([it.expert for it in mine])).to(device),
                generators=[torch.Generator(device=device).manual_seed(s) for s in seeds],
            )
    loss = grpo_loss(l_rl, l_bc, config.bc_weight, None if entropy is None else entropy.mean(), config.entropy_weight)
    params = [p for p in policy.parameters() if p.requires_grad]
    # shard mean x share, summed over ranks = full-batch mean
    grad_norm = apply_update(loss * share, optimizer, params, config.max_grad_norm, reduce=ranks.sum_gradients)
    assert grad_norm is not None  # max_grad_norm is positive (RefineConfig), so the norm is measured

    pdms, alignment = judge(mine, trajectories, scores, ranks)
    components = torch.from_numpy(np.stack([np.stack([getattr(s, c)[:members] for c in LOGGED_COMPONENTS], axis=-1) for s in scores]))
    parts = [loss, l_rl, torch.zeros(()) if l_bc is None else l_bc]
    sums = ranks.sum(torch.stack([p.detach().double().cpu() for p in parts]) * share)
    choices = None
    if entropy is not None and chains.choices is not None:
        distinct = torch.tensor([float(len(torch.unique(c))) for c in chains.choices], dtype=torch.float64)
        choices = (ranks.gather_rows(entropy.detach().double().cpu(), rows, total), ranks.gather_rows(distinct, rows, total))
    return step_record(
        step + 1,
        optimizer.param_groups[0]["lr"],
        float(sums[0]),
        float(sums[1]),
        None if l_bc is None else float(sums[2]),
        float(grad_norm),
        full_rewards,
        ranks.gather_rows(components, rows, total),
        full_advantages,
        ranks.gather_rows(log_probs.detach().double().cpu(), rows, total),
        deterministic_rewards=ranks.gather_rows(plan_rewards, rows, total),
        pdms=ranks.gather_rows(pdms, rows, total),
        alignment=alignment,
        anchor_entropy=None if choices is None else choices[0],
        distinct_anchors=None if choices is None else choices[1],
    )


def run_settings(
    policy: str | os.PathLike[str], world_model: str | os.PathLike[str], store: DatasetStore, config: RefineConfig
) -> dict[str, Any]:
    """What a run is made of; a resumed run must match it exactly (``config.json`` key ``refine``)."""
    return {
        "policy": checkpoint_fingerprint(policy),
        "world_model": world_model_fingerprint(world_model),
        "data": str(Path(store.root).resolve()),
        "split": "train",
        "config": config.identity(),
    }


def world_model_fingerprint(world_model: str | os.PathLike[str]) -> str | dict[str, str]:
    """A registered name as it is; a checkpoint as its resolved ``path`` and the ``sha256`` of its file (a folder: of
    its ``config.json``, which names the step and weight files)."""
    text = os.fspath(world_model)
    if text in world_model_names():
        return text
    path = Path(text)
    identity = path / CONFIG_FILE if path.is_dir() else path
    digest = hashlib.sha256(identity.read_bytes()).hexdigest() if identity.is_file() else ""
    return {"path": str(path.resolve()), "sha256": digest}


def refine(
    policy: str | os.PathLike[str],
    world_model: str | os.PathLike[str],
    data: str | os.PathLike[str] | DatasetStore,
    out_dir: str | os.PathLike[str],
    config: RefineConfig = RefineConfig(),
    progress: bool = True,
) -> RefineResult:
    """Refine the pre-trained planner checkpoint ``policy`` with GRPO to ``config.steps`` steps.

    ``world_model`` is a registered world-model name (``oracle``, ``constant-velocity``,
    ``copy-last``) or a checkpoint path (:func:`~adr1.world_model.load_world_model`);
    ``data`` a dataset of Scenarios whose ``train`` split is refined on. A checkpoint of the
    same settings already in ``out_dir`` is resumed and continues exactly as an uninterrupted
    run; one of other settings is an error naming the field. Under torchrun (``WORLD_SIZE`` >
    1) every rank runs this with the same arguments; rank 0 writes.
    """
    ctx = DistributedContext.setup(device=config.device)
    try:
        return _refine(Path(policy), world_model, data, Path(out_dir), config, progress, ctx)
    finally:
        ctx.close()


class _RefineTrainer:
    """GRPO on a diffusion policy as a :class:`~adr1.train.loop.Trainer` (every draw seeded by ``(seed, step)``)."""

    kind_key = "planner"

    def __init__(
        self,
        policy: DiffusionPlanner,
        reference: DiffusionPlanner,
        critic: WorldModelCritic,
        sampler: ScenarioSampler,
        config: RefineConfig,
        settings: dict[str, Any],
        resolved: dict[str, Any],
        out: Path,
        ctx: DistributedContext,
        device: torch.device,
    ) -> None:
        self.generators: dict[str, torch.Generator] = {}
        self.model, self.kind, self.name = policy, policy.kind, f"refine ({critic.name})"
        self.reference, self.critic, self.sampler, self.config = reference, critic, sampler, config
        self.settings, self.resolved, self.out, self.ctx, self.device = settings, resolved, out, ctx, device

    def parameters(self) -> Any:
        return [p for p in self.model.parameters() if p.requires_grad]

    def fingerprint(self) -> dict[str, Any]:
        return {"refine": self.settings}

    def begin(self, start: int) -> None:
        if self.ctx.is_main:
            atomic_write_bytes(self.out / REFINE_FILE, (json.dumps(self.resolved, indent=2, sort_keys=True) + "\n").encode("utf-8"))

    def train_step(self, step: int, optimizer: torch.optim.Optimizer) -> dict[str, Any]:
        return grpo_step(
            step,
            self.sampler.batch(step, self.config.batch_size),
            self.model,
            self.reference,
            self.critic,
            optimizer,
            self.config,
            self.ctx,
            self.device,
        )

    def checkpoint_extra(self, step: int, record: dict[str, Any], final: bool) -> dict[str, Any]:
        return {"model": self.model.config.to_dict()}

    def postfix(self, record: dict[str, Any]) -> dict[str, str]:
        return {
            "reward": f"{record['reward_mean']:.2f}",
            "det": f"{record['deterministic_reward']:.2f}",
            "coll": f"{record['collision_share']:.2f}",
            "l_rl": f"{record['l_rl']:.3f}",
        }

    def plot(self, records: Sequence[dict[str, Any]], out: Path) -> None:
        c = self.config
        plot_curves(
            list(records),
            out / CURVES_FILE,
            f"GRPO refinement of {self.settings['policy']['kind']}, critic "
            f"{self.critic.name} (G={c.group}, B={c.batch_size}, λ={c.bc_weight}, {c.bc})",
        )


def _refine(
    pretrained: Path,
    world_model: str | os.PathLike[str],
    data: str | os.PathLike[str] | DatasetStore,
    out: Path,
    config: RefineConfig,
    progress: bool,
    ctx: DistributedContext,
) -> RefineResult:
    if out.resolve() == pretrained.resolve():
        raise ValueError(f"--out {out} is the --policy checkpoint: refining would overwrite the pre-trained policy")
    if config.batch_size < ctx.world:
        raise ValueError(f"--batch-size {config.batch_size} is smaller than the {ctx.world} ranks: every rank needs an observation")
    store = open_store(data)
    sampler = ScenarioSampler(store, "train", config.seed, curated=config.train_scenarios == "curated")
    critic = refine_critic(world_model, store, config)
    settings = run_settings(pretrained, world_model, store, config)
    device = ctx.device(config.device)
    to_device(critic.world_model, device)
    reference = load_policy(pretrained).to(device).eval().requires_grad_(False)
    policy = load_policy(pretrained).to(device).eval()  # eval: log_prob is the density the sampler drew from
    resolved = {
        **settings,
        "reward": critic.reward.to_dict(),
        "critic": critic.name,
        "steps": config.steps,
        "checkpoint_every": config.checkpoint_every,
        "device": str(device),
        "world_size": ctx.world,
    }
    trainer = _RefineTrainer(policy, reference, critic, sampler, config, settings, resolved, out, ctx, device)
    train = TrainSettings(
        steps=config.steps,
        batch_size=config.batch_size,
        lr=config.lr,
        grad_clip=config.max_grad_norm,
        optimizer="adamw",
        weight_decay=config.weight_decay,
        seed=config.seed,
        checkpoint_every=config.checkpoint_every,
    )
    result = fit(trainer, out, train, ctx, progress=progress)
    return RefineResult(policy=policy, out=out, step=result.step, resumed_from=result.resumed_from, records=result.records)


__all__ = [
    "REFINE_FILE",
    "RefineResult",
    "checkpoint_fingerprint",
    "concat_chains",
    "deterministic_chains",
    "exploration_of",
    "grpo_step",
    "judge",
    "load_policy",
    "refine",
    "run_settings",
    "sample_groups",
    "world_model_fingerprint",
]
