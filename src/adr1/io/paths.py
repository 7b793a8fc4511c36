"""Where a command may write: never into one of its own inputs.

A command that reads folders or files (``--data``, ``--tokenizer``, ``--policy``, ...) and writes
``--out`` calls :func:`check_out_outside` before it writes anything, so that ``--out`` equal to an
input, or inside one, is refused instead of overwriting (or mixing files into) what it reads.
Paths are compared after resolving symbolic links, so a link to an input is an input too.
"""

from __future__ import annotations

import os
from pathlib import Path

from adr1.errors import Adr1Error

PathLike = str | os.PathLike[str]


class OutputPathError(Adr1Error, ValueError):
    """An output path that is, or lies inside, one of the command's inputs; the message names both flags."""


def flag_of(name: str) -> str:
    """The command-line flag of keyword ``name``: ``world_model`` -> ``--world-model``; an upper-case name is a positional's (``PATH``)."""
    return name if name.isupper() else "--" + name.replace("_", "-")


def check_out_outside(out: PathLike, flag: str = "--out", **inputs: PathLike | None) -> Path:
    """Refuse ``out`` when it is an input or lies inside one; returns ``out`` resolved.

    ``inputs`` maps each input's keyword (``data``, ``world_model``: the flag is :func:`flag_of` it; ``A``,
    ``PATH``: a positional) to its path; an input that is ``None`` or does not exist (a registered name such as ``oracle``
    rather than a folder) is skipped. An input inside ``out`` is allowed (``--data runs/d --out
    runs`` writes ``runs/pdm.json`` beside it); a command that writes fixed sub-folders of ``out``
    checks each of them (``flag`` names it in the message).
    """
    target = Path(out).resolve()
    given = [(name, path, Path(path).resolve()) for name, path in inputs.items() if path is not None and Path(path).exists()]
    for name, _path, source in given:
        if target == source:
            raise OutputPathError(f"{flag} {out} is the {flag_of(name)} input; writing there would overwrite it: choose another {flag}")
    # The innermost input that holds the target is the one named.
    for name, path, source in sorted(given, key=lambda g: -len(g[2].parts)):
        if target.is_relative_to(source):
            raise OutputPathError(f"{flag} {out} lies inside the {flag_of(name)} input {path}; choose an {flag} outside it")
    return target
