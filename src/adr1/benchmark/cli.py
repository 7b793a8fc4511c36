"""``adr1 rfb``: run the Risk Foreseeing Benchmark for one world model on a dataset store.

``adr1 rfb --world-model NAME_OR_CHECKPOINT --data RFB_DIR --out DIR [--frame ego|anchor] [--split S] [--risk-threshold X]``
``[--probe] [--quiet]``

NAME_OR_CHECKPOINT is a registered world model (copy-last, warp-last, constant-velocity, oracle)
or a checkpoint a registered loader reads. --frame is the frame the future is scored in: ego
(default; each future frame in the ego frame at its commanded pose) or anchor (the clip's
storage frame). Writes DIR/rfb.json (the numbers in percent, with 95 % log-bootstrap intervals
and per-clip counts), DIR/config.json (the resolved configuration) and
DIR/rfb_per_failure_type.png, and prints the table. --probe also runs the command probe on the
pool's failure/original pairs (path clearing, world change between the unsafe and the logged
command, the imagined ego against the commanded stamp; one more imagination of two futures per
failure clip), writes DIR/probe.json and prints its tables.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import adr1
from adr1.benchmark.config import RFBConfig
from adr1.benchmark.optimism import failure_entries
from adr1.benchmark.report import format_probe, format_table, write_outputs, write_probe
from adr1.benchmark.runner import run_probe, run_rfb
from adr1.config import RawHelpFormatter, add_config_flags, config_from_args
from adr1.data.store import SPLITS, open_store
from adr1.io.paths import check_out_outside
from adr1.train.device import add_device_flag, to_device
from adr1.world_model import load_world_model


def register(subparsers: Any) -> None:
    """Add the ``rfb`` sub-command."""
    p = subparsers.add_parser(
        "rfb",
        help="score a world model on the Risk Foreseeing Benchmark (G-IoU, f-IoU, DAF, forecasting, risk)",
        description=__doc__.split("\n\n", 1)[1] if __doc__ else None,
        formatter_class=RawHelpFormatter,
    )
    p.add_argument(
        "--world-model",
        required=True,
        metavar="NAME_OR_CHECKPOINT",
        help="world model name (copy-last, warp-last, constant-velocity, oracle) or checkpoint path",
    )
    p.add_argument("--data", type=Path, required=True, help="dataset store folder (an RFB pool, or any store: then every clip is safe)")
    p.add_argument("--out", type=Path, required=True, help="output folder for rfb.json, config.json and the chart")
    p.add_argument("--split", choices=SPLITS, default=None, help="only this split (default: every clip)")
    add_config_flags(p.add_argument_group("benchmark settings (RFBConfig)"), RFBConfig)
    add_device_flag(p, "where a learned world model imagines")
    p.add_argument(
        "--probe",
        action="store_true",
        help="also run the command probe on the failure/original pairs (path clearing, world change, imagined ego): DIR/probe.json",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(run=run_cli)


def run_cli(args: argparse.Namespace) -> int:
    """Run RFB, write the outputs, print the table and where they went."""
    config = config_from_args(RFBConfig, args)
    check_out_outside(args.out, world_model=args.world_model, data=args.data)
    store = open_store(args.data)
    if args.probe and not failure_entries(store, args.split):
        where = f" in split {args.split!r}" if args.split else ""
        raise ValueError(
            f"--probe: {args.data} holds no failure clip{where} whose safe original (source_id) it holds too;"
            " the probe needs an RFB pool from adr1 synthesize"
        )
    model = to_device(load_world_model(args.world_model, data=store, frame=config.frame), args.device)
    result = run_rfb(model, store, split=args.split, config=config, progress=not args.quiet)
    resolved = {
        "command": "rfb",
        "adr1_version": adr1.__version__,
        "model": args.world_model,
        "model_name": model.name,
        "model_frame": model.frame,
        "data": str(Path(args.data).resolve()),
        "split": args.split,
        "probe": args.probe,
        "rfb": config.to_dict(),
    }
    paths = write_outputs(result, resolved, args.out)
    print(format_table(result))
    print(f"wrote {paths['result']}, {paths['config']} and {paths['chart']}")
    if args.probe:
        probe = run_probe(model, store, args.split, config, progress=not args.quiet)
        print(format_probe(probe))
        print(f"wrote {write_probe(probe, args.out)}")
    return 0
