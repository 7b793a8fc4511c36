"""What a store's splits hold by kind (clip / scenario), and the one-line error for a split without scenarios."""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence

from adr1.data.store import SPLITS, DatasetStore

HOW_TO_GET_SCENARIOS = (
    "a scenario is a clip plus the map, the agents' true futures and the 4 s expert trajectory that PDM scoring and"
    " GRPO need: adr1 generate writes them, and adr1 import-occ3d writes one for every window whose scene goes on"
    " 4 s past its anchor (an import made by an older adr1 holds clips only: import it again into a new folder)"
)


def kind_counts(store: DatasetStore) -> dict[str, dict[str, int]]:
    """``{kind: {split: count}}`` for kinds ``clip`` and ``scenario``, every split listed (zeros included)."""
    counts = Counter((e["kind"], e["split"]) for e in store.entries())
    return {kind: {split: counts.get((kind, split), 0) for split in SPLITS} for kind in ("clip", "scenario")}


def no_scenarios_message(store: DatasetStore, splits: Sequence[str], purpose: str = "") -> str:
    """Why ``splits`` of ``store`` cannot be scored or refined on: what they hold instead, and how to get scenarios.

    ``purpose`` follows "no scenarios" (for example " to refine on").
    """
    counts = kind_counts(store)
    clips = sum(counts["clip"][s] for s in splits)
    subject = f"split {splits[0]!r} holds" if len(splits) == 1 else f"splits {list(splits)} hold"
    what = f"{clips} clips but no scenarios" if clips else "no scenarios"
    per_split = "; ".join(f"{kind}s per split: " + ", ".join(f"{s} {n}" for s, n in counts[kind].items()) for kind in ("scenario", "clip"))
    return f"dataset {store.root}: {subject} {what}{purpose} ({per_split}); {HOW_TO_GET_SCENARIOS}"
