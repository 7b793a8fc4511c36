"""What ``adr1 rfb`` writes to ``rfb.json``, as a typed object that reads and writes exactly that JSON.

An :class:`RFBResult` is one world model benchmarked on one pool, in percent: the model
(``model``, ``model_frame``), the pool (:class:`RFBDataset`), the frame it was scored in, the
headline over failure clips (``g_iou``, ``f_iou``, ``daf``, ``surface`` with per-class lists,
``forecast``), the safe originals apart (``safe``), risk detection (``risk``), the per failure
type rows, the 95 % log-bootstrap ``intervals`` per group (:func:`~adr1.benchmark.intervals.headline_intervals`),
the counts, the per-clip sufficient statistics (``per_clip``; ``None`` where a summary was kept
without them, as in the demo's ``results.json``) and the RFB ``config``. ``None`` in a metric
means there was nothing to measure. Keys the type does not know (a cache's own) are ignored when reading.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from adr1.benchmark.intervals import GROUPS, HEADLINE_METRICS
from adr1.data.clip import FAILURE_TYPES
from adr1.io.atomic import atomic_write_bytes
from adr1.io.fields import ResultFileError, field, json_bytes, parsed
from adr1.io.json_file import read_json_object
from adr1.stats import Interval
from adr1.table import Column

RESULT_UNITS = "percent"
RISK_FIELDS: tuple[str, ...] = ("recall", "false_alarm", "auroc")
ROW_METRICS: tuple[str, ...] = ("g_iou", "f_iou", "daf", "surface", "risk_flagged")
"""The metrics of a per-failure-type row and of ``safe`` (each may be ``None``)."""


@dataclass(frozen=True)
class RFBDataset:
    """The pool a result was measured on: its folder, its store name and the split (``None``: every split)."""

    path: str
    name: str
    split: str | None

    def to_dict(self) -> dict[str, Any]:
        """The JSON form (``dataset`` of ``rfb.json``)."""
        return {"path": self.path, "name": self.name, "split": self.split}


def _check_row(row: Any, where: str) -> dict[str, Any]:
    field(row, "count", int, where)
    for metric in ROW_METRICS:
        field(row, metric, float, where, optional=True)
    return row


def _check_intervals(intervals: dict[str, Any], where: str) -> dict[str, Any]:
    for group in GROUPS:
        entry = field(intervals, group, dict, where)
        at = f"{where}.{group}"
        field(entry, "clips", int, at)
        field(entry, "logs", int, at)
        for metric in HEADLINE_METRICS:
            interval = field(entry, metric, dict, at, optional=True)
            if interval is not None:
                parsed(Interval.from_dict, interval, f"{at}.{metric}")
    return intervals


@dataclass(frozen=True)
class RFBResult:
    """One ``rfb.json`` (see the module docstring); metrics in percent."""

    model: str
    model_frame: str
    dataset: RFBDataset
    units: str
    frame: str
    headline: str
    g_iou: float | None
    g_iou_per_class: dict[str, float | None]
    f_iou: float | None
    daf: float | None
    daf_instances: int
    surface: float | None
    surface_per_class: dict[str, float | None]
    forecast: dict[str, dict[str, float | None]]
    safe: dict[str, Any]
    risk: dict[str, Any]
    per_failure_type: dict[str, dict[str, Any]]
    intervals: dict[str, dict[str, Any]]
    clips: int
    failure_clips: int
    safe_clips: int
    logs: int
    clips_leaving_grid: int
    per_clip: list[dict[str, Any]] | None
    config: dict[str, Any]

    @classmethod
    def from_dict(cls, d: dict[str, Any], where: str = "rfb.json", clips: bool = True) -> RFBResult:
        """A result from its JSON form; ``clips=False`` reads one kept without ``per_clip`` (or drops it)."""
        ds = field(d, "dataset", dict, where)
        risk = field(d, "risk", dict, where)
        for key in RISK_FIELDS:
            field(risk, key, float, f"{where}: risk", optional=True)
        per_type = field(d, "per_failure_type", dict, where)
        for kind in FAILURE_TYPES:
            _check_row(field(per_type, kind, dict, f"{where}: per_failure_type"), f"{where}: per_failure_type.{kind}")
        forecast = field(d, "forecast", dict, where)
        for key in ("miou", "iou"):
            field(forecast, key, dict, f"{where}: forecast")

        def metric(key: str) -> float | None:
            value = field(d, key, float, where, optional=True)
            return None if value is None else float(value)

        return cls(
            model=field(d, "model", str, where),
            model_frame=field(d, "model_frame", str, where),
            dataset=RFBDataset(
                field(ds, "path", str, f"{where}: dataset"),
                field(ds, "name", str, f"{where}: dataset"),
                field(ds, "split", str, f"{where}: dataset", optional=True),
            ),
            units=field(d, "units", str, where),
            frame=field(d, "frame", str, where),
            headline=field(d, "headline", str, where),
            g_iou=metric("g_iou"),
            g_iou_per_class=field(d, "g_iou_per_class", dict, where),
            f_iou=metric("f_iou"),
            daf=metric("daf"),
            daf_instances=field(d, "daf_instances", int, where),
            surface=metric("surface"),
            surface_per_class=field(d, "surface_per_class", dict, where),
            forecast=forecast,
            safe=_check_row(field(d, "safe", dict, where), f"{where}: safe"),
            risk=risk,
            per_failure_type=per_type,
            intervals=_check_intervals(field(d, "intervals", dict, where), f"{where}: intervals"),
            clips=field(d, "clips", int, where),
            failure_clips=field(d, "failure_clips", int, where),
            safe_clips=field(d, "safe_clips", int, where),
            logs=field(d, "logs", int, where),
            clips_leaving_grid=field(d, "clips_leaving_grid", int, where),
            per_clip=field(d, "per_clip", list, where) if clips else None,
            config=field(d, "config", dict, where),
        )

    def to_dict(self, clips: bool = True) -> dict[str, Any]:
        """The JSON form, key for key as ``adr1 rfb`` writes it; ``clips=False`` leaves out ``per_clip``."""
        out: dict[str, Any] = {
            "model": self.model,
            "model_frame": self.model_frame,
            "dataset": self.dataset.to_dict(),
            "units": self.units,
            "frame": self.frame,
            "headline": self.headline,
            "g_iou": self.g_iou,
            "g_iou_per_class": self.g_iou_per_class,
            "f_iou": self.f_iou,
            "daf": self.daf,
            "daf_instances": self.daf_instances,
            "surface": self.surface,
            "surface_per_class": self.surface_per_class,
            "forecast": self.forecast,
            "safe": self.safe,
            "risk": self.risk,
            "per_failure_type": self.per_failure_type,
            "intervals": self.intervals,
            "clips": self.clips,
            "failure_clips": self.failure_clips,
            "safe_clips": self.safe_clips,
            "logs": self.logs,
            "clips_leaving_grid": self.clips_leaving_grid,
        }
        if clips:
            if self.per_clip is None:
                raise ValueError(f"RFB result of {self.model}: read without its per-clip counts; an rfb.json needs them")
            out["per_clip"] = self.per_clip
        out["config"] = self.config
        return out

    @classmethod
    def from_json(cls, path: str | os.PathLike[str], clips: bool = True) -> RFBResult:
        """Read an ``rfb.json``; a missing or malformed field is a :class:`ResultFileError` naming the file and field."""
        path = Path(path)
        return cls.from_dict(read_json_object(path, ResultFileError, f"no rfb.json at {path}"), str(path), clips)

    def to_json(self, path: str | os.PathLike[str]) -> Path:
        """Write this result to ``path`` atomically, exactly as ``adr1 rfb`` lays it out; returns the path."""
        atomic_write_bytes(path, json_bytes(self.to_dict()))
        return Path(path)


RFB_HEADLINE: tuple[tuple[str, str], ...] = (("G-IoU", "g_iou"), ("f-IoU", "f_iou"), ("DAF", "daf"), ("surface", "surface"))
"""``(header, key)`` of the RFB's headline metrics on failure clips."""
RFB_COLUMNS: tuple[Column, ...] = (
    *(
        c
        for header, key in RFB_HEADLINE
        for c in (Column(header, key, highlight="higher"), Column(f"{header} 95 % CI", f"intervals.failure.{key}", shown="interval"))
    ),
    Column("risk recall", "risk.recall"),
    Column("false alarm", "risk.false_alarm"),
    Column("AUROC", "risk.auroc"),
    *(Column(f"{name} {h} s", f"forecast.{key}.{h}s") for name, key in (("mIoU", "miou"), ("IoU", "iou")) for h in (1, 2, 3)),
)
"""The columns of a table of ``rfb.json`` results (percent), one row per world model: the headline with intervals."""
RFB_TYPE_COLUMNS: tuple[Column, ...] = (
    Column("count", "count"),
    *(Column(header, key, digits=2) for header, key in RFB_HEADLINE),
    Column("flagged", "risk_flagged", digits=2),
)
"""The columns of a per-failure-type row (``per_failure_type[kind]``, and ``safe``)."""
RFB_SAFE_COLUMNS: tuple[Column, ...] = (
    Column("safe clips", "safe.count"),
    *(Column(header, f"safe.{key}") for header, key in RFB_HEADLINE),
    Column("false alarm", "risk.false_alarm"),
)
"""The same models on the safe originals (reported apart from the headline)."""
RFB_DIFFERENCE_COLUMNS: tuple[Column, ...] = (
    Column("clips", "groups.failure.clips"),
    *(
        c
        for header, key in RFB_HEADLINE
        for c in (
            Column(f"A − B {header}", f"groups.failure.{key}.value", shown="signed"),
            Column(f"{header} 95 % CI", f"groups.failure.{key}", shown="interval"),
        )
    ),
)
"""The columns of a table of paired comparisons (:func:`~adr1.benchmark.intervals.compare_rfb`) on failure clips."""
