"""``adr1 curate``: score constant velocity and the expert on a dataset's held-out windows and write ``curation.json``.

Both rows are scored by :func:`adr1.planning.evaluate.evaluate` on the uncurated splits, so
the verdicts use exactly the scorer, interpolation and EP reference (the rule-based planner,
planned once per scenario for both rows) that ``adr1 evaluate`` uses; the rule and the file
are in :mod:`adr1.planning.curation`.
"""

from __future__ import annotations

import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from adr1.data.kinds import no_scenarios_message
from adr1.data.store import DatasetStore
from adr1.planning.curation import (
    CURATION_FILE,
    REASONS,
    UNCURATED,
    CurationRule,
    curation_document,
    read_curation,
    stale_reason,
    write_curation,
)
from adr1.planning.evaluate import EXPERT, evaluate
from adr1.planning.reference import ProgressReferences

CONSTANT_VELOCITY = "constant-velocity"
DEFAULT_SPLITS: tuple[str, ...] = ("train", "val", "test")
"""Curated by default: the held-out splits (what is evaluated) and train (what GRPO refines on, `--train-scenarios curated`)."""


def curate(
    store: DatasetStore,
    splits: Sequence[str] = DEFAULT_SPLITS,
    rule: CurationRule = CurationRule(),
    batch_size: int = 16,
    progress: bool = True,
    announce: Callable[[str], None] = print,
    references: ProgressReferences | None = None,
) -> dict[str, Any]:
    """Curate ``splits`` of ``store`` by ``rule`` and write ``curation.json``; returns the document.

    Splits without scenarios are left out. A ``curation.json`` already up to date (same
    splits, scenarios, scorer settings and rule) is kept as it is and returned.
    ``references`` holds EP's references of ``store``'s scenarios and takes those computed
    here (see :func:`~adr1.planning.evaluate.evaluate`).
    """
    scenario_splits = [s for s in dict.fromkeys(splits) if any(e["kind"] == "scenario" for e in store.entries(s))]
    if not scenario_splits:
        raise ValueError(no_scenarios_message(store, list(dict.fromkeys(splits))))
    references = ProgressReferences() if references is None else references
    scoring = references.scoring
    old = read_curation(store)
    if (
        old is not None
        and set(old["splits"]) == set(scenario_splits)
        and all(stale_reason(old, store, s, scoring, rule) is None for s in scenario_splits)
    ):
        announce(f"{store.root / CURATION_FILE} is up to date")
        return old
    split_of: dict[str, str] = {}
    rows: dict[str, dict[str, dict[str, Any]]] = {CONSTANT_VELOCITY: {}, EXPERT: {}}
    with tempfile.TemporaryDirectory() as tmp:
        for split in scenario_splits:
            for name in rows:
                result = evaluate(
                    name,
                    store,
                    Path(tmp) / f"{split}-{name}",
                    split=split + UNCURATED,
                    batch_size=batch_size,
                    progress=progress,
                    announce=announce,
                    references=references,
                )
                rows[name].update(result["per_scenario"])
                split_of.update(dict.fromkeys(result["per_scenario"], result["split"]))
    log_of = {e["id"]: str(e.get("log", e["id"])) for e in store.entries()}
    document = curation_document(rule, scoring, split_of, log_of, rows[CONSTANT_VELOCITY], rows[EXPERT])
    write_curation(store, document)
    return document


def format_curation(document: dict[str, Any]) -> str:
    """One line per curated split: windows, kept, dropped by reason, logs."""
    rule = document["rule"]
    lines = [f"rule: keep when constant velocity PDMS < {rule['constant_velocity_below']} and expert PDMS >= {rule['expert_at_least']}"]
    for split, info in document["splits"].items():
        reasons = ", ".join(f"{r} {info['dropped_by_reason'][r]}" for r in REASONS)
        lines.append(
            f"{split}: kept {info['kept']} of {info['windows']} windows ({info['kept_logs']} of {info['logs']} logs); "
            f"dropped {info['dropped']} ({reasons}; both {info['dropped_for_both']})"
        )
    return "\n".join(lines)
