"""Reading JSON that comes from files (stores, checkpoints, results, Occ3D annotations): bounded in size and depth.

Every JSON read of a user's file goes through :func:`parse_json` (or :func:`read_json_object`), so
a hostile file ends in a one-line error naming it, never in a ``RecursionError`` or a read of an
unbounded file: a file larger than :data:`MAX_JSON_BYTES` is refused before it is read, and a
document nested deeper than :data:`MAX_JSON_DEPTH` levels is refused.
"""

from __future__ import annotations

import errno
import json
from pathlib import Path
from typing import Any

MAX_JSON_BYTES = 64 * 2**20
"""Largest JSON file read (64 MiB; the largest the project writes, a results file with one row per scenario, is a few MB)."""
MAX_JSON_DEPTH = 64
"""Deepest nesting of arrays and objects accepted (the project's own files nest at most about 8 levels)."""


def json_depth(doc: Any) -> int:
    """How deeply arrays and objects nest in ``doc`` (a scalar: 0, ``[]``: 1, ``[[1]]``: 2); no recursion."""
    deepest, stack = 0, [(doc, 1)]
    while stack:
        node, depth = stack.pop()
        children = node.values() if isinstance(node, dict) else node if isinstance(node, list) else None
        if children is not None:
            deepest = max(deepest, depth)
            stack.extend((child, depth + 1) for child in children)
    return deepest


def parse_json(data: bytes | str, where: str, error: type[ValueError], max_depth: int = MAX_JSON_DEPTH) -> Any:
    """The JSON document ``data``; text that is not JSON or nests deeper than ``max_depth`` raises ``error`` naming ``where``."""
    try:
        doc = json.loads(data)
    except RecursionError:
        raise error(f"{where}: not accepted as JSON: nested deeper than {max_depth} levels") from None
    except (ValueError, UnicodeDecodeError) as err:
        raise error(f"{where}: not valid JSON: {err}") from None
    if json_depth(doc) > max_depth:
        raise error(f"{where}: not accepted as JSON: nested deeper than {max_depth} levels")
    return doc


def read_json_bytes(path: Path, error: type[ValueError], max_bytes: int = MAX_JSON_BYTES) -> bytes:
    """The bytes of the JSON file ``path``, at most ``max_bytes`` of them (a larger file raises ``error`` naming it)."""
    with open(path, "rb") as f:
        data = f.read(max_bytes + 1)
    if len(data) > max_bytes:
        raise error(f"{path}: larger than {max_bytes} bytes, more than a JSON file of adr1 holds; not read")
    return data


def read_json_object(path: Path, error: type[ValueError], missing: str, max_bytes: int = MAX_JSON_BYTES) -> dict[str, Any]:
    """The JSON object in ``path``.

    A missing file raises ``FileNotFoundError`` with ``missing`` as its message; a file that is
    larger than ``max_bytes``, not JSON, nested too deeply (:func:`parse_json`) or whose top level
    is not an object raises ``error`` naming the file.
    """
    if not path.is_file():
        raise FileNotFoundError(errno.ENOENT, missing, str(path))
    doc = parse_json(read_json_bytes(path, error, max_bytes), str(path), error)
    if not isinstance(doc, dict):
        raise error(f"{path}: expected a JSON object at the top level, got {type(doc).__name__}")
    return doc
