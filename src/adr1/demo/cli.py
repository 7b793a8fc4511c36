"""``adr1 demo``: the command line of the end-to-end pipeline."""

from __future__ import annotations

import argparse

from adr1.config import add_config_flags, config_from_args, non_negative_int, read_config
from adr1.demo.config import DEMO_PRESETS, DemoConfig, demo_preset
from adr1.train.device import add_device_flag


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``demo`` sub-command."""
    p = sub.add_parser(
        "demo",
        help="run the whole pipeline on the built-in world and write an HTML report",
        description="Generate, synthesise counterfactuals, train the tokenizer and both world models, "
        "benchmark them (RFB), pre-train and refine the planners with GRPO, evaluate (PDM score) "
        "and write DIR/results.json and DIR/index.html. Reruns resume stage by stage. The "
        "settings are --preset, then the fields of --config FILE over it, then each flag of "
        "the demo settings below.",
    )
    p.add_argument("--out", default="runs/demo", metavar="DIR", help="output folder")
    p.add_argument("--seed", type=non_negative_int, default=0, help="seed of every stage")
    p.add_argument(
        "--preset",
        choices=sorted(DEMO_PRESETS),
        default="main",
        help="the settings to start from: main (the README's main job) or minimal (every stage at the smallest "
        "size, a smoke test of minutes)",
    )
    p.add_argument("--minimal", dest="preset", action="store_const", const="minimal", help="the same as --preset minimal")
    p.add_argument(
        "--config",
        metavar="FILE",
        help="JSON object of DemoConfig fields (results.json's 'config' has that form) over the preset; an unknown key is an error",
    )
    add_device_flag(p, "where every model of every stage trains, imagines and plans (not a setting of the folder)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    add_config_flags(p.add_argument_group("demo settings (DemoConfig; default: the main preset's)"), DemoConfig)
    p.set_defaults(run=_run)


def demo_config(args: argparse.Namespace) -> DemoConfig:
    """The :class:`DemoConfig` that ``args`` of ``adr1 demo`` ask for: preset, then ``--config``, then the flags."""
    config = demo_preset(args.preset)
    if args.config is not None:
        config = read_config(DemoConfig, args.config, base=config)
    return config_from_args(DemoConfig, args, base=config)


def _run(args: argparse.Namespace) -> int:
    config = demo_config(args)
    # Imported here: it loads torch, and `adr1` builds every sub-command's parser without torch.
    from adr1.demo.pipeline import run_demo

    index = run_demo(args.out, seed=args.seed, config=config, progress=not args.quiet, device=args.device)
    print(f"wrote {args.out}/results.json")
    print(f"open the report: {index}")
    return 0
