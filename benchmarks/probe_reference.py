"""The command probe of the reference rows: what impartial models score on path clearing, world change and the ego.

Runs :func:`adr1.benchmark.optimism.command_probe` for copy-last (anchor frame and ego-centred),
warp-last (ego-centred), constant velocity and the oracle (anchor frame) on the failure/original
pairs of an RFB pool (``adr1 synthesize ... --out CF``, then ``CF/rfb``), keeps each result as
``--runs/<model>-<frame>/probe.json`` and writes the table into the block between the
``probe-reference`` markers of ``--doc``. None of them reacts to the command, so their world
change is the floor the conversion alone leaves and their ego numbers are what a model that
stamps the commanded ego gets. Run from the repository root:

    python benchmarks/probe_reference.py --data runs/demo/counterfactual/rfb --runs runs/probe_reference --doc docs/benchmark.md
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

from adr1.benchmark.report import write_probe
from adr1.benchmark.runner import run_probe
from adr1.data import DatasetStore
from adr1.table import interval_text
from adr1.world_model import load_world_model
from report import command_block, command_line, load_average, machine_line, splice, write_report

ROWS = (("copy-last", "anchor"), ("copy-last", "ego"), ("warp-last", "ego"), ("constant-velocity", "anchor"), ("oracle", "anchor"))
MARKERS = ("<!-- probe-reference:start -->", "<!-- probe-reference:end -->")
COLUMNS: tuple[tuple[str, str, float, int], ...] = (
    ("path clearing %", "path_clearing", 100.0, 1),
    ("world change %", "world_change", 100.0, 3),
    ("in V_crit %", "world_change_critical", 100.0, 3),
    ("ego IoU % (unsafe)", "ego_iou", 100.0, 1),
    ("ego IoU % (logged)", "ego_iou_logged", 100.0, 1),
    ("centroid m (unsafe)", "ego_centroid_error_m", 1.0, 2),
    ("centroid m (logged)", "ego_centroid_error_m_logged", 1.0, 2),
)
"""Header, probe key, scale and decimals of each column (the value with its ``<key>_ci`` interval)."""


def cell(probe: dict[str, Any], key: str, scale: float, digits: int) -> str:
    """``value [low, high]`` of one probe number, ``n/a`` without one."""
    value = probe[key]
    return "n/a" if value is None else f"{scale * value:.{digits}f} {interval_text(probe[f'{key}_ci'], scale, digits)}"


def tables(results: dict[tuple[str, str], dict[str, Any]], pool: str, command: str, machine: str, seconds: float) -> list[str]:
    """The Markdown block."""
    first = next(iter(results.values()))
    kinds = ", ".join(f"{row['pairs']} {kind}" for kind, row in first["per_failure_type"].items())
    lines = [
        f"Pool `{pool}`: {first['pairs']} failure/original pairs ({kinds}) from {first['logs']} logs. Anchor frame; "
        "brackets: 95 % log-bootstrap interval (2000 resamples of the logs).",
        "",
        "| model | frame | " + " | ".join(c[0] for c in COLUMNS) + " | frames without ego |",
        "|---|---|" + "---|" * (len(COLUMNS) + 1),
    ]
    for (model, frame), probe in results.items():
        missing = f"{probe['ego_missing_frames']} / {probe['ego_missing_frames_logged']} of {probe['ego_frames']}"
        lines.append(f"| {model} | {frame} | " + " | ".join(cell(probe, *c[1:]) for c in COLUMNS) + f" | {missing} |")
    return [
        *lines,
        "",
        f"{machine} The {len(results)} runs took {seconds:.0f} s.",
        "",
        *command_block(command),
    ]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", type=Path, required=True, help="RFB pool (a dataset store with failure clips and their originals)")
    parser.add_argument("--runs", type=Path, required=True, help="folder for each <model>-<frame>/probe.json")
    parser.add_argument("--doc", type=Path, required=True, help="Markdown file with the probe-reference markers")
    parser.add_argument("--quiet", action="store_true")
    args = parser.parse_args(argv)
    load = load_average()
    store = DatasetStore.open(args.data)
    start = time.perf_counter()
    results = {}
    for name, frame in ROWS:
        model = load_world_model(name, data=store, frame=frame)
        probe = run_probe(model, store, progress=not args.quiet)
        write_probe(probe, args.runs / f"{name}-{frame}")
        results[(name, frame)] = probe
        print(f"{name:<18} {frame:<6} world change {cell(probe, 'world_change', 100.0, 3)} %  ego IoU {cell(probe, 'ego_iou', 100.0, 1)} %")
    seconds = time.perf_counter() - start
    block = tables(results, str(args.data), command_line(__file__, argv), machine_line(load), seconds)
    write_report(args.doc, splice(args.doc.read_text(encoding="utf-8"), MARKERS, "\n" + "\n".join(block) + "\n", str(args.doc)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
