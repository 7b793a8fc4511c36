"""Result files (``pdm.json``, ``rfb.json``): their bytes, and typed fields that name the file and field when wrong."""

from __future__ import annotations

import json
from collections.abc import Callable
from typing import Any, TypeVar

from adr1.errors import Adr1Error


class ResultFileError(Adr1Error, ValueError):
    """A result file (``pdm.json``, ``rfb.json``, ...) lacks a field or holds one of the wrong type."""


_NUMBER = (int, float)
T = TypeVar("T")


def field(doc: Any, key: str, kind: type | tuple[type, ...], where: str, optional: bool = False) -> Any:
    """``doc[key]``, checked to be of ``kind`` (``None`` allowed when ``optional``); ``where`` names the file and path.

    ``float`` accepts ints too (JSON does not tell them apart); ``int`` and ``float`` refuse bools.
    """
    if not isinstance(doc, dict):
        raise ResultFileError(f"{where}: expected an object, got {type(doc).__name__}")
    if key not in doc:
        raise ResultFileError(f"{where}: field {key!r} is missing")
    value = doc[key]
    if value is None and optional:
        return None
    kinds = kind if isinstance(kind, tuple) else (kind,)
    if float in kinds:
        kinds = (*kinds, int)
    numeric = any(k in _NUMBER for k in kinds)
    if not isinstance(value, kinds) or (numeric and isinstance(value, bool) and bool not in kinds):
        names = " or ".join(k.__name__ for k in kinds) + (" or null" if optional else "")
        raise ResultFileError(f"{where}: field {key!r} must be {names}, got {type(value).__name__}")
    return value


def parsed(parse: Callable[[Any, str], T], value: Any, where: str) -> T:
    """``parse(value, where)``, its ``ValueError`` turned into a :class:`ResultFileError` (same message)."""
    try:
        return parse(value, where)
    except ResultFileError:
        raise
    except ValueError as err:
        raise ResultFileError(str(err)) from None


def json_bytes(doc: dict[str, Any]) -> bytes:
    """The bytes a result file holds: JSON indented by 2, keys in insertion order, no NaN, one trailing newline."""
    return (json.dumps(doc, indent=2, allow_nan=False) + "\n").encode("utf-8")
