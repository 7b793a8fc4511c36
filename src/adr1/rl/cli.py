"""``adr1 refine``: GRPO refinement of a pre-trained diffusion planner with a world model as critic."""

from __future__ import annotations

import argparse
import os

from adr1.train.metrics import METRICS_FILE
from adr1.reward import GROUPS
from adr1.rl.config import BC_MODES, RefineConfig

_DEFAULTS = RefineConfig()


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``refine`` sub-command."""
    p = sub.add_parser("refine", help="refine a diffusion planner with GRPO, a world model imagining each candidate's future",
                       description="Per step: sample G stochastic denoising chains per train scenario from the policy, "
                                   "imagine the first F poses of each with the world model, reward them with the 4D reward, "
                                   "standardise per group and take an AdamW step on L_RL + λ L_BC. DIR becomes a planner "
                                   "checkpoint (adr1 evaluate --planner DIR); a rerun with the same DIR resumes. Under "
                                   "torchrun each rank takes its share of the batch. See docs/refine.md.")
    p.add_argument("--policy", required=True, metavar="CHECKPOINT",
                   help="pre-trained diffusion planner checkpoint (adr1 pretrain-policy --planner diffusion-drive|dit-ddim)")
    p.add_argument("--world-model", required=True, metavar="W",
                   help="critic: oracle (the true future), constant-velocity, copy-last, or a world-model checkpoint path "
                        "(the IWM, the optimistic baseline)")
    p.add_argument("--data", required=True, metavar="DATASET", help="dataset of Scenarios; its train split is refined on")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (created, or resumed)")
    p.add_argument("--group", type=int, default=_DEFAULTS.group, metavar="G", help=f"rollouts per observation (default {_DEFAULTS.group})")
    p.add_argument("--batch", type=int, default=_DEFAULTS.batch, metavar="B", help=f"observations per step (default {_DEFAULTS.batch})")
    p.add_argument("--steps", type=int, default=_DEFAULTS.steps, metavar="N", help=f"optimiser steps in total (default {_DEFAULTS.steps})")
    p.add_argument("--lr", type=float, default=_DEFAULTS.lr, help=f"AdamW learning rate (default {_DEFAULTS.lr:g})")
    p.add_argument("--weight-decay", type=float, default=_DEFAULTS.weight_decay, help=f"AdamW weight decay (default {_DEFAULTS.weight_decay:g})")
    p.add_argument("--max-grad-norm", type=float, default=_DEFAULTS.max_grad_norm,
                   help=f"clip gradients to this global L2 norm (default {_DEFAULTS.max_grad_norm:g})")
    p.add_argument("--bc-weight", type=float, default=_DEFAULTS.bc_weight, metavar="λ",
                   help=f"weight of the behaviour-cloning term (default {_DEFAULTS.bc_weight:g}; 0 switches it off)")
    p.add_argument("--bc", choices=BC_MODES, default=_DEFAULTS.bc,
                   help="L_BC: -log π of chains sampled from the frozen pre-trained policy (default), or the policy's "
                        "pre-training loss on the expert trajectories")
    p.add_argument("--bc-group", type=int, default=_DEFAULTS.bc_group,
                   help=f"reference chains per observation for --bc reference-chains (default {_DEFAULTS.bc_group})")
    p.add_argument("--without", action="append", choices=sorted(GROUPS), default=[], metavar="GROUP",
                   help="switch a reward group off: safety (collision, off-road, clearance), comfort (stability), "
                        "progress (progress, velocity); repeatable")
    p.add_argument("--no-4d", action="store_true",
                   help="switch off the two terms only 3D/4D occupancy can see (clearance, stability): collision, off-road, "
                        "progress and velocity remain")
    p.add_argument("--seed", type=int, default=_DEFAULTS.seed, help="seed of the scenario order and every sampled chain")
    p.add_argument("--checkpoint-every", type=int, default=_DEFAULTS.checkpoint_every,
                   help=f"steps between checkpoints (default {_DEFAULTS.checkpoint_every}; one is always written at the end)")
    p.add_argument("--device", default=_DEFAULTS.device, help="torch device of the policy (default cpu)")
    p.add_argument("--threads", type=int, default=1,
                   help="torch intra-op CPU threads (default 1: the tiny planner gains nothing from more, and on a busy "
                        "2-core machine two threads made a step 4 to 20 times slower; docs/benchmarks/grpo_speed.md)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(run=_run)


def _run(args: argparse.Namespace) -> int:
    # Imported here: they load torch, and `adr1` builds every sub-command's parser without torch.
    import torch

    from adr1.rl.metrics import CURVES_FILE
    from adr1.rl.refine import REFINE_FILE, refine

    if args.threads < 1:
        raise ValueError(f"--threads must be at least 1, got {args.threads}")
    torch.set_num_threads(args.threads)
    config = RefineConfig(group=args.group, batch=args.batch, steps=args.steps, lr=args.lr, weight_decay=args.weight_decay,
                          max_grad_norm=args.max_grad_norm, bc=args.bc, bc_weight=args.bc_weight, bc_group=args.bc_group,
                          without=tuple(args.without), no_4d=args.no_4d, seed=args.seed,
                          checkpoint_every=args.checkpoint_every, device=args.device)
    result = refine(args.policy, args.world_model, args.data, args.out, config, progress=not args.quiet)
    if int(os.environ.get("RANK", "0")) != 0:
        return 0  # under torchrun rank 0 reports
    last = result.last
    if last is not None:
        print(f"step {last['step']}: reward {last['reward_mean']:.3f} ± {last['reward_std']:.3f}, collisions "
              f"{100 * last['collision_share']:.1f} % of candidates, L_RL {last['l_rl']:.4f}, "
              f"L_BC {'n/a' if last['l_bc'] is None else format(last['l_bc'], '.3f')}")
    if result.resumed_from:
        print(f"resumed from step {result.resumed_from}")
    print(f"wrote refined planner checkpoint {result.out} (adr1 evaluate --planner {result.out}), "
          f"{result.out / METRICS_FILE}, {result.out / CURVES_FILE}, resolved settings in {result.out / REFINE_FILE}")
    return 0
