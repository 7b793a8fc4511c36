"""``adr1 synthesize``: the Counterfactual Synthesis command line."""

from __future__ import annotations

import argparse
from pathlib import Path

from adr1.config import add_config_flags, config_from_args, non_negative_int
from adr1.counterfactual.config import PAPER_MIX, SynthesisConfig
from adr1.counterfactual.gallery import render_gallery
from adr1.counterfactual.pools import DEFAULT_SPLITS, PAPER_RFB_CLIPS, PAPER_TRAIN_CLIPS, format_summary, synthesize
from adr1.data.store import SPLITS, DatasetStore
from adr1.io.paths import check_out_outside
from adr1.occupancy.grid import GRID_PRESETS


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``synthesize`` sub-command."""
    p = sub.add_parser(
        "synthesize",
        help="synthesise counterfactual failure clips: the training pool and the Risk Foreseeing Benchmark",
        description="Make counterfactual failure clips (dynamic collisions, static penetrations, off-road excursions) "
        "from the safe clips of a dataset store. Writes OUT/train (the training pool, from the source's "
        "train split) and OUT/rfb (the Risk Foreseeing Benchmark: failure clips and their safe originals, "
        "from the held-out val/test splits). Reruns resume.",
    )
    p.add_argument("--data", required=True, type=Path, help="source dataset store (adr1 generate or the Occ3D importer)")
    p.add_argument("--out", required=True, type=Path, help="output folder; gets train/ and rfb/ dataset stores")
    p.add_argument("--train-clips", type=non_negative_int, default=PAPER_TRAIN_CLIPS, metavar="N", help="training-pool size (the paper's)")
    p.add_argument("--rfb-clips", type=non_negative_int, default=PAPER_RFB_CLIPS, metavar="N", help="RFB failure clips (the paper's)")
    p.add_argument("--seed", type=non_negative_int, default=0, metavar="N", help="synthesis seed")
    p.add_argument(
        "--mix",
        type=float,
        nargs=3,
        default=list(PAPER_MIX),
        metavar=("DYNAMIC", "STATIC", "OFFROAD"),
        help="pool shares of the failure modes",
    )
    p.add_argument("--preset", choices=sorted(GRID_PRESETS), default=None, help="grid preset the source must be on (checked)")
    p.add_argument(
        "--train-splits", nargs="+", choices=SPLITS, default=list(DEFAULT_SPLITS["train"]), help="source splits of the training pool"
    )
    p.add_argument("--rfb-splits", nargs="+", choices=SPLITS, default=list(DEFAULT_SPLITS["rfb"]), help="source splits of the RFB")
    p.add_argument(
        "--gallery",
        type=Path,
        default=None,
        help="also draw <mode>.png galleries and <mode>.gif futures of the training pool (else the RFB) into this folder",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    add_config_flags(p.add_argument_group("synthesis settings (SynthesisConfig)"), SynthesisConfig)
    p.set_defaults(run=_run)


def _run(args: argparse.Namespace) -> int:
    config = config_from_args(SynthesisConfig, args)
    splits = {"train": tuple(args.train_splits), "rfb": tuple(args.rfb_splits)}
    for pool in splits:
        check_out_outside(args.out / pool, data=args.data)
    if args.gallery is not None:
        check_out_outside(args.gallery, "--gallery", data=args.data)
    summaries = synthesize(
        args.data,
        args.out,
        args.train_clips,
        args.rfb_clips,
        args.seed,
        tuple(args.mix),
        config,
        args.preset,
        splits,
        progress=not args.quiet,
    )
    for pool, summary in summaries.items():
        print(format_summary(summary, args.out / pool))
    written = [str(args.out / pool) for pool in summaries]
    if args.gallery is not None and summaries:
        # The training pool's originals are in the source store; the RFB holds its own.
        pool = "train" if "train" in summaries else "rfb"
        store = DatasetStore.open(args.out / pool)
        originals = DatasetStore.open(args.data) if pool == "train" else store
        written += [str(f) for f in render_gallery(store, originals, args.gallery)]
    print("wrote " + ", ".join(written))
    return 0
