"""The per-step metrics log of a training run: ``metrics.jsonl``, one JSON record per line with an integer ``step``.

Every trainer keeps one beside its checkpoints (:func:`adr1.train.loop.fit` appends a record per step). A resumed
run reads back the records up to its checkpoint's step and rewrites the file with them, so the
log always agrees with the checkpoint.

With the environment variable ``ADR1_TENSORBOARD=1`` (and the ``tensorboard`` package: ``pip install
'adr1[tensorboard]'``) every appended record is also written as TensorBoard scalars into
``<out_dir>/tensorboard/`` (``tensorboard --logdir <out_dir>``). That sink is a view only: nothing reads
it back, and a resumed run appends the steps it repeats again.
"""

from __future__ import annotations

import atexit
import json
import os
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


TENSORBOARD_ENV = "ADR1_TENSORBOARD"
"""The environment variable that turns the TensorBoard sink on (any value but empty or ``0``)."""
TENSORBOARD_DIR = "tensorboard"
_writers: dict[Path, Any] = {}


class TensorBoardMissingError(Adr1Error, ModuleNotFoundError):
    """The TensorBoard sink is on but the ``tensorboard`` package is not installed."""


def tensorboard_on() -> bool:
    """Whether :data:`TENSORBOARD_ENV` asks for the TensorBoard sink."""
    return os.environ.get(TENSORBOARD_ENV, "") not in ("", "0")


def _tensorboard_writer(out_dir: Path) -> Any:
    folder = Path(out_dir).resolve() / TENSORBOARD_DIR
    if folder not in _writers:
        try:
            from torch.utils.tensorboard import SummaryWriter
        except ImportError:
            raise TensorBoardMissingError(
                f"{TENSORBOARD_ENV} is set but the tensorboard package is not installed: pip install 'adr1[tensorboard]', "
                f"or unset {TENSORBOARD_ENV}"
            ) from None
        _writers[folder] = writer = SummaryWriter(log_dir=str(folder))
        atexit.register(writer.close)
    return _writers[folder]


def log_tensorboard(out_dir: Path, record: dict[str, Any]) -> None:
    """Write the numeric values of ``record`` as scalars at its ``step`` into ``out_dir/tensorboard`` (flushed)."""
    writer = _tensorboard_writer(out_dir)
    for key, value in record.items():
        if key != "step" and isinstance(value, (int, float)) and not isinstance(value, bool):
            writer.add_scalar(key, value, record["step"])
    writer.flush()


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
    """Append one record to ``out_dir/metrics.jsonl`` (flushed, so a running job can be watched), and to TensorBoard
    when :func:`tensorboard_on`."""
    with open(Path(out_dir) / METRICS_FILE, "a", encoding="utf-8") as f:
        f.write(json.dumps(record) + "\n")
        f.flush()
    if tensorboard_on():
        log_tensorboard(out_dir, record)
