"""Speed of :func:`adr1.reward.compute_rewards` against the full-grid :func:`adr1.reward.reference_rewards`.

For each grid preset (OCC3D, TINY) one procedural log is generated (``adr1.world.generate``),
its scenario with the most dynamic agents near the ego is taken, and G = 64 trajectories are
fanned out from the expert's first F = 6 poses: 8 longitudinal scales of the expert's path
(0.4x .. 1.6x) times 8 lateral offsets (-12 .. +12 m at 3 s, growing as (k/F)^2 like the
counterfactual blend), headings along the new path, so that some rollouts hit cars, curbs,
sidewalks or roadside scenery. Every rollout is scored against the scenario's true future
semantics (G copies, as a world model would return them). The two implementations run in one
process on the same input and must agree exactly; timings are medians of ``--repeats`` runs
after one warm-up, the ``compute_rewards`` variants taking turns, and of
``--reference-repeats`` runs of the reference. Two more variants read an imagined ego
(``ego=``, :mod:`adr1.reward.imagined`): the commanded stamp itself (read as the commanded box:
must equal the stamped result bit for bit) and the stamp 1 m to the left of every pose (every
frame read from the imagined voxels: must equal the reference given the same ego). Run from the
repository root:

    python benchmarks/reward_speed.py --out docs/benchmarks/reward.md
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import scipy

from adr1.data.clip import FUTURE, Scenario
from adr1.data.store import DatasetStore
from adr1.occupancy.classes import DYNAMIC
from adr1.occupancy.ego import stamp_ego
from adr1.occupancy.grid import grid_preset
from adr1.reward import RewardBreakdown, compute_rewards, reference_rewards
from adr1.world.generate import generate
from report import command_line, load_average, machine_line, report_text, write_report
from timing import median_times

ROLLOUTS = 64
SCALES = np.linspace(0.4, 1.6, 8)
LATERAL_M = np.linspace(-12.0, 12.0, 8)
NEAR_M = 25.0


def busiest_scenario(store: DatasetStore) -> Scenario:
    """The scenario with the most dynamic agents within ``NEAR_M`` of the ego at t (ties: first in the manifest)."""
    best, best_count = None, -1
    for entry in store.entries():
        scenario = store.load(entry["id"])
        agents = scenario.clip.agents.at_frame(scenario.clip.history - 1)
        near = np.isin(agents.cls, list(DYNAMIC)) & (np.hypot(agents.center[:, 0], agents.center[:, 1]) < NEAR_M)
        if int(near.sum()) > best_count:
            best, best_count = scenario, int(near.sum())
    assert best is not None
    return best


def fan_trajectories(expert: np.ndarray) -> np.ndarray:
    """float64[64, F, 3]: the expert's poses float[F, 3] scaled along the path and shifted sideways."""
    xy = expert[:, :2].astype(np.float64)
    normal = np.stack([-np.sin(expert[:, 2]), np.cos(expert[:, 2])], axis=1)
    blend = (np.arange(1, xy.shape[0] + 1) / xy.shape[0]) ** 2
    out = []
    for scale in SCALES:
        for lateral in LATERAL_M:
            p = scale * xy + lateral * blend[:, None] * normal
            step = np.diff(np.concatenate([np.zeros((1, 2)), p]), axis=0)
            out.append(np.concatenate([p, np.arctan2(step[:, 1], step[:, 0])[:, None]], axis=1))
    return np.stack(out)


def agree(a: RewardBreakdown, b: RewardBreakdown) -> bool:
    return all(np.array_equal(v, b.as_dict()[k]) for k, v in a.as_dict().items())


def run(preset: str, data_root: Path, seed: int, repeats: int, reference_repeats: int) -> tuple[str, str, bool]:
    """One table row, one description line, and whether the two implementations agreed."""
    grid = grid_preset(preset)
    root = data_root / preset
    generate(root, preset, logs=1, seed=seed, workers=1, progress=False)
    scenario = busiest_scenario(DatasetStore.open(root))
    clip = scenario.clip
    future = clip.semantics[clip.history : clip.history + FUTURE]
    semantics = np.ascontiguousarray(np.broadcast_to(future, (ROLLOUTS, *future.shape)))
    trajectories = fan_trajectories(scenario.expert_trajectory[:FUTURE])
    args = (semantics, trajectories, grid, clip.route, clip.speed_limit)

    fast = compute_rewards(*args)
    reference_times = []
    for _ in range(reference_repeats):
        start = time.perf_counter()
        reference = reference_rewards(*args)
        reference_times.append(time.perf_counter() - start)
    t_ref = 1e3 * statistics.median(reference_times)
    ok = agree(fast, reference)
    stamp = np.stack([stamp_ego(grid, poses) for poses in trajectories])
    beside = np.stack([stamp_ego(grid, poses + np.array([0.0, 1.0, 0.0])) for poses in trajectories])
    ok = ok and agree(compute_rewards(*args, ego=stamp), fast)
    ok = ok and agree(compute_rewards(*args, ego=beside), reference_rewards(*args, ego=beside))
    t_fast, t_fast_nocheck, t_stamp, t_beside = (
        1e3 * t
        for t in median_times(
            [
                lambda: compute_rewards(*args),
                lambda: compute_rewards(*args, check_ids=False),
                lambda: compute_rewards(*args, ego=stamp, check_ids=False),
                lambda: compute_rewards(*args, ego=beside, check_ids=False),
            ],
            repeats,
        )
    )
    contact = fast.collision_hits > 0
    row = (
        f"| {grid.name} {'x'.join(map(str, grid.shape))} | {ROLLOUTS}x{FUTURE} | {t_fast:.1f} | {t_fast_nocheck:.1f} | {t_stamp:.1f}"
        f" | {t_beside:.1f} | {t_ref:.0f} | {t_ref / t_fast:.0f}x | {t_ref / t_fast_nocheck:.0f}x"
        f" | {int((fast.collision > 0).sum())} / {int(contact.sum())} | {int((fast.offroad > 0).sum())} | {'exact' if ok else 'DIFFER'} |"
    )
    desc = (
        f"- {preset}: scenario `{clip.id}` ({', '.join(clip.tags)}), speed limit {clip.speed_limit:.1f} m/s;"
        f" mean total reward {fast.total.mean():.2f}, up to {int(fast.collision_hits.max())} components hit in one frame."
    )
    return row, desc, ok


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=20, help="timed runs of compute_rewards (median reported)")
    parser.add_argument("--reference-repeats", type=int, default=3, help="runs of reference_rewards (median reported)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the generated log")
    parser.add_argument("--data", type=Path, default=None, help="folder for the generated logs (default: a temporary folder)")
    parser.add_argument("--out", type=Path, default=None, help="write the table and the command to this markdown file")
    args = parser.parse_args(argv)

    if args.repeats < 1 or args.reference_repeats < 1:
        parser.error("--repeats and --reference-repeats must be at least 1")
    load_before = load_average()
    with tempfile.TemporaryDirectory() as tmp:
        data_root = args.data if args.data is not None else Path(tmp)
        results = [run(preset, data_root, args.seed, args.repeats, args.reference_repeats) for preset in ("occ3d", "tiny")]
    table = "\n".join(
        [
            "| grid | rollouts x frames | compute_rewards (ms) | compute_rewards, check_ids=False (ms)"
            " | ego = the stamp, no id scan (ms) | ego 1 m to the left, no id scan (ms) | reference_rewards (ms)"
            " | speed-up | speed-up, no id scan | rollouts colliding / frames labelled | rollouts off-road | agreement |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|",
            *(r[0] for r in results),
        ]
    )
    print(table)
    print("\n".join(r[1] for r in results))
    ok = all(r[2] for r in results)
    if args.out is not None:
        body = [
            "`compute_rewards` (the footprint columns of all G x F poses gathered at once; connected components labelled"
            " only for frames where the ego box holds an obstacle voxel, in a crop grown until every touching"
            " component is whole) against `reference_rewards` (the ego stamped into the full grid and every full"
            f" frame labelled, one rollout and frame at a time). Input: {ROLLOUTS} rollouts x {FUTURE} frames of a"
            " generated procedural scenario's true future (the one with the most dynamic agents within"
            f" {NEAR_M:.0f} m), trajectories fanned out from the expert ({len(SCALES)} longitudinal scales"
            f" {SCALES[0]:.1f}x..{SCALES[-1]:.1f}x times {len(LATERAL_M)} lateral offsets {LATERAL_M[0]:.0f}..{LATERAL_M[-1]:+.0f} m"
            " at 3 s). One process; medians of"
            f" {args.repeats} runs after a warm-up for `compute_rewards` (the four variants taking turns),"
            f" of {args.reference_repeats} runs for `reference_rewards`. `compute_rewards` by default scans every voxel for class ids"
            " above 17 (one `max` over the whole input); `check_ids=False` skips that scan. The two `ego` columns hand it an"
            " imagined ego bool[G, F, X, Y, Z] (docs/reward.md): the commanded stamp itself (read as the commanded box, one"
            " count over the ego volume more) and the stamp 1 m to the left of every pose (every frame's collision and"
            " off-road read from the imagined voxels, found by scanning each frame). Agreement: every output array"
            " bit-identical (the stamped ego with the stamped result, the shifted one with `reference_rewards` given it).",
            "",
            table,
            "",
            *(r[1] for r in results),
        ]
        write_report(
            args.out,
            report_text("4D reward speed", body, machine_line(load_before, {"SciPy": scipy.__version__}), command_line(__file__, argv)),
        )
    if not ok:
        print("FAILED: compute_rewards and reference_rewards disagree", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
