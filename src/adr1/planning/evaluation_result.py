"""What ``adr1 evaluate`` writes to ``pdm.json``, as typed objects that read and write exactly that JSON.

A :class:`PDMEvaluation` is one planner scored on one split: who (``planner``, ``planner_class``),
on what (``dataset``, ``split``, ``curation``), the :class:`PDMSummary` (means over scenarios in
[0, 1], ``collision_rate`` in percent, 95 % log-bootstrap ``intervals``), the scorer ``config`` and
the ``per_scenario`` rows (:meth:`adr1.planning.pdm.PDMResult.row` plus ``reference_progress_m`` and
``log``). The demo's ``results.json`` keeps evaluations without their rows (``per_scenario`` None).
Keys the type does not know are ignored when reading.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from adr1.io.atomic import atomic_write_bytes
from adr1.io.fields import ResultFileError, field, json_bytes, parsed
from adr1.io.json_file import read_json_object
from adr1.planning.comfort import COMFORT_CHECKS
from adr1.planning.pdm import SUB_SCORES
from adr1.stats import Interval
from adr1.table import Column

SUMMARY_SCORES: tuple[str, ...] = (*SUB_SCORES, "collision")
"""Per-scenario values that get a mean and an interval (``collision`` as a 0/1 share)."""


@dataclass(frozen=True)
class PDMSummary:
    """Means of the per-scenario scores (``scores``: each of :data:`SUB_SCORES` in [0, 1]) and their intervals.

    ``collision_rate`` is in percent; ``comfort_checks`` the share of scenarios passing each check;
    ``intervals[k]`` the 95 % log-bootstrap interval of the mean of each of :data:`SUMMARY_SCORES`
    (``collision`` as a share in [0, 1]); ``logs`` the independent units.
    """

    scores: dict[str, float]
    collision_rate: float
    comfort_checks: dict[str, float]
    logs: int
    intervals: dict[str, Interval]

    @classmethod
    def from_dict(cls, d: dict[str, Any], where: str) -> PDMSummary:
        """The summary fields of ``d`` (a ``pdm.json`` or :func:`~adr1.planning.pdm_summary.summarise` output)."""
        checks = field(d, "comfort_checks", dict, where)
        intervals = field(d, "intervals", dict, where)
        return cls(
            scores={k: float(field(d, k, float, where)) for k in SUB_SCORES},
            collision_rate=float(field(d, "collision_rate", float, where)),
            comfort_checks={c: float(field(checks, c, float, f"{where}: comfort_checks")) for c in COMFORT_CHECKS},
            logs=field(d, "logs", int, where),
            intervals={
                k: parsed(Interval.from_dict, field(intervals, k, dict, f"{where}: intervals"), f"{where}: intervals.{k}")
                for k in SUMMARY_SCORES
            },
        )

    def to_dict(self) -> dict[str, Any]:
        """The summary as ``pdm.json`` lays it out (sub-scores first, intervals last)."""
        return {
            **self.scores,
            "collision_rate": self.collision_rate,
            "comfort_checks": dict(self.comfort_checks),
            "logs": self.logs,
            "intervals": {k: v.to_dict() for k, v in self.intervals.items()},
        }


_ROW_FIELDS: tuple[tuple[str, type], ...] = (*((k, float) for k in SUB_SCORES), ("collision", bool), ("log", str), ("comfort_checks", dict))


def _check_rows(rows: Any, where: str) -> dict[str, dict[str, Any]]:
    if not isinstance(rows, dict):
        raise ResultFileError(f"{where}: field 'per_scenario' must be an object keyed by scenario id")
    for sid, row in rows.items():
        for key, kind in _ROW_FIELDS:
            field(row, key, kind, f"{where}: per_scenario[{sid!r}]")
    return rows


@dataclass(frozen=True)
class PDMEvaluation:
    """One ``pdm.json``: a planner's PDM score on a split (see the module docstring)."""

    planner: str
    planner_class: str
    dataset: str
    split: str
    requested_split: str
    curated: bool
    curation: dict[str, Any]
    scenarios: int
    summary: PDMSummary
    config: dict[str, Any]
    per_scenario: dict[str, dict[str, Any]] | None

    @property
    def pdms(self) -> float:
        """The mean PDMS over scenarios, in [0, 1]."""
        return self.summary.scores["pdms"]

    @classmethod
    def from_dict(cls, d: dict[str, Any], where: str = "pdm.json", rows: bool = True) -> PDMEvaluation:
        """An evaluation from its JSON form; ``rows=False`` reads one stored without ``per_scenario`` (or drops it)."""
        return cls(
            planner=field(d, "planner", str, where),
            planner_class=field(d, "planner_class", str, where),
            dataset=field(d, "dataset", str, where),
            split=field(d, "split", str, where),
            requested_split=field(d, "requested_split", str, where),
            curated=field(d, "curated", bool, where),
            curation=field(d, "curation", dict, where),
            scenarios=field(d, "scenarios", int, where),
            summary=PDMSummary.from_dict(d, where),
            config=field(d, "config", dict, where),
            per_scenario=_check_rows(field(d, "per_scenario", dict, where), where) if rows else None,
        )

    def to_dict(self, rows: bool = True) -> dict[str, Any]:
        """The JSON form, key for key as ``adr1 evaluate`` writes it; ``rows=False`` leaves out ``per_scenario``."""
        out = {
            "planner": self.planner,
            "planner_class": self.planner_class,
            "dataset": self.dataset,
            "split": self.split,
            "requested_split": self.requested_split,
            "curated": self.curated,
            "curation": self.curation,
            "scenarios": self.scenarios,
            **self.summary.to_dict(),
            "config": self.config,
        }
        if rows:
            if self.per_scenario is None:
                raise ValueError(f"evaluation of {self.planner}: read without its per-scenario rows; a pdm.json needs them")
            out["per_scenario"] = self.per_scenario
        return out

    @classmethod
    def from_json(cls, path: str | os.PathLike[str], rows: bool = True) -> PDMEvaluation:
        """Read a ``pdm.json``; a missing or malformed field is a :class:`ResultFileError` naming the file and field."""
        path = Path(path)
        return cls.from_dict(read_json_object(path, ResultFileError, f"no pdm.json at {path}"), str(path), rows)

    def to_json(self, path: str | os.PathLike[str]) -> Path:
        """Write this evaluation to ``path`` atomically, exactly as ``adr1 evaluate`` lays it out; returns the path."""
        atomic_write_bytes(path, json_bytes(self.to_dict()))
        return Path(path)


PDM_SUB_SCORE_COLUMNS: tuple[Column, ...] = tuple(
    Column(header, key, 100.0) for header, key in (("NC", "nc"), ("DAC", "dac"), ("TTC", "ttc"), ("C", "comfort"), ("EP", "ep"))
)
"""NAVSIM's sub-scores of a ``pdm.json`` (×100)."""
PDMS_COLUMNS: tuple[Column, ...] = (
    Column("PDMS", "pdms", 100.0, highlight="higher"),
    Column("PDMS 95 % CI", "intervals.pdms", 100.0, shown="interval"),
    Column("collision %", "collision_rate", highlight="lower"),
)
"""PDMS (×100) with its 95 % log-bootstrap interval and the collision rate (percent)."""
PDM_COLUMNS: tuple[Column, ...] = (*PDM_SUB_SCORE_COLUMNS, *PDMS_COLUMNS, Column("scenarios", "scenarios"), Column("logs", "logs"))
"""The columns of a table of ``pdm.json`` results, one row per planner."""
PDM_DIFFERENCE_COLUMNS: tuple[Column, ...] = (
    Column("scenarios", "scenarios"),
    Column("logs", "logs"),
    Column("A − B PDMS", "difference.pdms.value", 100.0, shown="signed"),
    Column("PDMS 95 % CI", "difference.pdms", 100.0, shown="interval"),
    Column("A − B collisions (pp)", "difference.collision.value", 100.0, shown="signed"),
    Column("collisions 95 % CI", "difference.collision", 100.0, shown="interval"),
)
"""The columns of a table of paired comparisons (:func:`~adr1.planning.pdm_summary.compare_pdm`), one row per pair (×100)."""
