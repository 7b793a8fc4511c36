"""What produced a result: the code's git commit, the versions of adr1, python, torch and numpy, and the device.

:func:`provenance` is written into every checkpoint's ``config.json`` (key ``provenance``) and into
``adr1 demo``'s ``results.json``, so a number can be traced to the code and machine that made it.
It holds no time stamp: two runs of the same code on the same machine write the same bytes.
"""

from __future__ import annotations

import functools
import importlib.metadata
import platform
import subprocess
import sys
from pathlib import Path
from typing import Any

from adr1 import __version__

_SOURCE = Path(__file__).resolve().parent


def _version(package: str) -> str | None:
    try:
        return importlib.metadata.version(package)
    except importlib.metadata.PackageNotFoundError:
        return None


def _git(*args: str) -> str | None:
    """The output of ``git args`` in adr1's source folder, or ``None`` outside a git checkout (an installed wheel)."""
    try:
        done = subprocess.run(["git", *args], cwd=_SOURCE, capture_output=True, text=True, timeout=10, check=False)
    except (OSError, subprocess.SubprocessError):
        return None
    return done.stdout.strip() if done.returncode == 0 else None


def _device() -> str:
    """The accelerator torch sees (``cuda: <name>``), else ``cpu: <processor>``; torch is imported only if already loaded."""
    torch = sys.modules.get("torch")
    if torch is not None and torch.cuda.is_available():
        return f"cuda: {torch.cuda.get_device_name(0)} (x{torch.cuda.device_count()})"
    return f"cpu: {platform.processor() or platform.machine()}"


@functools.cache
def _code() -> tuple[str | None, bool | None]:
    """adr1's own commit and dirty flag: only when its source folder is ``src/adr1`` of the checkout git reports (an
    adr1 installed into some other repository's virtual environment must not record that repository's commit)."""
    top = _git("rev-parse", "--show-toplevel")
    if top is None or Path(top).resolve() != _SOURCE.parents[1]:
        return None, None
    commit = _git("rev-parse", "HEAD")
    status = _git("status", "--porcelain", "--untracked-files=no") if commit else None
    return commit, None if status is None else bool(status)


def provenance() -> dict[str, Any]:
    """``git_commit`` (``None`` outside a checkout) and ``git_dirty`` (uncommitted changes to tracked files; ``None`` likewise),
    ``adr1``, ``python``, ``torch`` and ``numpy`` versions (``None`` when not installed), ``device`` and ``platform``.
    The git state is read once per process."""
    commit, dirty = _code()
    return {
        "git_commit": commit,
        "git_dirty": dirty,
        "adr1": __version__,
        "python": platform.python_version(),
        "torch": _version("torch"),
        "numpy": _version("numpy"),
        "device": _device(),
        "platform": platform.platform(),
    }
