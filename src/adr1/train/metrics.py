"""The per-step metrics log of a training run: ``metrics.jsonl``, one JSON record per line with an integer ``step``.

Every trainer keeps one beside its checkpoints (:func:`adr1.train.loop.fit` appends a record per step). A resumed
run reads back the records up to its checkpoint's step and rewrites the file with them, so the
log always agrees with the checkpoint.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from adr1.errors import Adr1Error
from adr1.io.atomic import atomic_write_bytes
from adr1.io.json_file import parse_json, read_json_bytes

METRICS_FILE = "metrics.jsonl"
MAX_METRICS_BYTES = 1024 * 2**20
"""Largest metrics log read back (1 GiB: a million steps of records of about 1 kB)."""


class MetricsFileError(Adr1Error, ValueError):
    """A ``metrics.jsonl`` line (other than a torn last one) is not a metrics record; the message names file and line."""


def read_metrics(out_dir: Path, up_to_step: int) -> list[dict[str, Any]]:
    """The records of ``out_dir/metrics.jsonl`` with ``step <= up_to_step``.

    Records after a checkpoint were written by a run that stopped before its next checkpoint;
    the resumed run writes them again. A torn last line (a run killed mid-write) is dropped;
    any other unreadable line (not JSON, nested too deeply, no integer ``step``) is a
    :class:`MetricsFileError` naming the file and line.
    """
    path = Path(out_dir) / METRICS_FILE
    if not path.is_file():
        return []
    lines = read_json_bytes(path, MetricsFileError, MAX_METRICS_BYTES).splitlines()
    records = []
    for n, line in enumerate(lines, 1):
        try:
            record = parse_json(line, f"{path}: line {n}", MetricsFileError)
        except MetricsFileError:
            if n == len(lines):
                break
            raise
        if not isinstance(record, dict) or isinstance(record.get("step"), bool) or not isinstance(record.get("step"), int):
            raise MetricsFileError(f"{path}: line {n} is not a metrics record with an integer 'step'")
        if record["step"] <= up_to_step:
            records.append(record)
    return records


def write_metrics(out_dir: Path, records: Sequence[dict[str, Any]]) -> None:
    """Replace ``out_dir/metrics.jsonl`` by ``records``, atomically."""
    atomic_write_bytes(Path(out_dir) / METRICS_FILE, "".join(json.dumps(r) + "\n" for r in records).encode("utf-8"))


def append_metrics(out_dir: Path, record: dict[str, Any]) -> None:
    """Append one record to ``out_dir/metrics.jsonl`` (flushed, so a running job can be watched)."""
    with open(Path(out_dir) / METRICS_FILE, "a", encoding="utf-8") as f:
        f.write(json.dumps(record) + "\n")
        f.flush()
