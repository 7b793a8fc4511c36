"""``adr1 evaluate``, ``adr1 curate`` and ``adr1 pretrain-policy``: the planning stage's command line."""

from __future__ import annotations

import argparse
import inspect
from pathlib import Path

from adr1.config import add_config_flags, config_from_args, positive_int
from adr1.data.store import DatasetStore
from adr1.io.paths import check_out_outside
from adr1.planning.curate import DEFAULT_SPLITS, curate, format_curation
from adr1.planning.curation import CURATION_FILE, EVALUATION_SPLITS
from adr1.planning.evaluate import EXPERT, RESULT_FILE, evaluate, format_table
from adr1.planning.registry import BUILTIN_PLANNERS, PRETRAINING, TRAINERS, pretraining, trainer
from adr1.planning.submission import TrajectoryFile
from adr1.train.device import add_device_flag
from adr1.train.settings import TrainSettings


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``evaluate``, ``curate`` and ``pretrain-policy`` sub-commands."""
    e = sub.add_parser(
        "evaluate",
        help="PDM-score a planner on the held-out scenarios of a dataset",
        description="Plan every scenario of a split from what a perfect-perception stack knows now (or "
        "take its trajectory from --trajectories FILE), score the plans against the true "
        f"non-reactive future (NAVSIM v1 PDM score) and write DIR/{RESULT_FILE}.",
    )
    which = e.add_mutually_exclusive_group(required=True)
    which.add_argument(
        "--planner",
        metavar="NAME_OR_CHECKPOINT",
        help=f"one of {', '.join(sorted(BUILTIN_PLANNERS))}, a checkpoint folder (ego-mlp, ...), or "
        f"'{EXPERT}' for the logged expert trajectory (a reference row)",
    )
    which.add_argument(
        "--trajectories",
        metavar="FILE",
        help="score the trajectories of FILE instead of a planner: .json {scenario id: [[x, y, yaw] x 8]} "
        "or .npz with 'ids' str[N] and 'trajectories' float[N, 8, 3] (anchor frame, t + 0.5 .. 4 s); "
        "every scenario of the split needs one",
    )
    e.add_argument("--data", required=True, metavar="DATASET", help="dataset folder of Scenarios")
    e.add_argument("--out", required=True, metavar="DIR", help=f"output folder for {RESULT_FILE}")
    e.add_argument(
        "--split",
        default="test",
        choices=EVALUATION_SPLITS,
        help=f"split to score (default: test, curated by NAVSIM's rule in DATASET/{CURATION_FILE}; "
        "test-uncurated: every test window; falls back to val when test is empty, and to the "
        "uncurated split, announced, when the dataset has no curation or it keeps nothing)",
    )
    e.add_argument("--batch-size", type=positive_int, default=16, metavar="N", help="inputs per plan_batch call")
    add_device_flag(e, "where a learned diffusion planner plans")
    e.add_argument("--quiet", action="store_true", help="no progress bar")
    e.set_defaults(run=_run_evaluate)

    c = sub.add_parser(
        "curate",
        help="curate a dataset's splits by NAVSIM's rule",
        description="PDM-score constant velocity and the logged expert on every window of the "
        "splits and keep a window when constant velocity scores < 0.8 and the expert >= 0.8 "
        f"(NAVSIM's navtest rule); writes DATASET/{CURATION_FILE} with the kept ids and why "
        "the rest were dropped. adr1 evaluate then scores the curated split by default, and "
        "adr1 refine --train-scenarios curated refines on the curated train split.",
    )
    c.add_argument("--data", required=True, metavar="DATASET", help="dataset folder of Scenarios")
    c.add_argument("--splits", nargs="+", default=list(DEFAULT_SPLITS), choices=("train", "val", "test"), help="splits to curate")
    c.add_argument("--batch-size", type=positive_int, default=16, metavar="N", help="inputs per plan_batch call")
    c.add_argument("--quiet", action="store_true", help="no progress bar")
    c.set_defaults(run=_run_curate)

    p = sub.add_parser(
        "pretrain-policy",
        help="train a planner by imitation of the expert",
        description="Train a planner on the expert trajectories of a dataset's train split; reruns "
        "with the same arguments resume from the checkpoint in DIR. The training settings' defaults "
        "depend on the planner (and for the diffusion planners on --preset: KIND/paper).",
    )
    p.add_argument("--planner", required=True, choices=sorted(TRAINERS), help="planner kind to train")
    p.add_argument("--data", required=True, metavar="DATASET", help="dataset folder of Scenarios")
    p.add_argument("--out", required=True, metavar="DIR", help="checkpoint folder (created, or resumed)")
    p.add_argument(
        "--preset",
        default=None,
        choices=("tiny", "paper"),
        help="model preset of the diffusion planners (default tiny; paper is for a GPU)",
    )
    add_device_flag(p, "where the planner trains")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    defaults = {kind if preset == "tiny" else f"{kind}/{preset}": s for kind, by in PRETRAINING.items() for preset, s in by.items()}
    add_config_flags(p.add_argument_group("training settings"), TrainSettings, defaults)
    p.set_defaults(run=_run_pretrain)


def _run_evaluate(args: argparse.Namespace) -> int:
    check_out_outside(args.out, planner=args.planner, trajectories=args.trajectories, data=args.data)
    planner = TrajectoryFile(args.trajectories) if args.trajectories is not None else args.planner
    result = evaluate(
        planner, DatasetStore.open(args.data), args.out, args.split, args.batch_size, progress=not args.quiet, device=args.device
    )
    kind = "curated" if result["curated"] else "uncurated"
    print(f"{result['scenarios']} scenarios of the {kind} split {result['split']} of {result['dataset']}")
    print(format_table([result]))
    print(f"wrote {Path(args.out) / RESULT_FILE}")
    return 0


def _run_curate(args: argparse.Namespace) -> int:
    store = DatasetStore.open(args.data)
    document = curate(store, args.splits, batch_size=args.batch_size, progress=not args.quiet)
    print(format_curation(document))
    print(f"curation: {store.root / CURATION_FILE}")
    return 0


def _run_pretrain(args: argparse.Namespace) -> int:
    train = trainer(args.planner)
    options = {k: v for k, v in (("preset", args.preset), ("device", args.device)) if v is not None}
    unknown = sorted(set(options) - set(inspect.signature(train).parameters))
    if unknown:
        raise ValueError(f"planner {args.planner} takes no {', '.join('--' + k for k in unknown)}")
    settings = config_from_args(TrainSettings, args, base=pretraining(args.planner, args.preset or "tiny"))
    check_out_outside(args.out, data=args.data)
    summary = train(DatasetStore.open(args.data), args.out, settings=settings, progress=not args.quiet, **options)
    val = "n/a" if summary["val_l1"] is None else f"{summary['val_l1']:.3f}"
    print(
        f"{args.planner}: {summary['steps']} steps (resumed from {summary['resumed_from']}), "
        f"final train loss {summary['final_loss']:.3f}, val L1 {val}"
    )
    print(f"wrote checkpoint {args.out} (config.json holds the resolved settings)")
    return 0
