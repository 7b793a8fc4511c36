"""What the Scenario fields of an Occ3D import look like on the real frame in ``../shared``.

Part 1, the real frame alone: its driveable_surface voxels and columns, the drivable columns
after hole filling (by what fills them), the polygon (area against the column count, parts,
holes, vertices, time to polygonise, median of ``--repeats``), whether the ego's footprint at
the origin lies inside, and the static-object boxes.

Part 2, a scene: the real frame as a static world seen from an ego driving straight along +x
(the real road's direction) at 2 m/s for 14 keyframes (never reaching the car parked 22 m
ahead in its lane), imported on the occ3d preset; per scenario window, the drivable area of
the anchor frame alone and of the whole window, whether the expert's ego corners stay inside
it, and the PDM score of the expert and of constant velocity; and the seconds to cut one window
as a clip and as a scenario (median of ``--repeats``). Run from the repository root:

    python benchmarks/occ3d_scenarios.py --out docs/benchmarks/occ3d_scenarios.md
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np
import shapely

from adr1.data import DatasetStore
from adr1.occ3d.frame import load_occ3d_labels
from adr1.occ3d.layout import Occ3DScene, chain_samples, read_annotations, synthetic_token, write_annotations, write_labels, yaw_quaternion
from adr1.occ3d.reader import ImportConfig, import_occ3d, load_scene_frames, window_clip, window_scenario
from adr1.occ3d.scenarios import ON_ROAD, columns_geometry, drivable_columns, frame_drivable, static_objects
from adr1.occupancy import FREE, NAVSIM_EGO, OCC3D, pose_to_matrix, warp_volume
from adr1.occupancy.classes import CLASS_NAMES, DYNAMIC
from adr1.planning.evaluate import evaluate
from report import command_line, load_average, machine_line, report_text, write_report
from timing import median_time, median_times

SHARED = Path(os.environ.get("ADR1_SHARED") or Path(__file__).resolve().parents[1].parent / "shared")
"""``../shared`` beside the project, or ``$ADR1_SHARED`` (as the tests read it)."""
SAMPLE = SHARED / "data/occ3d-nuscenes-sample/29796060110c4163b07f06eff4af0753/labels.npz"
SAMPLES, STEP_M = 14, 1.0
CELL_M2 = OCC3D.voxel[0] * OCC3D.voxel[1]


def frame_rows(repeats: int) -> list[str]:
    semantics = load_occ3d_labels(SAMPLE)[0]
    road = (semantics == 11).any(axis=2)
    mask = drivable_columns(semantics)
    filled = mask & ~road
    dynamic = np.isin(semantics, list(DYNAMIC)).any(axis=2)
    all_free = (semantics == FREE).all(axis=2)
    on_road = ON_ROAD[semantics].all(axis=2)
    geometry = columns_geometry(mask, OCC3D)
    polygons = list(getattr(geometry, "geoms", [geometry]))
    seconds = median_time(lambda: frame_drivable(semantics, OCC3D), repeats)
    corners = NAVSIM_EGO.footprint_corners(np.zeros((1, 3)))[0]
    statics = static_objects(semantics, OCC3D)
    kinds = ", ".join(f"{CLASS_NAMES[c]} {n}" for c, n in zip(*np.unique(statics.cls, return_counts=True)))
    sizes = "; ".join(f"{length:.1f} x {width:.1f} m" for length, width in statics.size[:, :2])
    return [
        f"| driveable_surface voxels / columns | {int((semantics == 11).sum())} / {int(road.sum())} ({road.sum() * CELL_M2:.1f} m²) |",
        f"| drivable columns after filling enclosed holes | {int(mask.sum())} (+{int(filled.sum())}: {int((filled & dynamic).sum())}"
        f" under agents, {int((filled & all_free).sum())} all free, {int((filled & on_road & ~dynamic & ~all_free).sum())} cones or"
        " barriers) |",
        f"| polygon area / columns × 0.16 m² | {geometry.area:.2f} m² / {mask.sum() * CELL_M2:.2f} m² |",
        f"| polygon parts, holes, vertices | {len(polygons)}, {sum(len(p.interiors) for p in polygons)},"
        f" {len(shapely.get_coordinates(geometry))} |",
        f"| seconds to polygonise one frame (columns + holes + union) | {seconds:.3f} |",
        f"| ego footprint at the origin inside | {bool(shapely.contains_xy(geometry, corners[:, 0], corners[:, 1]).all())} |",
        f"| static objects | {len(statics)} ({kinds}; {sizes}) |",
    ]


def write_scene(root: Path) -> Occ3DScene:
    world = load_occ3d_labels(SAMPLE)
    name = "scene-real-static"
    tokens = [synthetic_token(name, k) for k in range(SAMPLES)]
    for k, token in enumerate(tokens):
        ego_to_world = pose_to_matrix(STEP_M * (k - 3), 0.0, 0.0)
        frame = [warp_volume(v, OCC3D, ego_to_world, fill)[0] for v, fill in zip(world, (FREE, False, False))]
        write_labels(root / "gts" / name / token / "labels.npz", *frame)
    poses = [((STEP_M * (k - 3), 0.0, 0.0), yaw_quaternion(0.0)) for k in range(SAMPLES)]
    return Occ3DScene(name, "val", chain_samples(name, tokens, [1_533_151_603_547_590 + 500_000 * k for k in range(SAMPLES)], poses))


def cut_times(root: Path, repeats: int) -> tuple[float, float, float]:
    """Median seconds to cut the scene's first window as a clip, as a scenario with every frame's drivable area cached, and without."""
    index = read_annotations(root)
    scene = next(iter(index.scenes.values()))
    frames = load_scene_frames([index.labels_path(s) for s in scene.samples])
    world = np.stack([s.world_from_ego for s in scene.samples])
    stamps = np.array([s.timestamp_us for s in scene.samples])
    args = (scene.name, 3, frames, world, stamps, OCC3D, ImportConfig())
    cached: dict[int, shapely.Geometry] = {}
    window_scenario(*args, None, cached)
    clip, with_cache, without = median_times(
        [lambda: window_clip(*args), lambda: window_scenario(*args, None, dict(cached)), lambda: window_scenario(*args)], repeats
    )
    return clip, with_cache, without


def scene_rows(repeats: int) -> tuple[list[str], dict, tuple[float, float, float]]:
    tmp = Path(tempfile.mkdtemp(prefix="occ3d-scenarios-"))
    try:
        root = tmp / "occ3d"
        write_annotations(root, [write_scene(root)])
        summary = import_occ3d(root, tmp / "store", ImportConfig(), workers=1, progress=False)
        times = cut_times(root, repeats)
        store = DatasetStore.open(tmp / "store")
        rows_by_planner = {
            p: evaluate(p, store, tmp / p, "val-uncurated", progress=False, announce=lambda _: None)["per_scenario"]
            for p in ("expert", "constant-velocity")
        }
        rows = []
        for entry in store.entries():
            if entry["kind"] != "scenario":
                rows.append(f"| {entry['id']} | clip (scene ends before t + 4 s) | | | | |")
                continue
            scenario = store.load_scenario(entry["id"])
            anchor_only = frame_drivable(load_occ3d_labels(root / "gts" / entry["log"] / entry["tokens"][3] / "labels.npz")[0], OCC3D)
            corners = NAVSIM_EGO.footprint_corners(scenario.expert_trajectory.astype(np.float64))
            inside = bool(shapely.contains_xy(scenario.drivable, corners[..., 0], corners[..., 1]).all())
            ex, cv = rows_by_planner["expert"][entry["id"]], rows_by_planner["constant-velocity"][entry["id"]]
            rows.append(
                f"| {entry['id']} | {anchor_only.area:.0f} → {scenario.drivable.area:.0f} m² | {inside} |"
                f" {len(np.unique(scenario.agent_futures.id))} agents, {len(scenario.static_objects)} static |"
                f" {ex['pdms']:.3f} (NC {ex['nc']:.1f}, DAC {ex['dac']:.0f}, TTC {ex['ttc']:.0f}, EP {ex['ep']:.2f}) |"
                f" {cv['pdms']:.3f} |"
            )
        return rows, summary, times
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
    frame = frame_rows(args.repeats)
    scene, summary, (clip_s, cached_s, uncached_s) = scene_rows(args.repeats)
    body = [
        "## The real frame alone",
        "",
        "| quantity | value |",
        "|---|---|",
        *frame,
        "",
        f"## A scene: the real frame as a static world, ego at {STEP_M / 0.5:.0f} m/s along +x, {SAMPLES} keyframes",
        "",
        f"Imported with the default settings (occ3d preset, H = 4, F = 6, stride 1): {summary['windows']} windows,"
        f" {summary['new_scenarios']} scenarios, {summary['windows_without_scenario']} clips,"
        f" {summary['new_scenarios_expert_off_drivable']} scenarios with an expert pose off the drivable area.",
        "",
        "| window | drivable area: anchor frame → window | expert corners inside | agents | expert PDMS | constant velocity PDMS |",
        "|---|---|---|---|---|---|",
        *scene,
        "",
        "The world is static (the parked cars and the bus of the real frame stand still), so constant velocity drives"
        " like the expert here; the rows check that the map, objects and expert of real labels score as they should."
        " EP is below 1 because EP's reference, the rule-based planner at the default 13.9 m/s speed limit, drives"
        " further in 4 s than this slow ego.",
        "",
        f"Cutting one window (occ3d preset, medians of {args.repeats}): as a clip {clip_s:.3f} s; as a scenario"
        f" {cached_s:.3f} s with every frame's drivable area already made (as an import shares them between a scene's"
        f" windows), {uncached_s:.3f} s making the window's 12 of them.",
    ]
    report = report_text("Occ3D scenarios on the real frame", body, machine_line(load_before), command_line(__file__))
    print(report)
    if args.out is not None:
        write_report(args.out, report)
    return 0


if __name__ == "__main__":
    sys.exit(main())
