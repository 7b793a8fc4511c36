"""Speed of :func:`adr1.occupancy.warp_volume` against ``scipy.ndimage.map_coordinates(order=0)``.

Both resample the same random semantic volume with the same rigid transform (a few degrees
of yaw and a metre or two of translation) on the OCC3D and TINY grids, in one process; each
timing is the median of ``--repeats`` runs after one warm-up. The outputs must agree on at
least 99.9 % of voxels. Run from the repository root:

    python benchmarks/warp_speed.py --out docs/benchmarks/warp.md
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import scipy
from scipy import ndimage

from adr1.occupancy import FREE, OCC3D, TINY, GridSpec, pose_to_matrix, warp_volume
from report import command_line, load_average, machine_line, report_text, write_report
from timing import median_time

MIN_AGREEMENT = 0.999


def source_coordinates(grid: GridSpec, transform: np.ndarray) -> np.ndarray:
    """float64[3, X, Y, Z]: continuous input index (voxel centres at integers) of each output centre."""
    c = np.meshgrid(grid.centers(0), grid.centers(1), grid.centers(2), indexing="ij")
    return np.stack(
        [
            (transform[a, 0] * c[0] + transform[a, 1] * c[1] + transform[a, 2] * c[2] + transform[a, 3] - grid.range_min[a]) / grid.voxel[a]
            - 0.5
            for a in range(3)
        ]
    )


def map_coordinates_warp(volume: np.ndarray, grid: GridSpec, transform: np.ndarray, mode: str = "grid-constant") -> np.ndarray:
    """The same warp with SciPy: nearest-neighbour sampling, ``FREE`` outside the grid."""
    return ndimage.map_coordinates(volume, source_coordinates(grid, transform), order=0, mode=mode, cval=FREE)


def run(repeats: int, seed: int) -> tuple[list[str], list[str], bool]:
    """Table rows, notes, and whether every agreement check passed."""
    transform = pose_to_matrix(1.6, -0.9, np.deg2rad(4.0))
    rows, notes, ok = [], [], True
    for grid in (OCC3D, TINY):
        volume = np.random.default_rng(seed).integers(0, 18, size=grid.shape, dtype=np.uint8)
        coords = source_coordinates(grid, transform)
        planar, valid = warp_volume(volume, grid, transform, FREE)
        general, _ = warp_volume(volume, grid, transform, FREE, method="general")
        reference = map_coordinates_warp(volume, grid, transform)
        agree_planar = float((planar == reference).mean())
        agree_general = float((general == reference).mean())
        ok &= min(agree_planar, agree_general) >= MIN_AGREEMENT
        t_planar = 1e3 * median_time(lambda: warp_volume(volume, grid, transform, FREE), repeats)
        t_general = 1e3 * median_time(lambda: warp_volume(volume, grid, transform, FREE, method="general"), repeats)
        t_scipy = 1e3 * median_time(lambda: ndimage.map_coordinates(volume, coords, order=0, mode="grid-constant", cval=FREE), repeats)
        t_scipy_all = 1e3 * median_time(lambda: map_coordinates_warp(volume, grid, transform), repeats)
        rows.append(
            f"| {grid.name} {'x'.join(map(str, grid.shape))} | {t_planar:.2f} | {t_general:.2f} | {t_scipy:.2f} | {t_scipy_all:.2f}"
            f" | {t_scipy_all / t_planar:.1f}x | {t_scipy_all / t_general:.1f}x"
            f" | {100 * agree_planar:.3f} % / {100 * agree_general:.3f} % | {100 * (1 - valid.mean()):.2f} % |"
        )
        constant = map_coordinates_warp(volume, grid, transform, mode="constant")
        differ = planar != constant
        band = np.zeros(grid.shape, dtype=bool)
        for a, n in enumerate(grid.shape):
            band |= ((coords[a] >= -0.5) & (coords[a] < 0)) | ((coords[a] > n - 1) & (coords[a] < n - 0.5))
        notes.append(
            f"- {grid.name}: with `mode='constant'` instead of `'grid-constant'` SciPy agrees on only"
            f" {100 * float((~differ).mean()):.2f} % of voxels; {int((differ & band).sum())} of the"
            f" {int(differ.sum())} differing voxels have their source inside the grid but beyond the outermost"
            " voxel centre (continuous index in [-0.5, 0) or (n-1, n-0.5)), where that mode returns `cval`"
            + (
                f"; the whole bottom level is lost because its z index rounds to {coords[2, 0, 0, 0]:.1e}."
                if differ[:, :, 0].mean() > 0.5
                else "."
            )
        )
    return rows, notes, ok


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=20, help="timed runs per measurement (median reported)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the random semantic volume")
    parser.add_argument("--out", type=Path, default=None, help="write the table and the command to this markdown file")
    args = parser.parse_args(argv)

    load_before = load_average()
    rows, notes, ok = run(args.repeats, args.seed)
    table = "\n".join(
        [
            "| grid | warp_volume planar (ms) | warp_volume general (ms) | map_coordinates, coords given (ms)"
            " | map_coordinates incl. coords (ms) | speed-up planar | speed-up general | agreement planar / general | outside input |",
            "|---|---|---|---|---|---|---|---|---|",
            *rows,
        ]
    )
    print(table)
    print("\n".join(notes))
    if args.out is not None:
        body = [
            "`warp_volume` (nearest-label `O'(v') = O(T v')`) against `scipy.ndimage.map_coordinates(order=0,"
            " mode='grid-constant', cval=17)` on a random uint8 semantic volume, transform: yaw 4 deg,"
            " translation (1.6, -0.9, 0) m. Median of"
            f" {args.repeats} runs after one warm-up, one process. Speed-ups are against map_coordinates"
            " including the computation of its source coordinates (what a caller has to do). Agreement is"
            " over all voxels, fill included.",
            "",
            table,
            "",
            "Notes:",
            "",
            *notes,
        ]
        write_report(
            args.out,
            report_text("Rigid warp speed", body, machine_line(load_before, {"SciPy": scipy.__version__}), command_line(__file__, argv)),
        )
    if not ok:
        print(f"FAILED: warp_volume and map_coordinates agree on fewer than {100 * MIN_AGREEMENT} % of voxels", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
