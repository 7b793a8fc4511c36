"""Pickle-free, deterministic ``.npz`` archives and careful reading.

``np.savez_compressed`` stamps every member with the current time, so the same arrays
written twice give different bytes; :func:`npz_bytes` writes the same standard archive
(one ``<key>.npy`` member per array, deflate-compressed, readable by ``np.load``) with a
fixed timestamp and fixed attributes, so equal inputs give equal files (and equal sha256)
with a given zlib. Object arrays are refused: nothing written or read here is a pickle.
"""

from __future__ import annotations

import errno
import io
import os
import zipfile
import zlib
from collections.abc import Mapping
from pathlib import Path
from types import TracebackType

import numpy as np

from adr1.errors import Adr1Error

_ZIP_DATE = (1980, 1, 1, 0, 0, 0)
_UNREADABLE = (zipfile.BadZipFile, zlib.error, EOFError, ValueError)
"""What numpy / zipfile raise for a truncated or corrupt archive or member."""


class ClipFileError(Adr1Error, ValueError):
    """A data ``.npz`` file (clip, scenario, Occ3D labels) is unreadable or malformed.

    The message names the file and, where there is one, the field.
    """


def npz_bytes(arrays: Mapping[str, np.ndarray], compresslevel: int = 6) -> bytes:
    """A deterministic compressed ``.npz`` archive holding ``arrays`` (in the mapping's order)."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for key, value in arrays.items():
            array = np.asarray(value)
            if array.dtype.hasobject:
                raise TypeError(f"npz field {key!r}: object arrays are not stored (dtype {array.dtype})")
            member = io.BytesIO()
            np.lib.format.write_array(member, array, allow_pickle=False)
            info = zipfile.ZipInfo(f"{key}.npy", date_time=_ZIP_DATE)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.create_system = 3
            info.external_attr = 0o644 << 16
            zf.writestr(info, member.getvalue(), compresslevel=compresslevel)
    return buf.getvalue()


class NpzReader:
    """Reads fields of one ``.npz`` file, turning every failure into an error naming file and field.

    Use as a context manager. Opening raises ``FileNotFoundError`` (with the path) for a
    missing file and :class:`ClipFileError` for a file that is not a readable npz archive
    (truncated, corrupt, a plain ``.npy``, or pickled data).
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise FileNotFoundError(errno.ENOENT, "no such data file", str(self.path))
        try:
            npz = np.load(self.path, allow_pickle=False)
        except _UNREADABLE as err:
            raise ClipFileError(f"file {self.path}: not a readable .npz archive (truncated or corrupt?): {err}") from None
        if not isinstance(npz, np.lib.npyio.NpzFile):
            raise ClipFileError(f"file {self.path}: holds a single array, not an .npz archive of fields")
        self._npz = npz

    @property
    def keys(self) -> tuple[str, ...]:
        """The field names in the archive."""
        return tuple(self._npz.files)

    def has(self, key: str) -> bool:
        """Whether field ``key`` is present."""
        return key in self._npz.files

    def get(self, key: str) -> np.ndarray:
        """Field ``key``; raises :class:`ClipFileError` if it is missing or its member is corrupt."""
        if key not in self._npz.files:
            raise ClipFileError(f"file {self.path}: missing field {key!r}")
        try:
            return self._npz[key]
        except _UNREADABLE as err:
            raise ClipFileError(f"file {self.path}: field {key!r} is unreadable (truncated or corrupt?): {err}") from None

    def close(self) -> None:
        """Close the underlying archive."""
        self._npz.close()

    def __enter__(self) -> NpzReader:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        self.close()
