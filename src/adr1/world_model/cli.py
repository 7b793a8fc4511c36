"""``adr1 train-tokenizer`` and ``adr1 train-world-model``: the world model's command line."""

from __future__ import annotations

import argparse

from adr1.config import add_config_flags, config_from_args, non_negative_int
from adr1.io.paths import check_out_outside
from adr1.train.device import add_device_flag, is_main_process
from adr1.train.settings import TrainSettings
from adr1.world_model.presets import (
    FORECASTER_PRESETS,
    FRAMES,
    PRIORS,
    TOKENIZER_PRESETS,
    TOKENIZER_TRAINING,
    WORLD_MODEL_TRAINING,
    MixingSettings,
    forecaster_preset,
)


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``train-tokenizer`` and ``train-world-model`` sub-commands."""
    p = sub.add_parser(
        "train-tokenizer",
        help="train the VQ scene tokenizer on a dataset's train frames",
        description="Train the scene tokenizer (VQ-VAE over one occupancy frame) on every frame of the "
        "train split (and of a counterfactual pool with --counterfactual), ego-centred unless --frame anchor. "
        "Runs under torchrun for several processes (docs/training.md); reruns with the same --out "
        "resume from its checkpoint.",
    )
    p.add_argument("--data", required=True, help="dataset folder (a DatasetStore)")
    p.add_argument("--out", required=True, help="output folder: checkpoint, metrics.jsonl, loss_curve.png")
    p.add_argument("--preset", choices=sorted(TOKENIZER_PRESETS), default="tiny", help="tokenizer preset")
    p.add_argument(
        "--counterfactual",
        metavar="DIR",
        help="also train on every frame of this counterfactual pool (adr1 synthesize's OUT/train): "
        "egos that overlap obstacles or leave the road",
    )
    p.add_argument(
        "--frame",
        choices=FRAMES,
        default="ego",
        help="frame the frames are seen in: ego (each ego-centred at its own pose, default) or anchor (as stored)",
    )
    add_config_flags(p.add_argument_group("training settings"), TrainSettings, TOKENIZER_TRAINING)
    p.add_argument(
        "--validation-frames",
        type=non_negative_int,
        default=16,
        metavar="N",
        help="val-split frames whose reconstruction is measured at every checkpoint (0: none)",
    )
    add_device_flag(p, "where the tokenizer trains")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(run=_run)

    w = sub.add_parser(
        "train-world-model",
        help="train the Impartial World Model's forecaster (or the optimistic baseline)",
        description="Train the trajectory-conditioned forecaster on the real clips of a dataset's train split "
        "mixed with a counterfactual pool, over a frozen tokenizer, ego-centred unless --frame anchor. "
        "--no-counterfactual --no-tag --no-fidelity gives the optimistic baseline. Runs under torchrun for several processes; "
        "reruns with the same --out resume from its checkpoint.",
    )
    w.add_argument("--data", required=True, help="dataset folder of real clips (its train split is used)")
    w.add_argument("--counterfactual", help="counterfactual training pool (adr1 synthesize's OUT/train)")
    w.add_argument("--tokenizer", required=True, help="adr1 train-tokenizer output folder")
    w.add_argument("--out", required=True, help="output folder: checkpoint, metrics.jsonl, loss_curve.png")
    w.add_argument("--preset", choices=sorted(FORECASTER_PRESETS), default="tiny", help="forecaster preset")
    w.add_argument("--no-tag", action="store_true", help="switch Trajectory-Aware Gating off")
    w.add_argument("--no-fidelity", action="store_true", help="switch the ego-trajectory fidelity loss off")
    w.add_argument(
        "--frame",
        choices=FRAMES,
        default="ego",
        help="frame the model reads and imagines in: ego (per-frame ego-centred, default) or anchor (the clip's storage frame)",
    )
    w.add_argument(
        "--prior",
        choices=PRIORS,
        default="voxels",
        help="the motion-compensated last frame as a prior: voxels (keep its voxels where the model keeps its code, default), "
        "tokens (its codes only) or none",
    )
    add_config_flags(w.add_argument_group("training settings"), TrainSettings, WORLD_MODEL_TRAINING)
    add_config_flags(w.add_argument_group("clip mix"), MixingSettings)
    add_device_flag(w, "where the world model trains")
    w.add_argument("--quiet", action="store_true", help="no progress bar")
    w.set_defaults(run=_run_world_model)


def _run_world_model(args: argparse.Namespace) -> int:
    check_out_outside(args.out, data=args.data, counterfactual=args.counterfactual, tokenizer=args.tokenizer)
    # Imported here: it loads torch, and `adr1` builds every sub-command's parser without torch.
    from adr1.world_model.train_world_model import train_world_model

    overrides = {
        "frame": args.frame,
        "prior": args.prior,
        **({"tag": False} if args.no_tag else {}),
        **({"fidelity_weight": 0.0} if args.no_fidelity else {}),
    }
    config = forecaster_preset(args.preset, **overrides)
    summary = train_world_model(
        args.data,
        args.tokenizer,
        args.out,
        args.counterfactual,
        config,
        config_from_args(TrainSettings, args, base=WORLD_MODEL_TRAINING),
        config_from_args(MixingSettings, args),
        progress=not args.quiet,
        device=args.device,
    )
    if not is_main_process():
        return 0  # under torchrun rank 0 reports
    last = summary["last"]
    if last is not None:
        print(
            f"step {last['step']}: loss {last['total']:.4f} (tokens {last['tokens']:.4f}, fidelity {last['fidelity']:.3f} m^2), "
            f"future-token accuracy {last['accuracy']:.3f}"
        )
    print(f"wrote {summary['out']} (use it as: adr1 rfb --world-model {summary['out']} ...)")
    return 0


def _run(args: argparse.Namespace) -> int:
    check_out_outside(args.out, data=args.data, counterfactual=args.counterfactual)
    # Imported here: it loads torch, and `adr1` builds every sub-command's parser without torch.
    from adr1.world_model.train_tokenizer import train_tokenizer

    summary = train_tokenizer(
        args.data,
        args.out,
        args.preset,
        config_from_args(TrainSettings, args, base=TOKENIZER_TRAINING),
        progress=not args.quiet,
        validation_frames=args.validation_frames,
        device=args.device,
        frame=args.frame,
        counterfactual=args.counterfactual,
    )
    if not is_main_process():
        return 0  # under torchrun rank 0 reports
    last = summary["last"]
    if last is not None:
        print(
            f"step {last['step']}: loss {last['total']:.4f}, accuracy {last['accuracy']:.4f}, "
            f"codebook used {last['codebook_usage']:.3f}, perplexity {last['perplexity']:.1f}"
        )
    quality = summary["quality"]
    if quality is not None:
        print(
            f"validation reconstruction: mIoU {quality['miou']:.1f}, obstacle IoU {quality['obstacle_iou']:.1f}, "
            f"dynamic IoU {quality['dynamic_iou'] or 0:.1f}, ego IoU {quality['ego_iou'] or 0:.1f} %"
        )
    print(f"wrote {summary['out']}")
    return 0
