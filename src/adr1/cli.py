"""The ``adr1`` command: one sub-command per pipeline stage.

Each stage package owns its sub-commands in its own ``cli.py`` with a
``register(subparsers)`` function; this module only gathers them. Every parser is an
:class:`adr1.config.ArgumentParser` (no abbreviated flags, defaults in ``--help``), and a
failure the user can fix (an :class:`~adr1.errors.Adr1Error`, a ``ValueError`` or an
``OSError``) is printed as one line ``adr1 COMMAND: error: ...`` with exit status 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from adr1.config import ArgumentParser
from adr1.errors import Adr1Error

STAGE_CLIS = (
    "adr1.world.cli",
    "adr1.viz.cli",
    "adr1.benchmark.cli",
    "adr1.planning.cli",
    "adr1.counterfactual.cli",
    "adr1.occ3d.cli",
    "adr1.world_model.cli",
    "adr1.rl.cli",
    "adr1.demo.cli",
    "adr1.compare.cli",
)


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with every stage's sub-commands."""
    parser = ArgumentParser(prog="adr1", description="AD-R1: world-model-critic RL for end-to-end driving.")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__import__('adr1').__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=ArgumentParser)
    for module in STAGE_CLIS:
        importlib.import_module(module).register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the console script; returns the process exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.run(args) or 0)
    except (Adr1Error, ValueError, OSError) as err:
        message = " ".join(str(err).split()) or type(err).__name__
        print(f"adr1 {args.command}: error: {message}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
