"""``adr1 train-tokenizer``: the world model's command line."""

from __future__ import annotations

import argparse

from adr1.world_model.presets import TOKENIZER_PRESETS


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``train-tokenizer`` sub-command."""
    p = sub.add_parser("train-tokenizer", help="train the VQ scene tokenizer on a dataset's train frames",
                       description="Train the scene tokenizer (VQ-VAE over one occupancy frame) on every frame of the "
                                   "train split. Reruns with the same --out resume from its checkpoint.")
    p.add_argument("--data", required=True, help="dataset folder (a DatasetStore)")
    p.add_argument("--out", required=True, help="output folder: checkpoint, metrics.jsonl, loss_curve.png")
    p.add_argument("--preset", choices=sorted(TOKENIZER_PRESETS), default="tiny", help="tokenizer preset")
    p.add_argument("--steps", type=int, default=1000, help="total training steps (a resumed run continues to this)")
    p.add_argument("--batch-size", type=int, default=8, help="frames per step")
    p.add_argument("--lr", type=float, default=1e-3, help="AdamW learning rate")
    p.add_argument("--seed", type=int, default=0, help="seed of the initial weights and the frame order")
    p.add_argument("--checkpoint-every", type=int, default=100, help="steps between checkpoints")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(run=_run)


def _run(args: argparse.Namespace) -> int:
    from adr1.world_model.train_tokenizer import train_tokenizer

    summary = train_tokenizer(args.data, args.out, args.preset, args.steps, args.batch_size, args.lr, args.seed,
                              progress=not args.quiet, checkpoint_every=args.checkpoint_every)
    last = summary["last"]
    if last is not None:
        print(f"step {last['step']}: loss {last['total']:.4f}, accuracy {last['accuracy']:.4f}, "
              f"codebook used {last['codebook_usage']:.3f}, perplexity {last['perplexity']:.1f}")
    print(f"wrote {summary['out']}")
    return 0
