"""Reading the JSON object files that describe artefacts (stores, checkpoints, Occ3D annotations)."""

from __future__ import annotations

import errno
import json
from pathlib import Path
from typing import Any


def read_json_object(path: Path, error: type[ValueError], missing: str) -> dict[str, Any]:
    """The JSON object in ``path``.

    A missing file raises ``FileNotFoundError`` with ``missing`` as its message; a file that is
    not JSON, or whose top level is not an object, raises ``error`` naming the file.
    """
    if not path.is_file():
        raise FileNotFoundError(errno.ENOENT, missing, str(path))
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (ValueError, UnicodeDecodeError) as err:
        raise error(f"{path}: not valid JSON: {err}") from None
    if not isinstance(doc, dict):
        raise error(f"{path}: expected a JSON object at the top level, got {type(doc).__name__}")
    return doc
