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
import math
import os
import zipfile
import zlib
from collections.abc import Mapping
from pathlib import Path
from types import TracebackType
from typing import IO

import numpy as np

from adr1.errors import Adr1Error

_ZIP_DATE = (1980, 1, 1, 0, 0, 0)
_UNREADABLE = (zipfile.BadZipFile, zlib.error, EOFError, ValueError, NotImplementedError, RuntimeError)
"""What numpy / zipfile raise for a truncated or corrupt archive or member (or one of an unsupported compression, or encrypted)."""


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


MAX_FIELD_BYTES = 256 * 2**20
"""Largest field an :class:`NpzReader` reads unless told otherwise (256 MiB; an Occ3D-grid clip's largest field, int32
instances of 10 frames, is 25.6 MB)."""
_CHUNK = 2**20
_NPY_MAGIC = b"\x93NUMPY"


class NpzReader:
    """Reads fields of one ``.npz`` file, turning every failure into an error naming file and field.

    Use as a context manager. Opening raises ``FileNotFoundError`` (with the path) for a
    missing file and :class:`ClipFileError` for a file that is not a readable npz archive
    (truncated, corrupt, a plain ``.npy``). Nothing is allocated or decompressed before it is
    checked: a field's ``.npy`` header is read first (:meth:`declared`), and a field holding
    Python objects (a pickle), declaring more than ``max_bytes`` bytes, or whose zip member's
    uncompressed size differs from what its header declares is refused.
    """

    def __init__(self, path: str | os.PathLike[str], max_bytes: int = MAX_FIELD_BYTES) -> None:
        self.path = Path(path)
        self.max_bytes = int(max_bytes)
        if not self.path.is_file():
            raise FileNotFoundError(errno.ENOENT, "no such data file", str(self.path))
        try:
            self._zip = zipfile.ZipFile(self.path)
        except (zipfile.BadZipFile, EOFError, ValueError) as err:
            with open(self.path, "rb") as f:
                single = f.read(len(_NPY_MAGIC)) == _NPY_MAGIC
            if single:
                raise ClipFileError(f"file {self.path}: holds a single array, not an .npz archive of fields") from None
            raise ClipFileError(f"file {self.path}: not a readable .npz archive (truncated or corrupt?): {err}") from None
        self._members = {info.filename.removesuffix(".npy"): info for info in self._zip.infolist()}

    @property
    def keys(self) -> tuple[str, ...]:
        """The field names in the archive."""
        return tuple(self._members)

    def has(self, key: str) -> bool:
        """Whether field ``key`` is present."""
        return key in self._members

    def _open(self, key: str) -> tuple[IO[bytes], np.dtype, tuple[int, ...], bool]:
        """The member of ``key`` opened after its header, and the header's dtype, shape and Fortran order, all checked."""
        if key not in self._members:
            raise ClipFileError(f"file {self.path}: missing field {key!r}")
        info = self._members[key]
        where = f"file {self.path}: field {key!r}"
        member = self._zip.open(info)
        try:
            version = np.lib.format.read_magic(member)
            if version == (1, 0):
                shape, fortran, dtype = np.lib.format.read_array_header_1_0(member)
            elif version == (2, 0):
                shape, fortran, dtype = np.lib.format.read_array_header_2_0(member)
            else:
                raise ValueError(f".npy format version {version[0]}.{version[1]}, which adr1 does not read")
            header_size = member.tell()
        except BaseException:
            member.close()
            raise
        problem = None
        if dtype.hasobject:
            problem = "holds Python objects (a pickle), which adr1 does not read"
        elif any(s < 0 for s in shape):
            problem = f"declares the negative shape {list(shape)}"
        else:
            size = math.prod(shape) * dtype.itemsize
            if size > self.max_bytes:
                problem = f"declares {dtype.name}{list(shape)}, {size:,} bytes, beyond the limit of {self.max_bytes:,} bytes; not read"
            elif info.file_size != header_size + size:
                problem = (
                    f"declares {dtype.name}{list(shape)} ({size:,} bytes) but its zip member holds "
                    f"{info.file_size - header_size:,} bytes of data (corrupt or altered)"
                )
        if problem:
            member.close()
            raise ClipFileError(f"{where} {problem}")
        return member, dtype, shape, fortran

    def declared(self, key: str) -> tuple[np.dtype, tuple[int, ...]]:
        """The dtype and shape field ``key``'s header declares, checked as :meth:`get` checks them, reading no data."""
        try:
            member, dtype, shape, _ = self._open(key)
        except ClipFileError:
            raise
        except _UNREADABLE as err:
            raise ClipFileError(f"file {self.path}: field {key!r} is unreadable (truncated or corrupt?): {err}") from None
        member.close()
        return dtype, shape

    def get(self, key: str) -> np.ndarray:
        """Field ``key``; raises :class:`ClipFileError` if it is missing, refused (see the class) or its member is corrupt."""
        try:
            member, dtype, shape, fortran = self._open(key)
            with member:
                size = math.prod(shape) * dtype.itemsize
                data = np.empty(size, np.uint8)
                view, filled = data.data, 0
                while filled < size:
                    chunk = member.read(min(_CHUNK, size - filled))
                    if not chunk:
                        raise EOFError(f"the member ends after {filled:,} of {size:,} bytes")
                    view[filled : filled + len(chunk)] = chunk
                    filled += len(chunk)
                member.read(1)  # reaches the member's end, where zipfile checks its CRC
        except ClipFileError:
            raise
        except _UNREADABLE as err:
            raise ClipFileError(f"file {self.path}: field {key!r} is unreadable (truncated or corrupt?): {err}") from None
        if size == 0:
            return np.empty(shape, dtype, order="F" if fortran else "C")
        return data.view(dtype).reshape(shape, order="F" if fortran else "C")

    def close(self) -> None:
        """Close the underlying archive."""
        self._zip.close()

    def __enter__(self) -> NpzReader:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        self.close()
