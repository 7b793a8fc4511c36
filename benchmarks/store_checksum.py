"""Cost of the sha256 check every ``DatasetStore.load`` makes, on a procedural dataset.

Generates a dataset (``adr1 generate``'s code path) in a temporary folder, then times, over
all its items: hashing the files alone, ``DatasetStore.load`` (confinement + sha256 + read +
validation, what every stage calls) and ``load_scenario`` on the bare path (read + validation,
what ``load`` did before it checked the sha256). Writes ``docs/benchmarks/store_checksum.md``.

    python benchmarks/store_checksum.py --preset tiny --logs 2 --repeats 9 --out docs/benchmarks/store_checksum.md
"""

from __future__ import annotations

import argparse
import hashlib
import sys
import tempfile
from pathlib import Path

from adr1.data.clip_io import load_scenario
from adr1.data.store import DatasetStore
from adr1.world.generate import generate
from adr1.world.simulate import WorldConfig
from report import command_line, load_average, machine_line, report_text, write_report
from timing import median_times


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--preset", default="tiny")
    parser.add_argument("--logs", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--out", default="docs/benchmarks/store_checksum.md")
    args = parser.parse_args(argv)
    load_before = load_average()
    with tempfile.TemporaryDirectory() as tmp:
        generate(Path(tmp) / "ds", args.preset, logs=args.logs, seed=0, workers=1, progress=False)
        store = DatasetStore.open(Path(tmp) / "ds")
        ids = [e["id"] for e in store.entries()]
        paths = [store.path_of(i) for i in ids]
        size = sum(p.stat().st_size for p in paths) / len(paths)
        # item by item, the three take turns, so a change of load on the machine hits them alike
        per_item = [
            median_times(
                [
                    lambda p=p: hashlib.sha256(p.read_bytes()).hexdigest(),
                    lambda i=i: store.load(i),
                    lambda p=p: load_scenario(p),
                ],
                args.repeats,
            )
            for i, p in zip(ids, paths)
        ]
        hash_s, load_s, bare_s = (sum(t[k] for t in per_item) for k in range(3))
    n = len(ids)
    body = [
        f"{n} scenario files of the `{args.preset}` preset ({args.logs} logs of {WorldConfig().duration:g} s, stride 2),"
        f" {size / 1024:.0f} KiB each on average; per item the median of {args.repeats} timings (after a warm-up, so the",
        "file is in the page cache), summed over the items; one process.",
        "",
        "| what | ms per item |",
        "|---|---|",
        f"| sha256 of the file alone | {1000 * hash_s / n:.2f} |",
        f"| `load_scenario(path)`: read and validate, no check | {1000 * bare_s / n:.2f} |",
        f"| `DatasetStore.load(id)`: confined path, sha256 checked, read and validate | {1000 * load_s / n:.2f} |",
        "",
        f"The check adds {100 * (load_s - bare_s) / bare_s:.1f} % to a load (the hash alone is {100 * hash_s / bare_s:.1f} % of a"
        " bare load). Every load checks its file; there is no per-process cache of checked files.",
    ]
    text = report_text("Checksum on every load", body, machine_line(load_before), command_line(__file__, argv))
    print(text)
    write_report(args.out, text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
