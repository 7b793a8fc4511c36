"""The root of adr1's own errors.

Every failure a user can cause and fix (a bad file, a field out of range, settings that do not
match a folder) is an :class:`Adr1Error` whose message names the culprit in one line; the
``adr1`` command prints that line and exits non-zero, without a traceback. The concrete errors
also derive from the built-in exception a Python caller would expect (mostly ``ValueError``).
"""

from __future__ import annotations


class Adr1Error(Exception):
    """A failure of input, settings or files that the user can fix; the message names the file or field."""
