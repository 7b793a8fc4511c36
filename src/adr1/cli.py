"""The ``adr1`` command: one sub-command per pipeline stage.

Each stage package owns its sub-commands in its own ``cli.py`` with a
``register(subparsers)`` function; this module only gathers them. Every parser is an
:class:`adr1.config.ArgumentParser` (no abbreviated flags, defaults in ``--help``, one-line usage
errors with "did you mean"). Every failure is one line on stderr, ``adr1 COMMAND: error: ...``:

- a failure the user can fix (an :class:`~adr1.errors.Adr1Error`, a ``ValueError`` or an
  ``OSError``, the latter without Python's ``[Errno N]`` framing): exit status 2, as argparse's;
- a sub-command outside :data:`DISTRIBUTED` started by ``torchrun`` with several processes: refused, exit status 2;
- Ctrl-C: ``interrupted``, and for the commands in :data:`RESUMABLE` that rerunning the same
  command resumes; exit status 130;
- running out of memory: ``out of memory``, exit status 1;
- anything else (a bug): the exception's type, message and the line that raised it, exit status 1.

A warning while a command runs is one line too, ``adr1 COMMAND: warning: ...``.

``ADR1_TRACEBACK=1`` in the environment re-raises instead, for the full traceback.
"""

from __future__ import annotations

import argparse
import functools
import importlib
import os
import sys
import traceback
import warnings

from adr1.config import ArgumentParser
from adr1.errors import Adr1Error, os_error_text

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

RESUMABLE = frozenset(
    {"generate", "synthesize", "import-occ3d", "train-tokenizer", "train-world-model", "pretrain-policy", "refine", "demo"}
)
"""The sub-commands whose rerun with the same arguments resumes where an interrupted run stopped."""

DISTRIBUTED = frozenset({"train-tokenizer", "train-world-model", "refine"})
"""The sub-commands that train with several processes under ``torchrun``; the others refuse to run there."""

TRACEBACK_VARIABLE = "ADR1_TRACEBACK"
"""Set to 1 in the environment, ``adr1`` re-raises every error for its traceback."""


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with every stage's sub-commands."""
    parser = ArgumentParser(prog="adr1", description="AD-R1: world-model-critic RL for end-to-end driving.")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__import__('adr1').__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=ArgumentParser)
    for module in STAGE_CLIS:
        importlib.import_module(module).register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the console script; returns the process exit code (see the module docstring)."""
    command = "adr1"
    try:
        args = build_parser().parse_args(argv)
        command = f"adr1 {args.command}"
        world_size = os.environ.get("WORLD_SIZE", "1")
        if world_size != "1" and args.command not in DISTRIBUTED:
            raise Adr1Error(
                f"runs in one process, but this is one of {world_size} torchrun processes (WORLD_SIZE); run it without "
                f"torchrun (only {', '.join(sorted(DISTRIBUTED))} run under it)"
            )
        with warnings.catch_warnings():
            warnings.showwarning = functools.partial(_show_warning, command)
            return int(args.run(args) or 0)
    except KeyboardInterrupt:
        if os.environ.get(TRACEBACK_VARIABLE) == "1":
            raise
        resume = "; rerun the same command to resume" if command.removeprefix("adr1 ") in RESUMABLE else ""
        print(f"{command}: interrupted{resume}", file=sys.stderr)
        return 130
    except Exception as err:
        if os.environ.get(TRACEBACK_VARIABLE) == "1":
            raise
        print(f"{command}: error: {error_line(err)}", file=sys.stderr)
        return 2 if isinstance(err, (Adr1Error, ValueError, OSError)) else 1


def _show_warning(command: str, message: Warning | str, *args: object, **kwargs: object) -> None:
    """A warning while a command runs: one line ``adr1 COMMAND: warning: MESSAGE`` on stderr (no source line)."""
    print(f"{command}: warning: {' '.join(str(message).split())}", file=sys.stderr)


def error_line(err: BaseException) -> str:
    """The one line ``adr1`` prints for ``err``: its message, or for an unexpected error its type, message and origin."""
    text = os_error_text(err) if isinstance(err, OSError) else str(err)
    message = " ".join(text.split())
    if isinstance(err, (Adr1Error, ValueError, OSError)) and message:
        return message
    if isinstance(err, MemoryError):
        return "out of memory" + (f" ({message})" if message else "")
    torch = sys.modules.get("torch")
    if torch is not None and isinstance(err, torch.OutOfMemoryError):
        return "out of GPU memory (" + message.split(". ")[0] + "); try a smaller batch or another --device"
    where = traceback.extract_tb(err.__traceback__)[-1] if err.__traceback__ is not None else None
    origin = f" at {os.path.basename(where.filename)}:{where.lineno}" if where is not None else ""
    return (
        f"unexpected {type(err).__name__}{': ' + message if message else ''}{origin} "
        f"(a bug in adr1; {TRACEBACK_VARIABLE}=1 shows the traceback)"
    )


if __name__ == "__main__":
    sys.exit(main())
