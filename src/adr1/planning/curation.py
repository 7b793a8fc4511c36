"""NAVSIM's curated evaluation splits: keep only the scenarios where the PDM score can tell better from worse.

NAVSIM's navtest keeps a scene when constant velocity scores PDMS < 0.8 (the ego's history
cannot simply be extrapolated) and the human driver scores ≥ 0.8 (the scorer accepts what an
expert did). The same rule here, on PDM scores computed exactly as ``adr1 evaluate`` computes
them (the expert row is the logged expert trajectory):

* ``extrapolable``: constant velocity scores ≥ ``constant_velocity_below`` — dropped;
* ``expert_fails``: the expert scores < ``expert_at_least`` — dropped;
* a scenario may be dropped for both reasons; every other scenario is kept.

``adr1 curate`` (:mod:`adr1.planning.curate`) writes the verdicts to ``curation.json`` at the
dataset root; this module holds the rule, that file's format and the choice of scenarios an
evaluation split name stands for. Split names: ``test`` is the curated test split,
``test-uncurated`` every test window (likewise ``val``, ``train``).

``curation.json``::

    {"schema_version": 1, "rule": CurationRule.to_dict(), "scoring": {"scorer", "reference_planner"},
     "splits": {split: {"windows", "kept", "dropped", "dropped_by_reason": {reason: n}, "dropped_for_both",
                        "logs", "kept_logs", "kept_ids": [...]}},
     "scenarios": {id: {"split", "log", "reasons": [...], "constant_velocity": {sub-scores}, "expert": {sub-scores}}}}

Sub-scores are in [0, 1] (``nc dac ttc comfort ep pdms``).
"""

from __future__ import annotations

import json
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from adr1.data.store import SPLITS, DatasetStore
from adr1.data.store_lock import WriterLock
from adr1.errors import Adr1Error
from adr1.io.atomic import atomic_write_bytes
from adr1.io.json_file import read_json_object
from adr1.planning.pdm import SUB_SCORES

CURATION_FILE = "curation.json"
CURATION_SCHEMA_VERSION = 1
REASONS: tuple[str, ...] = ("extrapolable", "expert_fails")
UNCURATED = "-uncurated"
"""Suffix of a split name that means every window of the split."""
EVALUATION_SPLITS: tuple[str, ...] = tuple(name for s in SPLITS for name in (s, s + UNCURATED))
"""Every split name ``adr1 evaluate --split`` accepts."""


class CurationError(Adr1Error, ValueError):
    """``curation.json`` is malformed or no longer matches its dataset; the message names the file and the fix."""


@dataclass(frozen=True)
class CurationRule:
    """NAVSIM's thresholds: keep when constant velocity's PDMS < ``constant_velocity_below`` and the expert's ≥ ``expert_at_least``."""

    constant_velocity_below: float = 0.8
    expert_at_least: float = 0.8

    def reasons(self, constant_velocity_pdms: float, expert_pdms: float) -> list[str]:
        """Why a scenario with these PDM scores (in [0, 1]) is dropped, in :data:`REASONS` order; empty when it is kept."""
        out = []
        if constant_velocity_pdms >= self.constant_velocity_below:
            out.append("extrapolable")
        if expert_pdms < self.expert_at_least:
            out.append("expert_fails")
        return out

    def to_dict(self) -> dict[str, float]:
        """JSON-ready form."""
        return {"constant_velocity_below": self.constant_velocity_below, "expert_at_least": self.expert_at_least}


def parse_split(name: str) -> tuple[str, bool]:
    """``(store split, curated)`` of an evaluation split name (``test`` → curated test, ``test-uncurated`` → all of it)."""
    if name not in EVALUATION_SPLITS:
        raise ValueError(f"unknown evaluation split {name!r}; choose one of {EVALUATION_SPLITS}")
    return (name[: -len(UNCURATED)], False) if name.endswith(UNCURATED) else (name, True)


def curation_document(
    rule: CurationRule,
    scoring: dict[str, Any],
    split_of: dict[str, str],
    log_of: dict[str, str],
    constant_velocity: dict[str, dict[str, Any]],
    expert: dict[str, dict[str, Any]],
) -> dict[str, Any]:
    """The ``curation.json`` object for scenarios ``split_of`` (id → split), from both rows' per-scenario scores.

    ``constant_velocity`` and ``expert`` map id → an ``evaluate`` per-scenario row (at least the
    :data:`~adr1.planning.pdm.SUB_SCORES`); ``scoring`` is the scorer and reference-planner
    settings they were computed with; ``log_of`` maps id → its log.
    """
    scenarios: dict[str, dict[str, Any]] = {}
    for sid, split in split_of.items():
        cv, ex = constant_velocity[sid], expert[sid]
        scenarios[sid] = {
            "split": split,
            "log": log_of[sid],
            "reasons": rule.reasons(cv["pdms"], ex["pdms"]),
            "constant_velocity": {k: cv[k] for k in SUB_SCORES},
            "expert": {k: ex[k] for k in SUB_SCORES},
        }
    splits = {}
    for split in sorted(set(split_of.values()), key=SPLITS.index):
        rows = {sid: r for sid, r in scenarios.items() if r["split"] == split}
        kept = [sid for sid, r in rows.items() if not r["reasons"]]
        by_reason = Counter(reason for r in rows.values() for reason in r["reasons"])
        splits[split] = {
            "windows": len(rows),
            "kept": len(kept),
            "dropped": len(rows) - len(kept),
            "dropped_by_reason": {reason: by_reason.get(reason, 0) for reason in REASONS},
            "dropped_for_both": sum(1 for r in rows.values() if len(r["reasons"]) == len(REASONS)),
            "logs": len({r["log"] for r in rows.values()}),
            "kept_logs": len({rows[sid]["log"] for sid in kept}),
            "kept_ids": kept,
        }
    return {"schema_version": CURATION_SCHEMA_VERSION, "rule": rule.to_dict(), "scoring": scoring, "splits": splits, "scenarios": scenarios}


def write_curation(store: DatasetStore, document: dict[str, Any]) -> None:
    """Replace ``curation.json`` at the store root atomically, holding the store's writer lock (a store being written
    by another process is refused with :class:`~adr1.data.store_lock.StoreBusyError`)."""
    data = (json.dumps(document, indent=1, allow_nan=False) + "\n").encode("utf-8")
    lock = WriterLock(Path(store.root))
    try:
        atomic_write_bytes(store.root / CURATION_FILE, data)
    finally:
        lock.release()


def read_curation(store: DatasetStore) -> dict[str, Any] | None:
    """The store's ``curation.json``, checked for its keys; ``None`` when the store has none."""
    path = store.root / CURATION_FILE
    if not path.is_file():
        return None
    doc = read_json_object(path, CurationError, "no curation file")
    if doc.get("schema_version") != CURATION_SCHEMA_VERSION:
        raise CurationError(f"{path}: unknown schema_version {doc.get('schema_version')!r} (this adr1 reads {CURATION_SCHEMA_VERSION})")
    for key, kind in (("rule", dict), ("scoring", dict), ("splits", dict), ("scenarios", dict)):
        if not isinstance(doc.get(key), kind):
            raise CurationError(f"{path}: key {key!r} must be a JSON object")
    for split, info in doc["splits"].items():
        if split not in SPLITS or not isinstance(info, dict) or not isinstance(info.get("kept_ids"), list):
            raise CurationError(f"{path}: splits.{split} must be a split of {SPLITS} with a list 'kept_ids'")
        unknown = [sid for sid in info["kept_ids"] if sid not in doc["scenarios"]]
        if unknown:
            raise CurationError(f"{path}: splits.{split}.kept_ids lists {unknown[:3]} that are not in 'scenarios'")
    return doc


def stale_reason(
    doc: dict[str, Any], store: DatasetStore, split: str, scoring: dict[str, Any], rule: CurationRule | None = None
) -> str | None:
    """Why ``doc`` cannot stand for ``split`` of ``store`` under ``scoring`` (and ``rule``, if given); ``None`` if it can.

    It cannot when it was made with other scorer or reference-planner settings, another rule,
    or when the split's scenarios changed since (logs added or removed).
    """
    if split not in doc["splits"]:
        return f"it does not cover split {split!r} (it covers {sorted(doc['splits'])})"
    if doc["scoring"] != json.loads(json.dumps(scoring)):
        return "it was scored with other scorer or reference-planner settings"
    if rule is not None and doc["rule"] != rule.to_dict():
        return f"it was made with another rule ({doc['rule']})"
    ids = {e["id"] for e in store.entries(split) if e["kind"] == "scenario"}
    curated = {sid for sid, r in doc["scenarios"].items() if r.get("split") == split}
    if ids != curated:
        return f"split {split!r} changed since ({len(ids - curated)} scenarios not curated, {len(curated - ids)} gone)"
    return None


def split_entries(
    store: DatasetStore, split: str, curated: bool, scoring: dict[str, Any], announce: Callable[[str], None] = print
) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """The scenario entries an evaluation of ``split`` scores, and what ``pdm.json`` records about the choice.

    Uncurated: every scenario of the split. Curated: the split's kept scenarios in
    ``curation.json``; when the store has no curation file, or the curation keeps none of the
    split, this is announced and every scenario is used (recorded as ``curated: false``). A
    curation that no longer matches the store or the scorer is refused (:class:`CurationError`).
    """
    entries = [e for e in store.entries(split) if e["kind"] == "scenario"]
    if not curated:
        return entries, {"curated": False, "note": "uncurated split requested"}
    doc = read_curation(store)
    path = store.root / CURATION_FILE
    if doc is None:
        note = f"dataset {store.root} has no {CURATION_FILE} (make one with: adr1 curate --data {store.root})"
    elif split not in doc["splits"]:
        note = f"{path} does not cover split {split!r}"
    else:
        reason = stale_reason(doc, store, split, scoring)
        if reason is not None:
            raise CurationError(f"{path} cannot be used for split {split!r}: {reason}; rerun: adr1 curate --data {store.root}")
        info = doc["splits"][split]
        if info["kept"]:
            kept = set(info["kept_ids"])
            summary = {k: v for k, v in info.items() if k != "kept_ids"}
            return [e for e in entries if e["id"] in kept], {"curated": True, "rule": doc["rule"], **summary}
        note = f"the curation in {path} keeps none of the {info['windows']} {split} scenarios"
    announce(f"note: {note}; evaluating the uncurated {split} split instead")
    return entries, {"curated": False, "note": note}
