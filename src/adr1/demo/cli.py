"""``adr1 demo``: the command line of the end-to-end pipeline."""

from __future__ import annotations

import argparse

from adr1.demo.config import DemoConfig


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``demo`` sub-command."""
    p = sub.add_parser("demo", help="run the whole pipeline on the built-in world and write an HTML report",
                       description="Generate, synthesise counterfactuals, train the tokenizer and both world models, "
                                   "benchmark them (RFB), pre-train and refine the planners with GRPO, evaluate (PDM score) "
                                   "and write DIR/results.json and DIR/index.html. Reruns resume stage by stage.")
    p.add_argument("--out", default="runs/demo", metavar="DIR", help="output folder (default runs/demo)")
    p.add_argument("--seed", type=int, default=0, help="seed of every stage")
    p.add_argument("--minimal", action="store_true", help="every stage at the smallest size (a smoke test, minutes)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(run=_run)


def _run(args: argparse.Namespace) -> int:
    # Imported here: it loads torch, and `adr1` builds every sub-command's parser without torch.
    from adr1.demo.pipeline import run_demo

    config = DemoConfig.minimal() if args.minimal else DemoConfig()
    index = run_demo(args.out, seed=args.seed, config=config, progress=not args.quiet)
    print(f"wrote {args.out}/results.json")
    print(f"open the report: {index}")
    return 0
