"""GRPO steps per second at the ``tiny`` preset on this CPU, and where a step's time goes.

A tiny dataset is generated (``--logs`` procedural logs, or ``--data``), a ``diffusion-drive``
planner is pre-trained on it for ``--pretrain-steps`` steps (or ``--policy``: its speed does not
depend on how well it is trained), and :func:`adr1.rl.grpo_step` — the very step ``adr1 refine``
takes — is run ``--steps`` times per critic and per torch thread count, after one warm-up step.
The time of each phase is measured inside those real steps by wrapping the functions the
step calls: the policy's ``sample`` (G chains per observation, and the deterministic plan), the
reference's ``sample`` (the L_BC chains), the critic's tracking of every candidate, the world
model's ``imagine``, the extrapolation of the last second, ``compute_rewards``, the PDM scoring of
the candidates for the alignment diagnostic (logged, never trained on), the policy's ``log_prob``
(L_RL and L_BC together), ``backward`` and the AdamW ``step``; "other" is the rest
(observations, advantages, clipping, the comfort checks, the metrics record). The baseline, measured in the
same process, is one deterministic ``plan_batch`` of the same B inputs (what ``adr1
evaluate`` spends on them). Run from the repository root:

    python benchmarks/grpo_speed.py --out docs/benchmarks/grpo_speed.md
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from collections import defaultdict
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import torch

import adr1.rl.critics as critics
import adr1.rl.refine as refine_module
from adr1.data.store import DatasetStore
from adr1.planning.diffusion.train import train_diffusion_drive
from adr1.planning.registry import pretraining
from adr1.rl import RefineConfig, grpo_step, load_policy
from adr1.rl.batches import ScenarioSampler
from adr1.rl.critics import refine_critic
from adr1.train.distributed import DistributedContext
from adr1.world.generate import generate
from report import command_line, load_average, machine_line, report_text, write_report
from timing import median_time

PHASES = (
    "sample (policy)",
    "sample (reference, L_BC)",
    "track",
    "imagine",
    "extrapolate",
    "reward",
    "judge (PDM, logged)",
    "log_prob",
    "backward",
    "AdamW step",
    "other",
)


class PhaseClock:
    """Wall time per phase, accumulated by wrapped callables."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = defaultdict(float)

    def wrap(self, phase: str, fn: Callable[..., Any]) -> Callable[..., Any]:
        def timed(*args: Any, **kwargs: Any) -> Any:
            start = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                self.seconds[phase] += time.perf_counter() - start

        return timed


def measure(
    policy_dir: Path, store: DatasetStore, world_model: str, config: RefineConfig, steps: int, cached: bool = True
) -> tuple[float, dict[str, float], float]:
    """``(median seconds per step, share of each phase, median seconds of the plan_batch baseline)``.

    ``cached=False`` sets a learned critic's ``cached_rollout`` off (the reference rollout that re-decodes every earlier frame).
    """
    policy = load_policy(policy_dir).eval()
    reference = load_policy(policy_dir).eval().requires_grad_(False)
    critic = refine_critic(world_model, store, config)
    if not cached:
        critic.world_model.cached_rollout = False  # type: ignore[attr-defined]  # only learned critics reach here
    optimizer = torch.optim.AdamW(policy.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    sampler = ScenarioSampler(store, "train", config.seed)
    clock = PhaseClock()
    policy.sample = clock.wrap("sample (policy)", policy.sample)
    reference.sample = clock.wrap("sample (reference, L_BC)", reference.sample)
    policy.log_prob = clock.wrap("log_prob", policy.log_prob)
    critic.world_model.imagine = clock.wrap("imagine", critic.world_model.imagine)
    optimizer.step = clock.wrap("AdamW step", optimizer.step)
    originals = (critics.compute_rewards, critics.track_trajectories, critics.extend_horizon, refine_module.score_scene)
    original_backward = torch.Tensor.backward
    critics.compute_rewards = clock.wrap("reward", originals[0])
    critics.track_trajectories = clock.wrap("track", originals[1])
    critics.extend_horizon = clock.wrap("extrapolate", originals[2])
    refine_module.score_scene = clock.wrap("judge (PDM, logged)", originals[3])
    torch.Tensor.backward = clock.wrap("backward", original_backward)
    try:
        grpo_step(
            0, sampler.batch(0, config.batch_size), policy, reference, critic, optimizer, config, DistributedContext(), torch.device("cpu")
        )
        clock.seconds.clear()
        totals = []
        for step in range(1, steps + 1):
            items = sampler.batch(step, config.batch_size)
            start = time.perf_counter()
            grpo_step(step, items, policy, reference, critic, optimizer, config, DistributedContext(), torch.device("cpu"))
            totals.append(time.perf_counter() - start)
    finally:
        critics.compute_rewards, critics.track_trajectories, critics.extend_horizon, refine_module.score_scene = originals
        torch.Tensor.backward = original_backward
    total = sum(totals)
    shares = {phase: clock.seconds.get(phase, 0.0) / total for phase in PHASES[:-1]}
    shares["other"] = 1.0 - sum(shares.values())
    inputs = [it.input for it in sampler.batch(0, config.batch_size)]
    baseline = median_time(lambda: policy.plan_batch(inputs), max(3, steps))
    return statistics.median(totals), shares, baseline


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=None, help="dataset of Scenarios (default: generate --logs tiny logs)")
    parser.add_argument("--logs", type=int, default=3, help="procedural logs to generate when --data is not given")
    parser.add_argument("--policy", type=Path, default=None, help="diffusion planner checkpoint (default: pre-train one)")
    parser.add_argument("--pretrain-steps", type=int, default=20, help="imitation steps of the default policy")
    parser.add_argument("--world-models", nargs="+", default=["oracle", "constant-velocity"], help="critics to time")
    parser.add_argument("--threads", nargs="+", type=int, default=[1, 2], help="torch intra-op thread counts to time")
    parser.add_argument("--steps", type=int, default=5, help="timed GRPO steps per row (after one warm-up)")
    parser.add_argument(
        "--uncached",
        action="store_true",
        help="also time each learned critic (a checkpoint path) with cached_rollout=False, the rollout without its decoder cache",
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of the generated data, the pre-training and the steps")
    parser.add_argument("--out", type=Path, default=None, help="write the table and the command to this markdown file")
    args = parser.parse_args(argv)
    if args.steps < 1:
        parser.error("--steps must be at least 1")
    config = RefineConfig(seed=args.seed)
    load_before = load_average()
    with tempfile.TemporaryDirectory() as tmp:
        if args.data is None:
            generate(Path(tmp) / "data", "tiny", logs=args.logs, seed=args.seed, workers=1, progress=False)
        store = DatasetStore.open(args.data or Path(tmp) / "data")
        policy_dir = args.policy
        if policy_dir is None:
            policy_dir = Path(tmp) / "policy"
            settings = replace(pretraining("diffusion-drive"), steps=args.pretrain_steps, seed=args.seed)
            train_diffusion_drive(store, policy_dir, settings=settings, progress=False)
        rows = []
        for threads in args.threads:
            torch.set_num_threads(threads)
            runs = [(w, True) for w in args.world_models]
            runs += [(w, False) for w in args.world_models if args.uncached and Path(w).is_dir()]
            for world_model, cached in runs:
                seconds, shares, baseline = measure(policy_dir, store, world_model, config, args.steps, cached)
                label = world_model if cached else f"{world_model} (`cached_rollout=False`)"
                rows.append(
                    f"| {label} | {threads} | {1 / seconds:.2f} | {seconds:.2f} | {seconds / baseline:.0f}x | "
                    + " | ".join(f"{100 * shares[p]:.0f}" for p in PHASES)
                    + " |"
                )
                print(rows[-1])
        policy = load_policy(policy_dir)
        planner = f"`{policy.kind}` ({sum(p.numel() for p in policy.parameters())} parameters, {policy.num_steps} DDIM steps per chain)"
        train = len(ScenarioSampler(store, "train").ids)
    body = [
        f"One `grpo_step` of the default `adr1 refine` settings — B = {config.batch_size} observations, G = {config.group} chains "
        f"each and the deterministic plan, L_BC from {config.bc_group} reference chains per observation (λ = {config.bc_weight}), "
        f"the tracked plan rewarded over {config.horizon} poses of which F = {config.frames} are imagined — on the `tiny` grid, "
        f"planner {planner}, {train} train scenarios; median of {args.steps} steps "
        'after a warm-up. "x plan" is a step\'s time over one deterministic `plan_batch` of the same B inputs, measured '
        "in the same process. Phase columns are % of the step. A critic given as a path is a learned world-model "
        'checkpoint (`load_world_model(path)`); "(`cached_rollout=False`)" is the same critic with the rollout that '
        "re-decodes every earlier frame at each step (the reference the KV-cached default reproduces).",
        "",
        "| critic | torch threads | steps / s | s / step | x plan | " + " | ".join(PHASES) + " |",
        "|---|---|---|---|---|" + "---|" * len(PHASES),
        *rows,
        "",
        f"A refine run of the default {config.steps} steps therefore takes about {config.steps} x s / step plus ~10 s of "
        "start-up (loading, imports) and the checkpoints.",
    ]
    text = report_text("GRPO step speed", body, machine_line(load_before, {"torch": torch.__version__}), command_line(__file__, argv))
    if args.out is not None:
        write_report(args.out, text)
    else:
        print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
