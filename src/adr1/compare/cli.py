"""``adr1 compare A B``: the paired difference of two ``pdm.json`` or two ``rfb.json`` files."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from adr1.compare.files import compare_files, format_comparison
from adr1.io.atomic import atomic_write_bytes
from adr1.io.paths import check_out_outside


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``compare`` sub-command."""
    c = sub.add_parser(
        "compare",
        help="paired difference of two pdm.json or two rfb.json files, with its interval",
        description="Compare result A with result B on the scenarios (pdm.json) or clips (rfb.json) both "
        "scored: the mean paired difference A - B of every score with a 95 % bootstrap "
        "interval resampled by log. An interval that holds 0 is reported as noise.",
    )
    c.add_argument("a", metavar="A", help="a pdm.json or rfb.json")
    c.add_argument("b", metavar="B", help="a result file of the same kind, on (partly) the same items")
    c.add_argument("--out", metavar="FILE.json", help="also write the comparison as JSON")
    c.set_defaults(run=_run)


def _run(args: argparse.Namespace) -> int:
    if args.out:
        check_out_outside(args.out, A=args.a, B=args.b)
    comparison = compare_files(args.a, args.b)
    print(format_comparison(comparison))
    if args.out:
        atomic_write_bytes(Path(args.out), (json.dumps(comparison, indent=2, allow_nan=False) + "\n").encode("utf-8"))
        print(f"wrote {args.out}")
    return 0
