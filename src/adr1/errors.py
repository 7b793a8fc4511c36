"""The root of adr1's own errors.

Every failure a user can cause and fix (a bad file, a field out of range, settings that do not
match a folder) is an :class:`Adr1Error` whose message names the culprit in one line; the
``adr1`` command prints that line and exits non-zero, without a traceback. The concrete errors
also derive from the built-in exception a Python caller would expect (mostly ``ValueError``).
"""

from __future__ import annotations

import difflib
import errno
import os
from collections.abc import Iterable


class Adr1Error(Exception):
    """A failure of input, settings or files that the user can fix; the message names the file or field."""


def did_you_mean(name: object, names: Iterable[object]) -> str:
    """``" (did you mean 'x'?)"`` naming the known names closest to ``name`` (``difflib``), or ``""`` when none is close.

    ``names`` is any iterable of known names (non-strings are skipped); append the result to an
    "unknown NAME" message.
    """
    known = [n for n in names if isinstance(n, str)]
    close = difflib.get_close_matches(str(name), known, n=3, cutoff=0.7)
    return f" (did you mean {' or '.join(map(repr, close))}?)" if close else ""


_OS_ERROR_TEXT = {
    "ENOENT": "no such file or folder",
    "EACCES": "permission denied",
    "EPERM": "operation not permitted",
    "EISDIR": "a folder, not a file",
    "ENOTDIR": "not a folder",
    "EEXIST": "already exists",
    "ENOTEMPTY": "folder not empty",
    "ENOSPC": "no space left on the device",
    "EROFS": "read-only file system",
    "ENAMETOOLONG": "file name too long",
    "ELOOP": "too many levels of symbolic links",
    "EXDEV": "cannot move across file systems",
}


def os_error_text(err: OSError) -> str:
    """``err`` in one line without Python's ``[Errno N]`` framing: ``no such file or folder: PATH``.

    The standard text of an errno becomes a short phrase before the file; a message of our own (an
    ``OSError`` raised with a custom ``strerror``) follows the file it names: ``PATH: not a dataset store``.
    """
    if err.errno is None or err.strerror is None:
        return str(err)
    files = " -> ".join(os.fsdecode(f) for f in (err.filename, err.filename2) if f is not None)
    if err.strerror != os.strerror(err.errno):
        return f"{files}: {err.strerror}" if files else err.strerror
    text = _OS_ERROR_TEXT.get(errno.errorcode.get(err.errno, ""), err.strerror.lower())
    if err.errno == errno.EEXIST and err.filename is not None and not os.path.isdir(err.filename):
        text += " and is not a folder"  # mkdir(exist_ok=True) on a file
    return f"{text}: {files}" if files else text
