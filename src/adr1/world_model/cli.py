"""``adr1 train-tokenizer`` and ``adr1 train-world-model``: the world model's command line."""

from __future__ import annotations

import argparse

from adr1.world_model.presets import FORECASTER_PRESETS, TOKENIZER_PRESETS, forecaster_preset


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``train-tokenizer`` and ``train-world-model`` sub-commands."""
    p = sub.add_parser(
        "train-tokenizer",
        help="train the VQ scene tokenizer on a dataset's train frames",
        description="Train the scene tokenizer (VQ-VAE over one occupancy frame) on every frame of the "
        "train split. Reruns with the same --out resume from its checkpoint.",
    )
    p.add_argument("--data", required=True, help="dataset folder (a DatasetStore)")
    p.add_argument("--out", required=True, help="output folder: checkpoint, metrics.jsonl, loss_curve.png")
    p.add_argument("--preset", choices=sorted(TOKENIZER_PRESETS), default="tiny", help="tokenizer preset")
    p.add_argument("--steps", type=int, default=1000, help="total training steps (a resumed run continues to this)")
    p.add_argument("--batch-size", type=int, default=8, help="frames per step")
    p.add_argument("--lr", type=float, default=1e-3, help="AdamW learning rate")
    p.add_argument("--seed", type=int, default=0, help="seed of the initial weights and the frame order")
    p.add_argument("--checkpoint-every", type=int, default=100, help="steps between checkpoints")
    p.add_argument(
        "--validation-frames", type=int, default=16, help="val-split frames whose reconstruction is measured at every checkpoint (0: none)"
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(run=_run)

    w = sub.add_parser(
        "train-world-model",
        help="train the Impartial World Model's forecaster (or the optimistic baseline)",
        description="Train the trajectory-conditioned forecaster on the real clips of a dataset's train split "
        "mixed with a counterfactual pool, over a frozen tokenizer. --no-counterfactual --no-tag "
        "--no-fidelity gives the optimistic baseline. Runs under torchrun for several processes; "
        "reruns with the same --out resume from its checkpoint.",
    )
    w.add_argument("--data", required=True, help="dataset folder of real clips (its train split is used)")
    w.add_argument("--counterfactual", help="counterfactual training pool (adr1 synthesize's OUT/train)")
    w.add_argument("--tokenizer", required=True, help="adr1 train-tokenizer output folder")
    w.add_argument("--out", required=True, help="output folder: checkpoint, metrics.jsonl, loss_curve.png")
    w.add_argument("--preset", choices=sorted(FORECASTER_PRESETS), default="tiny", help="forecaster preset")
    w.add_argument("--steps", type=int, default=400, help="total training steps")
    w.add_argument("--batch-size", type=int, default=8, help="clips per step over all processes")
    w.add_argument("--lr", type=float, default=1e-3, help="peak AdamW learning rate")
    w.add_argument("--real-ratio", type=float, default=0.8, help="share of draws that are real clips (paper: 0.8)")
    w.add_argument("--no-counterfactual", action="store_true", help="train on real clips only")
    w.add_argument("--no-tag", action="store_true", help="switch Trajectory-Aware Gating off")
    w.add_argument("--no-fidelity", action="store_true", help="switch the ego-trajectory fidelity loss off")
    w.add_argument("--seed", type=int, default=0, help="seed of the initial weights and every draw")
    w.add_argument("--checkpoint-every", type=int, default=50, help="steps between checkpoints")
    w.add_argument("--quiet", action="store_true", help="no progress bar")
    w.set_defaults(run=_run_world_model)


def _run_world_model(args: argparse.Namespace) -> int:
    # Imported here: it loads torch, and `adr1` builds every sub-command's parser without torch.
    from adr1.world_model.train_world_model import TrainingSettings, train_world_model

    overrides = {**({"tag": False} if args.no_tag else {}), **({"fidelity_weight": 0.0} if args.no_fidelity else {})}
    config = forecaster_preset(args.preset, **overrides)
    settings = TrainingSettings(
        steps=args.steps,
        batch_size=args.batch_size,
        lr=args.lr,
        real_ratio=args.real_ratio,
        counterfactual=not args.no_counterfactual,
        seed=args.seed,
    )
    summary = train_world_model(
        args.data,
        args.tokenizer,
        args.out,
        args.counterfactual,
        config,
        settings,
        checkpoint_every=args.checkpoint_every,
        progress=not args.quiet,
    )
    last = summary["last"]
    if last is not None:
        print(
            f"step {last['step']}: loss {last['total']:.4f} (tokens {last['tokens']:.4f}, fidelity {last['fidelity']:.3f} m^2), "
            f"future-token accuracy {last['accuracy']:.3f}"
        )
    print(f"wrote {summary['out']} (use it as: adr1 rfb --world-model {summary['out']} ...)")
    return 0


def _run(args: argparse.Namespace) -> int:
    # Imported here: it loads torch, and `adr1` builds every sub-command's parser without torch.
    from adr1.world_model.train_tokenizer import train_tokenizer

    summary = train_tokenizer(
        args.data,
        args.out,
        args.preset,
        args.steps,
        args.batch_size,
        args.lr,
        args.seed,
        progress=not args.quiet,
        checkpoint_every=args.checkpoint_every,
        validation_frames=args.validation_frames,
    )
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
