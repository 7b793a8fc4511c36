"""Speed of the procedural world: windows generated per second at both presets, by step.

Simulates logs and cuts, renders and writes all their windows in one process, timing each
step, for the ``tiny`` and ``occ3d`` presets on the same logs. Writes
``docs/benchmarks/generate.md``.

    python benchmarks/generate_speed.py --logs 4 --out docs/benchmarks/generate.md
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from contextlib import suppress
from pathlib import Path

import shapely

from adr1.data.store import write_item
from adr1.occupancy import grid_preset
from adr1.world.clips import anchor_keyframes, cut_scenario, lane_polygons
from adr1.world.generate import log_name
from adr1.world.simulate import ExpertFailure, WorldConfig, simulate_log
from report import command_line, load_average, machine_line, report_text, write_report


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--logs", type=int, default=4)
    parser.add_argument("--stride", type=int, default=2)
    parser.add_argument("--out", default="docs/benchmarks/generate.md")
    args = parser.parse_args(argv)
    load_before = load_average()
    logs, seed = [], 0
    t0 = time.perf_counter()
    while len(logs) < args.logs:
        with suppress(ExpertFailure):
            logs.append(simulate_log(seed, WorldConfig()))
        seed += 1
    sim_s = time.perf_counter() - t0
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for preset in ("tiny", "occ3d"):
            grid = grid_preset(preset)
            render_s = write_s = 0.0
            n = 0
            for i, log in enumerate(logs):
                t = time.perf_counter()
                lanes = lane_polygons(log)
                tree = shapely.STRtree([p.polygon for p in log.scenery.prisms])
                scenarios = [cut_scenario(log, log_name(0, i), a, grid, lanes, tree) for a in anchor_keyframes(log, args.stride)]
                render_s += time.perf_counter() - t
                t = time.perf_counter()
                for sc in scenarios:
                    write_item(Path(tmp) / preset, grid, sc, "train")
                write_s += time.perf_counter() - t
                n += len(scenarios)
            total = sim_s + render_s + write_s
            rows.append((preset, n, n / total, 100 * sim_s / total, 100 * render_s / total, 100 * write_s / total))
    body = [
        f"Measured in one process (one core), on the same {args.logs} logs of 20 s for both presets;",
        f"simulation ({sim_s:.1f} s for all logs) is shared by both presets and counted in each row.",
        "`adr1 generate` runs one log per worker process, so with W cores expect about W times the rate.",
        "",
        "| preset | windows | windows / s (one core) | simulate % | render % | write % |",
        "|---|---|---|---|---|---|",
        *[f"| {p} | {n} | {r:.2f} | {a:.0f} | {b:.0f} | {c:.0f} |" for p, n, r, a, b, c in rows],
    ]
    text = report_text("Procedural generation speed", body, machine_line(load_before), command_line(__file__, argv))
    print(text)
    write_report(args.out, text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
