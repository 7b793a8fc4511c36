"""Speed of ``adr1 import-occ3d`` per clip, against reading one Occ3D labels file, in one process.

A temporary Occ3D root holds two synthetic scenes of 14 samples built from the real frame in
``../shared`` (a static world seen from a moving ego, 8 m/s, turning at 0.1 rad/s): one with
yaw-only poses (the planar warp) and one with 0.3 degrees of roll and pitch (the general 3D
warp, as real nuScenes poses need). Timings are medians of ``--repeats`` runs after one
warm-up: reading one ``labels.npz`` (the baseline), cutting one window (``window_clip``: ten
warps, conversion, DBSCAN instances, ego, route) on the ``occ3d`` and ``tiny`` presets, and a
whole single-worker import of the tilted scene per stored clip (reading, cutting, compressing
and writing). Run
from the repository root:

    python benchmarks/occ3d_import_speed.py --out docs/benchmarks/occ3d_import.md
"""

from __future__ import annotations

import argparse
import math
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from adr1.occ3d.frame import load_occ3d_labels
from adr1.occ3d.layout import Occ3DScene, chain_samples, read_annotations, synthetic_token, write_annotations, write_labels
from adr1.occ3d.reader import ImportConfig, import_occ3d, load_scene_frames, window_clip
from adr1.occupancy import FREE, OCC3D, grid_preset, invert_transform, matrix_from_quaternion, warp_volume
from report import command_line, load_average, machine_line, report_text, write_report
from timing import median_time

SAMPLE = Path(__file__).resolve().parents[1].parent / "shared/data/occ3d-nuscenes-sample/29796060110c4163b07f06eff4af0753/labels.npz"
SAMPLES = 14
TRAINVAL_SAMPLES, TRAINVAL_SCENES = 28130 + 6019, 850


def quaternion(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """Unit quaternion (w, x, y, z) of the rotation yaw about z, then pitch about y, then roll about x."""
    cr, sr, cp, sp, cy, sy = (f(0.5 * a) for a in (roll, pitch, yaw) for f in (math.cos, math.sin))
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)


def write_scene(root: Path, name: str, tilt: float) -> Occ3DScene:
    world = load_occ3d_labels(SAMPLE)
    tokens, poses = [synthetic_token(name, k) for k in range(SAMPLES)], []
    for k, token in enumerate(tokens):
        t, yaw = 0.5 * (k - 3), 0.05 * (k - 3)
        pose = ((8.0 * t, 0.4 * t * t, 0.0), quaternion(tilt * math.sin(k), tilt * math.cos(k), yaw))
        ego_to_world = matrix_from_quaternion(*pose)
        frame = [warp_volume(v, OCC3D, ego_to_world, fill)[0] for v, fill in zip(world, (FREE, False, False))]
        write_labels(root / "gts" / name / token / "labels.npz", *frame)
        poses.append(pose)
    return Occ3DScene(name, "train", chain_samples(name, tokens, [1_533_151_603_547_590 + 500_000 * k for k in range(SAMPLES)], poses))


def run(repeats: int) -> tuple[list[str], list[str]]:
    tmp = Path(tempfile.mkdtemp(prefix="occ3d-bench-"))
    try:
        root = tmp / "occ3d"
        write_annotations(root, [write_scene(root, "scene-planar", 0.0), write_scene(root, "scene-tilted", math.radians(0.3))])
        index = read_annotations(root)
        first = index.labels_path(index.scenes["scene-planar"].samples[0])
        load = median_time(lambda: load_occ3d_labels(first), repeats)
        rows = [f"| read one labels.npz (baseline) | {load:.3f} | 1.0x |"]
        for name in ("scene-planar", "scene-tilted"):
            scene = index.scenes[name]
            frames = load_scene_frames([index.labels_path(s) for s in scene.samples])
            world = np.stack([s.world_from_ego for s in scene.samples])
            stamps = np.array([s.timestamp_us for s in scene.samples])
            planar = all(np.allclose((invert_transform(world[k]) @ world[3])[2, :3], [0, 0, 1], atol=1e-9) for k in range(10))
            for preset in ("occ3d", "tiny"):
                config = ImportConfig(preset=preset)
                cut = median_time(lambda: window_clip(name, 3, frames, world, stamps, grid_preset(preset), config), repeats)
                label = f"cut one window, {'yaw-only' if planar else 'tilted'} poses, {preset} preset"
                rows.append(f"| {label} | {cut:.3f} | {cut / load:.1f}x |")
        whole = []
        for i in range(max(1, repeats // 3)):
            out = tmp / f"store{i}"
            start = time.perf_counter()
            summary = import_occ3d(root, out, ImportConfig(scenes=("scene-tilted",)), workers=1, progress=False)
            whole.append((time.perf_counter() - start) / summary["new_clips"])
            shutil.rmtree(out)
        per_clip = statistics.median(whole)
        rows.append(
            f"| whole import per clip, tilted poses, occ3d preset, one worker (read + cut + write) | {per_clip:.3f}"
            f" | {per_clip / load:.1f}x |"
        )
        windows = TRAINVAL_SAMPLES - TRAINVAL_SCENES * 9
        notes = [
            f"Occ3D-nuScenes trainval has {TRAINVAL_SAMPLES} samples in {TRAINVAL_SCENES} scenes, about {windows} windows at"
            f" stride 1: at {per_clip:.2f} s a clip that is about {windows * per_clip / 3600:.1f} h for one worker"
            f" ({windows * per_clip / 3600 / 2:.1f} h with two workers on two cores).",
            "Seconds depend on what else the machine runs (see the load average below; on this shared two-core machine"
            " they varied by up to 2.5x between runs); the ratios move less.",
        ]
        return rows, notes
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--out", type=Path, default=None, help="write the Markdown report here")
    args = parser.parse_args()
    if not SAMPLE.is_file():
        print(f"the real Occ3D frame is not at {SAMPLE}", file=sys.stderr)
        return 1
    load_before = load_average()
    rows, notes = run(args.repeats)
    body = [
        f"Per-clip cost of `adr1 import-occ3d` on synthetic {SAMPLES}-sample scenes built from the real Occ3D frame, one process,"
        f" medians of {args.repeats} runs after a warm-up; ratios are against reading one labels file in the same process.",
        "",
        "| step | seconds | vs reading one frame |",
        "|---|---|---|",
        *rows,
        "",
        "Notes:",
        "",
        *[f"- {n}" for n in notes],
    ]
    report = report_text("Occ3D import speed", body, machine_line(load_before), command_line(__file__))
    print(report)
    if args.out is not None:
        write_report(args.out, report)
    return 0


if __name__ == "__main__":
    sys.exit(main())
