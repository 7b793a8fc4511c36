"""Resume-or-refuse: a folder made with other settings is refused by a message naming every differing field.

A run keeps a *fingerprint* of what it was made of (a JSON-ready dict: settings, data, model
configs, the identity of its inputs) beside its outputs. A rerun into the same folder compares
its own fingerprint with the stored one, field by field and into nested objects, and goes on
only if they are equal.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from typing import Any

from adr1.errors import Adr1Error


class RunMismatchError(Adr1Error, ValueError):
    """A folder holds a run of other settings; the message names the file and each differing field."""


def differing_fields(stored: Any, wanted: Any, prefix: str = "") -> list[str]:
    """``"<field> is <stored> there, <wanted> now"`` for each leaf where ``stored`` and ``wanted`` differ (dotted paths;
    ``"<field> is missing there"`` where ``stored`` lacks it)."""
    if isinstance(stored, Mapping) and isinstance(wanted, Mapping):
        return [
            d
            for k in sorted(set(stored) | set(wanted), key=str)
            for d in differing_fields(stored.get(k), wanted.get(k), f"{prefix}.{k}" if prefix else str(k))
        ]
    if stored == wanted:
        return []
    name = prefix or "value"
    return [f"{name} is missing there" if stored is None else f"{name} is {stored!r} there, {wanted!r} now"]


def require_same_run(stored: Mapping[str, Any], wanted: Mapping[str, Any], where: str | os.PathLike[str], what: str = "a run") -> None:
    """Raise :class:`RunMismatchError` unless ``stored`` (read from ``where``) holds ``wanted``'s keys with equal values.

    Keys of ``stored`` that ``wanted`` does not name are not compared.
    """
    diffs = differing_fields({k: stored.get(k) for k in wanted}, dict(wanted))
    if diffs:
        raise RunMismatchError(
            f"{os.fspath(where)}: holds {what} of other settings: field {'; field '.join(diffs)}; use another --out or the same settings"
        )
