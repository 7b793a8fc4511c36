"""One writer per dataset store: an exclusive ``flock`` on the store's lock file.

The lock is taken on the open file, so the operating system releases it when the process
ends, however it ends (``kill -9`` included); no stale lock survives a crash. Within one
process, every writer of the same store shares one lock (so a resumed run may reopen a store
its caller still holds); a second *process* is refused with :class:`StoreBusyError`. Worker
processes forked by the writer inherit the lock, so it is held until the last of them exits.
"""

from __future__ import annotations

import fcntl
import os
from pathlib import Path

from adr1.errors import Adr1Error

LOCK_FILE = ".writer.lock"
"""The lock file inside a store folder (empty; only its lock matters)."""

_held: dict[tuple[int, int], list[int]] = {}
"""Per process: (device, inode) of a lock file -> [its descriptor, number of holders]."""


class StoreBusyError(Adr1Error, RuntimeError):
    """Another process is writing to the dataset store; the message names the store and the lock file."""


class WriterLock:
    """The writer lock of one store folder, held from construction until :meth:`release`."""

    def __init__(self, root: Path) -> None:
        path = root / LOCK_FILE
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC, 0o644)
        except OSError as err:
            raise OSError(err.errno, f"cannot open the writer lock of dataset store {root}: {err.strerror}", str(path)) from None
        st = os.fstat(fd)
        self._key: tuple[int, int] | None = (st.st_dev, st.st_ino)
        if self._key in _held:
            os.close(fd)
            _held[self._key][1] += 1
            return
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            self._key = None
            raise StoreBusyError(
                f"{root}: another process is writing to this dataset store (it holds the lock on {path});"
                " wait for it to finish, or write to another folder"
            ) from None
        _held[self._key] = [fd, 1]

    def release(self) -> None:
        """Give up this holder's share; the lock is released when the last holder of this process lets go."""
        if self._key is None:
            return
        entry = _held[self._key]
        entry[1] -= 1
        if entry[1] == 0:
            del _held[self._key]
            os.close(entry[0])
        self._key = None
