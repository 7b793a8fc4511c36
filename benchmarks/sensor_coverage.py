"""How much of a procedural frame does the sensor model see, against the real Occ3D-nuScenes frame, and at what cost?

Generates ``--logs`` procedural logs at the ``occ3d`` and ``tiny`` presets, casts the nuScenes
rig (:mod:`adr1.occupancy.visibility`) through every clip, and compares the current frames'
lidar and camera masks (the anchor frame is the current ego frame, as in Occ3D) with the real
frame's ``mask_lidar`` / ``mask_camera`` in ``../shared/data``: share of all voxels, share of
the occupied voxels, share of the free voxels, and the lidar share per height band. Times
:func:`~adr1.occupancy.visibility.clip_visibility` per frame on both grids. Writes the
"Sensor coverage" section of ``docs/realism.md`` (the rest of that page is
``benchmarks/realism.py``'s, which keeps this section when it rewrites the page).

    python benchmarks/sensor_coverage.py --logs 2 --seed 0 --out docs
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from adr1.data import DatasetStore
from adr1.occ3d.frame import load_occ3d_labels
from adr1.occupancy import FREE
from adr1.occupancy.visibility import SensorRig, clip_visibility
from adr1.world.generate import generate
from report import ROOT, command_line, load_average, machine_line, marked, splice, write_report

REAL_FRAME = ROOT.parent / "shared" / "data" / "occ3d-nuscenes-sample" / "29796060110c4163b07f06eff4af0753" / "labels.npz"
MARKERS = ("<!-- sensor-coverage:begin -->", "<!-- sensor-coverage:end -->")
BANDS = ((0, 1), (1, 4), (4, 9), (9, 16))
"""z index bands of the Occ3D grid: the ground layer, 0.4-1.8 m below the sensors, around the sensors' height, above."""


def kept_section(page: Path) -> str:
    """This script's marked section of an existing ``page`` (after a blank line), or "" where it has none."""
    block = marked(page.read_text(encoding="utf-8"), MARKERS) if page.exists() else None
    return "" if block is None else f"\n{MARKERS[0]}{block}{MARKERS[1]}\n"


def coverage(semantics: np.ndarray, lidar: np.ndarray, camera: np.ndarray) -> dict[str, float]:
    """Percentages of one frame: visible voxels, their share of occupied and of free voxels, and lidar per z band."""
    occupied = semantics != FREE
    row = {
        "lidar": 100 * lidar.mean(),
        "camera": 100 * camera.mean(),
        "occupied": 100 * occupied.mean(),
        "lidar_occupied": 100 * (lidar & occupied).sum() / max(occupied.sum(), 1),
        "camera_occupied": 100 * (camera & occupied).sum() / max(occupied.sum(), 1),
        "lidar_free": 100 * (lidar & ~occupied).sum() / max((~occupied).sum(), 1),
        "camera_free": 100 * (camera & ~occupied).sum() / max((~occupied).sum(), 1),
        "camera_outside_lidar": 100 * (camera & ~lidar).mean(),
    }
    for lo, hi in BANDS:
        row[f"lidar_z{lo}"] = 100 * lidar[:, :, lo:hi].mean()
    return row


def _mean(rows: list[dict[str, float]]) -> dict[str, float]:
    return {k: float(np.mean([r[k] for r in rows])) for k in rows[0]}


def _table(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    return "\n".join([*lines, *("| " + " | ".join(r) + " |" for r in rows)])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--logs", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=str(ROOT / "docs"))
    parser.add_argument("--real", default=str(REAL_FRAME), help="the real Occ3D-nuScenes labels.npz")
    args = parser.parse_args(argv)
    load_before = load_average()
    real_sem, real_lidar, real_camera = load_occ3d_labels(args.real)
    real = coverage(real_sem, real_lidar, real_camera)
    stats: dict[str, list[dict[str, float]]] = {"clip": [], "frame": []}
    ms_per_frame: dict[str, list[float]] = {"occ3d": [], "tiny": []}
    frames = 0
    with tempfile.TemporaryDirectory() as tmp:
        for preset in ("occ3d", "tiny"):
            generate(Path(tmp) / preset, preset, logs=args.logs, seed=args.seed, workers=1, stride=8, test_stride=8, progress=False)
            store = DatasetStore.open(Path(tmp) / preset)
            for entry in store.entries():
                clip = store.load_clip(entry["id"])
                start = time.perf_counter()
                lidar, camera = clip_visibility(clip.semantics, clip.ego, clip.ego_poses, clip.grid)
                ms_per_frame[preset].append(1000 * (time.perf_counter() - start) / clip.num_frames)
                if preset != "occ3d":
                    continue
                k = clip.history - 1
                frames += 1
                stats["clip"].append(coverage(clip.semantics[k], lidar[k], camera[k]))
                own_lidar, own_camera = clip_visibility(clip.semantics, clip.ego, clip.ego_poses, clip.grid, SensorRig(lidar_poses="frame"))
                stats["frame"].append(coverage(clip.semantics[k], own_lidar[k], own_camera[k]))
    ours = {mode: _mean(rows) for mode, rows in stats.items()}
    names = [
        ("lidar", "lidar-visible, % of all voxels"),
        ("camera", "camera-visible, % of all voxels"),
        ("occupied", "occupied, % of all voxels"),
        ("lidar_occupied", "lidar-visible, % of occupied voxels"),
        ("camera_occupied", "camera-visible, % of occupied voxels"),
        ("lidar_free", "lidar-visible, % of free voxels"),
        ("camera_free", "camera-visible, % of free voxels"),
        ("camera_outside_lidar", "camera- but not lidar-visible, % of all voxels"),
        *((f"lidar_z{lo}", f"lidar-visible at z{lo}..z{hi - 1}, % of the band") for lo, hi in BANDS),
    ]
    rows = [[label, f"{real[key]:.1f}", f"{ours['clip'][key]:.1f}", f"{ours['frame'][key]:.1f}"] for key, label in names]
    grid_names = {"occ3d": "occ3d (200x200x16, 0.4 m)", "tiny": "tiny (100x100x8, 0.8 m)"}
    time_rows = [[grid_names[p], str(len(v)), f"{statistics.median(v):.0f}", f"{max(v):.0f}"] for p, v in ms_per_frame.items()]
    section = f"""
## Sensor coverage

The sensor model (`adr1.occupancy.visibility`, the nuScenes rig: a 32-beam roof lidar and six
cameras; see its docstring for the rules and approximations) gives the `mask_lidar` /
`mask_camera` that `adr1 export-occ3d` writes for procedural clips. Its masks for the current
frames of {frames} procedural clips ({args.logs} logs at the `occ3d` preset), against the real frame's.
"clip": each frame's lidar mask is the union of the sweeps from every pose of its clip (history
and future, 5 s; Occ3D aggregates 21 keyframes, 10 s), the default; "frame": its own sweep only.

{_table(["", "real frame", "procedural, clip sweeps", "procedural, own sweep"], rows)}

Where they differ, and why: the real frame marks only {real["lidar_free"]:.1f} % of its free voxels
lidar-visible, nearly all of them around the sensors' height (z4..z8); its occupied voxels are the
points of the aggregated lidar sweeps, so nearly all of them are visible. The procedural world is
solid (buildings, trees and cars are filled volumes, not lidar returns), so a smaller share of its
occupied voxels can be seen, while the model marks every free voxel a beam crosses on the way to
an echo. The road layer (z0) is seen less: with 32 beams 1.33 deg apart, many road voxels beyond
~10 m lie on no beam of a sweep, and the clip's 10 poses over 5 s fill fewer of those gaps than
Occ3D's 21 keyframes (and their sweeps between) over 10 s. In the real frame every camera-visible
voxel is lidar-visible; the model keeps that rule.

Cost of `clip_visibility` (all frames of a clip, lidar and cameras), ms per frame, NumPy on one core:

{_table(["grid", "clips", "median ms/frame", "max ms/frame"], time_rows)}

{machine_line(load_before)}

Command (from the repository root):

```
{command_line(__file__, argv)}
```
"""
    print(section)
    page = Path(args.out) / "realism.md"
    old = page.read_text(encoding="utf-8") if page.exists() else "# Realism of the procedural world\n"
    if marked(old, MARKERS) is None:
        old = f"{old.rstrip()}\n\n{MARKERS[0]}{MARKERS[1]}\n"
    write_report(page, splice(old, MARKERS, section, str(page)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
