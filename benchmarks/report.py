"""What every benchmark report shares: the machine line, the command block and the atomic write.

The scripts beside this file run as ``python benchmarks/<name>.py`` from the repository
root, so this folder is first on their ``sys.path`` and they ``import report``.
"""

from __future__ import annotations

import datetime
import math
import os
import platform
import shlex
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def load_average() -> float:
    """The 1-minute load average (NaN where the platform has none)."""
    return os.getloadavg()[0] if hasattr(os, "getloadavg") else math.nan


def command_line(script: str, argv: list[str] | None = None) -> str:
    """``python <script> <args>`` as it was run: the script relative to the repository root, ``argv`` (default
    ``sys.argv[1:]``) shell-quoted."""
    path = Path(script).resolve()
    shown = path.relative_to(ROOT).as_posix() if path.is_relative_to(ROOT) else str(path)
    return " ".join(["python", shlex.quote(shown), *(shlex.quote(a) for a in (sys.argv[1:] if argv is None else argv))])


def machine_line(load_before: float, libraries: dict[str, str] | None = None) -> str:
    """``Machine: <cpu>, <n> CPUs, Python <v>, NumPy <v>[, <library> <v> ...]; measured <date>; <load before and now>.``"""
    versions = {"Python": platform.python_version(), "NumPy": np.__version__, **(libraries or {})}
    return (
        f"Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, "
        + ", ".join(f"{name} {version}" for name, version in versions.items())
        + f"; measured {datetime.date.today().isoformat()}; 1-minute load average {load_before:.1f} before and"
        f" {load_average():.1f} after the run (above 1, other processes shared the CPUs: absolute times grow,"
        " the ratios much less)."
    )


def command_block(command: str) -> list[str]:
    """The lines that end every report: the command that produced it, as a code block."""
    return ["Command (from the repository root):", "", "```", command, "```"]


def report_text(title: str, body: list[str], machine: str, command: str) -> str:
    """A Markdown report: ``# title``, the body lines, the machine line and the command that produced it."""
    return "\n".join([f"# {title}", "", *body, "", machine, "", *command_block(command), ""])


def write_report(path: Path | str, text: str) -> None:
    """Write ``text`` to ``path`` atomically (parent folders created) and say where it went."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)
    print(f"wrote {path}")


def marked(text: str, markers: tuple[str, str]) -> str | None:
    """What ``text`` holds between the ``(begin, end)`` markers, or ``None`` without both."""
    begin, end = markers
    if begin not in text or end not in text.split(begin, 1)[1]:
        return None
    return text.split(begin, 1)[1].split(end, 1)[0]


def splice(text: str, markers: tuple[str, str], block: str, where: str = "the page") -> str:
    """``text`` with what lies between the ``(begin, end)`` markers replaced by ``block`` (markers kept).

    Generated numbers go between markers in a page people write, and people's reading goes between
    markers in a generated page; either way the rest stays as it is. ``ValueError`` naming
    ``where`` without both markers.
    """
    if marked(text, markers) is None:
        raise ValueError(f"{where}: no {markers[0]} ... {markers[1]} block to fill")
    begin, end = markers
    head, rest = text.split(begin, 1)
    return head + begin + block + end + rest.split(end, 1)[1]
