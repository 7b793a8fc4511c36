"""``adr1 refine``: GRPO refinement of a pre-trained diffusion planner with a world model as critic."""

from __future__ import annotations

import argparse

from adr1.config import add_config_flags, config_from_args, positive_int
from adr1.io.paths import check_out_outside
from adr1.rl.config import RefineConfig
from adr1.train.device import is_main_process
from adr1.train.metrics import METRICS_FILE


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``refine`` sub-command."""
    p = sub.add_parser(
        "refine",
        help="refine a diffusion planner with GRPO, a world model imagining each candidate's future",
        description="Per step: sample G stochastic denoising chains per train scenario from the policy, "
        "imagine the first F poses of each with the world model, reward them with the 4D reward, "
        "standardise per group and take an AdamW step on L_RL + λ L_BC. DIR becomes a planner "
        "checkpoint (adr1 evaluate --planner DIR); a rerun with the same DIR resumes. Under "
        "torchrun each rank takes its share of the batch. See docs/refine.md.",
    )
    p.add_argument(
        "--policy",
        required=True,
        metavar="CHECKPOINT",
        help="pre-trained diffusion planner checkpoint (adr1 pretrain-policy --planner diffusion-drive|dit-ddim)",
    )
    p.add_argument(
        "--world-model",
        required=True,
        metavar="W",
        help="critic: oracle (the true future), constant-velocity, copy-last, or a world-model checkpoint path "
        "(the IWM, the optimistic baseline)",
    )
    p.add_argument("--data", required=True, metavar="DATASET", help="dataset of Scenarios; its train split is refined on")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (created, or resumed)")
    add_config_flags(p.add_argument_group("GRPO settings (RefineConfig)"), RefineConfig)
    p.add_argument(
        "--threads",
        type=positive_int,
        default=1,
        metavar="N",
        help="torch intra-op CPU threads (1: the tiny planner gains nothing from more, and on a busy "
        "2-core machine two threads made a step 4 to 20 times slower; docs/benchmarks/grpo_speed.md)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(run=_run)


def _run(args: argparse.Namespace) -> int:
    check_out_outside(args.out, policy=args.policy, world_model=args.world_model, data=args.data)
    # Imported here: they load torch, and `adr1` builds every sub-command's parser without torch.
    import torch

    from adr1.rl.metrics import CURVES_FILE
    from adr1.rl.refine import REFINE_FILE, refine

    torch.set_num_threads(args.threads)
    config = config_from_args(RefineConfig, args)
    result = refine(args.policy, args.world_model, args.data, args.out, config, progress=not args.quiet)
    if not is_main_process():
        return 0  # under torchrun rank 0 reports
    last = result.last
    if last is not None:
        print(
            f"step {last['step']}: reward {last['reward_mean']:.3f} ± {last['reward_std']:.3f}, collisions "
            f"{100 * last['collision_share']:.1f} % of candidates, L_RL {last['l_rl']:.4f}, "
            f"L_BC {'n/a' if last['l_bc'] is None else format(last['l_bc'], '.3f')}"
        )
    if result.resumed_from:
        print(f"resumed from step {result.resumed_from}")
    print(
        f"wrote refined planner checkpoint {result.out} (adr1 evaluate --planner {result.out}), "
        f"{result.out / METRICS_FILE}, {result.out / CURVES_FILE}, resolved settings in {result.out / REFINE_FILE}"
    )
    return 0
