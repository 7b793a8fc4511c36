"""Atomic file replacement: a reader sees a file's old content or all of its new content, never a part."""

from __future__ import annotations

import contextlib
import os
import re
import tempfile
from pathlib import Path

_TEMP_FILE = re.compile(r"^\.(?P<target>.+)\.[a-z0-9_]{8}\.tmp$")
"""The name of a temporary file of :func:`atomic_write_bytes` (``.<name>.<8 random characters>.tmp``)."""


def temp_target(name: str) -> str | None:
    """The name of the file that ``name`` was a temporary file of (:func:`atomic_write_bytes`), or ``None``."""
    match = _TEMP_FILE.fullmatch(name)
    return None if match is None else match["target"]


def _fsync_dir(folder: Path) -> None:
    """Make a rename inside ``folder`` durable (a no-op where folders cannot be opened)."""
    if not hasattr(os, "O_DIRECTORY"):
        return
    fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> None:
    """Write ``data`` to ``path`` so that ``path`` holds either its old content or all of ``data``.

    The bytes go to a hidden temporary file in the same folder, are fsynced, and the file is
    renamed over ``path`` (``os.replace``); the folder is fsynced after the rename. On any
    error the temporary file is removed and ``path`` is untouched.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    _fsync_dir(path.parent)


def remove_leftover_temps(folder: str | os.PathLike[str]) -> None:
    """Delete the temporary files of :func:`atomic_write_bytes` in ``folder``.

    Such a file outlives its write only when the process was killed before the rename; call this
    where no other writer can be at work in ``folder`` (a run that owns it, at its start).
    """
    for path in Path(folder).iterdir():
        if temp_target(path.name) is not None and path.is_file():
            path.unlink(missing_ok=True)
