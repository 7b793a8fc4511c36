"""The RFB reference rows in both frames: copy-last, warp-last, constant velocity and the oracle.

Scores every reference model on an RFB pool (``adr1 synthesize ... --out CF``, then ``CF/rfb``)
ego-centred and in the anchor frame with :func:`adr1.benchmark.run_rfb`, keeps each ``rfb.json``
under ``--runs``, and writes the tables (headline over failure clips with 95 % log-bootstrap
intervals, per failure type, the safe originals, risk detection, and paired differences from
:func:`adr1.benchmark.compare_rfb`) into the block between the ``rfb-reference`` markers of
``--doc``. Run from the repository root:

    python benchmarks/rfb_reference.py --data /tmp/rfb_cf2/rfb --runs /tmp/rfb_reference --doc docs/benchmark.md
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import Counter
from pathlib import Path
from typing import Any

from adr1.benchmark import RFBConfig, compare_rfb, run_rfb, write_outputs
from adr1.benchmark.result import RFB_COLUMNS, RFB_DIFFERENCE_COLUMNS, RFBResult
from adr1.data import DatasetStore
from adr1.table import Column, Table, interval_text
from report import command_block, command_line, load_average, machine_line, splice, write_report

MODELS = ("copy-last", "warp-last", "constant-velocity", "oracle")
FRAMES = ("ego", "anchor")
KINDS = ("offroad", "static", "dynamic")
PAIRS = (("warp-last", "copy-last"), ("constant-velocity", "warp-last"))
MARKERS = ("<!-- rfb-reference:start -->", "<!-- rfb-reference:end -->")


def _v(value: float | None) -> str:
    return "n/a" if value is None else f"{value:.1f}"


def _ci(interval: dict[str, Any] | None) -> str:
    return "n/a" if interval is None else f"{interval['value']:.1f} {interval_text(interval)}"


def tables(results: dict[tuple[str, str], dict[str, Any]], pool: str, command: str, machine: str, seconds: float) -> list[str]:
    """The Markdown block."""
    first = results[(FRAMES[0], MODELS[0])]
    per_type = {k: first["per_failure_type"][k]["count"] for k in KINDS}
    lines = [
        f"Pool `{pool}`: {first['clips']} clips from {first['logs']} logs — {first['failure_clips']} failure clips "
        f"({', '.join(f'{n} {k}' for k, n in per_type.items())}) and {first['safe_clips']} safe originals. Percent; "
        "brackets: 95 % log-bootstrap interval (2000 resamples of the logs). Headline = failure clips only.",
        "",
        Table.of(
            {f"{model}, {frame}": results[(frame, model)] for frame in FRAMES for model in MODELS}, RFB_COLUMNS[:8], "model, frame"
        ).to_markdown(),
    ]
    lines += [
        "",
        "Per failure type (G-IoU / f-IoU / DAF / surface), and the safe originals reported apart:",
        "",
        "| model | frame | " + " | ".join(KINDS) + " | safe |",
        "|---|---|" + "---|" * (len(KINDS) + 1),
    ]
    for frame in FRAMES:
        for model in MODELS:
            r = results[(frame, model)]
            rows = [r["per_failure_type"][k] for k in KINDS] + [r["safe"]]
            cells = [" / ".join(_v(row[m]) for m in ("g_iou", "f_iou", "daf", "surface")) for row in rows]
            lines.append(f"| {model} | {frame} | " + " | ".join(cells) + " |")
    risk = (
        *RFB_COLUMNS[8:11],
        Column("flagged, failure clips", "intervals.failure.risk_flagged.value"),
        Column("flagged 95 % CI", "intervals.failure.risk_flagged", shown="interval"),
    )
    paired = {
        f"{a} − {b}, {frame}": compare_rfb(results[(frame, a)], results[(frame, b)], labels=(a, b)) for frame in FRAMES for a, b in PAIRS
    }
    lines += [
        "",
        "Risk detection (the reward on the anchor-frame imagination; all clips):",
        "",
        Table.of(
            {f"{model}, {frame}": results[(frame, model)] for frame in FRAMES for model in MODELS}, risk, "model, frame"
        ).to_markdown(),
        "",
        "Paired differences A − B on the same clips (`compare_rfb`; percentage points, failure clips; an interval that holds 0 is noise):",
        "",
        Table.of(paired, RFB_DIFFERENCE_COLUMNS, "A − B, frame").to_markdown(),
    ]
    lines += [
        "",
        f"{machine} The {len(results)} runs took {seconds:.0f} s.",
        "",
        *command_block(command),
    ]
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", type=Path, required=True, help="RFB pool (a dataset store with failure clips)")
    parser.add_argument("--runs", type=Path, required=True, help="folder for each <frame>/<model>/rfb.json")
    parser.add_argument("--doc", type=Path, required=True, help="Markdown file with the rfb-reference markers")
    parser.add_argument("--quiet", action="store_true")
    args = parser.parse_args(argv)
    load = load_average()
    store = DatasetStore.open(args.data)
    counts = Counter(e.get("failure", "none") for e in store.entries())
    print(f"pool {args.data}: {dict(counts)}")
    start = time.perf_counter()
    results = {}
    for frame in FRAMES:
        for model in MODELS:
            result = run_rfb(model, store, config=RFBConfig(frame=frame), progress=not args.quiet)
            write_outputs(result, {"model": model, "data": str(args.data), "rfb": result["config"]}, args.runs / frame / model)
            results[(frame, model)] = RFBResult.from_json(args.runs / frame / model / "rfb.json").to_dict()
            print(f"{frame:>6} {model:<18} G-IoU {_ci(result['intervals']['failure']['g_iou'])}")
    seconds = time.perf_counter() - start
    block = tables(results, str(args.data), command_line(__file__, argv), machine_line(load), seconds)
    write_report(args.doc, splice(args.doc.read_text(encoding="utf-8"), MARKERS, "\n" + "\n".join(block) + "\n", str(args.doc)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
