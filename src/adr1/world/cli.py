"""``adr1 generate``: the procedural world's command line."""

from __future__ import annotations

import argparse

from adr1.config import add_config_flags, config_from_args, non_negative_int, positive_int
from adr1.occupancy.grid import GRID_PRESETS
from adr1.world.generate import TEST_STRIDE, format_summary, generate
from adr1.world.simulate import WorldConfig


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``generate`` sub-command."""
    p = sub.add_parser(
        "generate",
        help="simulate procedural driving logs into a dataset of Scenarios",
        description="Simulate procedural driving logs (10 Hz, keyframes at 2 Hz) and store every "
        "window (H=4, F=6) as a Scenario. Reruns resume.",
    )
    p.add_argument("--preset", choices=sorted(GRID_PRESETS), default="tiny", help="voxel grid preset")
    p.add_argument("--logs", type=positive_int, required=True, metavar="N", help="number of logs to simulate")
    p.add_argument("--seed", type=non_negative_int, default=0, metavar="N", help="run seed; each log's seed derives from it")
    p.add_argument("--out", required=True, help="dataset folder (created, or resumed if it exists)")
    p.add_argument("--workers", type=positive_int, default=None, metavar="N", help="worker processes (default: all cores)")
    p.add_argument("--stride", type=positive_int, default=2, metavar="N", help="keyframes between window anchors of train and val logs")
    p.add_argument("--test-logs", type=non_negative_int, default=0, metavar="N", help="held-out test logs beyond the 1 in 10 of --logs")
    p.add_argument(
        "--test-stride",
        type=positive_int,
        default=TEST_STRIDE,
        metavar="N",
        help=f"keyframes between window anchors of test logs ({TEST_STRIDE}: windows share no keyframe)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    add_config_flags(p.add_argument_group("world settings (WorldConfig)"), WorldConfig)
    p.set_defaults(run=_run)


def _run(args: argparse.Namespace) -> int:
    config = config_from_args(WorldConfig, args)
    summary = generate(
        args.out,
        args.preset,
        args.logs,
        args.seed,
        args.workers,
        args.stride,
        config,
        progress=not args.quiet,
        test_logs=args.test_logs,
        test_stride=args.test_stride,
    )
    print(format_summary(summary, args.out))
    print(f"wrote {args.out}")
    return 0
