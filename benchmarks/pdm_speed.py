"""Speed of the PDM scorer, batched against one trajectory at a time, and of the rule-based planner.

For each of ``--scenarios`` scenarios of a dataset split, 64 candidate trajectories are made
from the expert's (seeded: its along-track distance scaled by 0.4..1.4 and a lateral drift
of up to ±2.5 m by 4 s, so some collide or leave the road), and scored against the
scenario's true future with a fixed reference progress, the scene built once per scenario:
one call per trajectory (B = 1) and in batches of 16 and 64, in one process. Batched and
single scores must agree exactly. Each timing is the median of ``--repeats`` passes over all
scenarios after one warm-up pass. Run from the repository root:

    python benchmarks/pdm_speed.py --data /tmp/pdm_src --out docs/benchmarks/pdm.md
"""

from __future__ import annotations

import argparse
import sys

import numpy as np
import scipy
import shapely

from adr1.data.store import DatasetStore
from adr1.planning import PDMScene, PlannerInput, RuleBasedPlanner, score_scene
from adr1.planning.interface import PLAN_TIMES
from report import command_line, load_average, machine_line, report_text, write_report
from timing import median_time

CANDIDATES = 64
BATCHES = (1, 16, 64)


def candidates(expert: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """float[64, 8, 3]: the expert and 63 variations of its speed and lateral position."""
    scale = rng.uniform(0.4, 1.4, size=CANDIDATES)
    drift = rng.uniform(-2.5, 2.5, size=CANDIDATES)
    scale[0], drift[0] = 1.0, 0.0
    u = (PLAN_TIMES / PLAN_TIMES[-1]) ** 2
    out = np.repeat(expert[None].astype(np.float64), CANDIDATES, axis=0)
    out[:, :, :2] *= scale[:, None, None]
    out[:, :, 1] += drift[:, None] * u[None]
    out[:, :, 2] += np.arctan2(drift[:, None] * 2 * PLAN_TIMES / PLAN_TIMES[-1] ** 2, 8.0)
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", required=True, help="dataset folder of Scenarios")
    parser.add_argument("--split", default="val")
    parser.add_argument("--scenarios", type=int, default=20)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=None, help="write the Markdown report here")
    args = parser.parse_args()

    load_before = load_average()
    store = DatasetStore.open(args.data)
    entries = [e for e in store.entries(args.split) if e["kind"] == "scenario"][: args.scenarios]
    if not entries:
        raise SystemExit(f"{args.data}: split {args.split!r} holds no scenarios")
    scenarios = [store.load(e["id"]) for e in entries]
    scenes = [PDMScene.from_scenario(s) for s in scenarios]
    inputs = [PlannerInput.from_scenario(s) for s in scenarios]
    rng = np.random.default_rng(args.seed)
    trajs = [candidates(s.expert_trajectory, rng) for s in scenarios]
    reference = 20.0
    n = len(scenarios)

    def scored(batch: int) -> list[np.ndarray]:
        return [
            np.concatenate([score_scene(scene, t[i : i + batch], reference).pdms for i in range(0, CANDIDATES, batch)])
            for scene, t in zip(scenes, trajs)
        ]

    single = scored(1)
    for batch in BATCHES[1:]:
        for a, b in zip(single, scored(batch)):
            np.testing.assert_array_equal(a, b)
    pdms = np.concatenate(single)

    t_scene = median_time(lambda: [PDMScene.from_scenario(s) for s in scenarios], args.repeats) / n
    timings = {batch: median_time(lambda b=batch: scored(b), args.repeats) for batch in BATCHES}
    planner = RuleBasedPlanner()
    proposals = np.mean([planner.proposals(i).trajectories.shape[0] for i in inputs])
    t_plan = median_time(lambda: [planner.plan(i) for i in inputs], args.repeats) / n

    base = CANDIDATES * n / timings[1]
    rows = [
        f"| {'1 (one at a time)' if b == 1 else b} | {CANDIDATES * n / timings[b]:.0f} | {1e3 * timings[b] / (CANDIDATES * n):.2f}"
        f" | {CANDIDATES * n / timings[b] / base:.1f}x |"
        for b in BATCHES
    ]
    made = store.config
    origin = (
        f" (made by `adr1 generate --preset {made['preset']} --logs {made['logs']} --seed {made['seed']} --out {args.data}`)"
        if {"preset", "logs", "seed"} <= set(made)
        else ""
    )
    body = [
        f"{n} scenarios of the `{args.split}` split of `{args.data}`{origin}, {CANDIDATES} candidate trajectories each (the expert's, its "
        "along-track distance scaled by U(0.4, 1.4) and a lateral drift of U(-2.5, 2.5) m by 4 s; "
        f"{100 * np.mean(pdms == 0):.0f} % of them score PDMS 0), scored against the true future with the scene built "
        f"once per scenario (`score_scene`). Median of {args.repeats} passes after a warm-up, one process; batched and "
        "one-at-a-time scores agree exactly.",
        "",
        "| batch size B | trajectories / s | ms / trajectory | speed-up vs one at a time |",
        "|---|---|---|---|",
        *rows,
        "",
        f"- Building a `PDMScene` from a scenario (50 steps of object footprints, prepared map): {1e3 * t_scene:.1f} ms.",
        f"- Rule-based planner (`RuleBasedPlanner.plan`: {proposals:.1f} IDM proposals on average, simulated at 10 Hz, a constant-velocity "
        f"scene, all proposals scored in one batch): {1 / t_plan:.1f} plans / s ({1e3 * t_plan:.0f} ms per plan).",
        "- `adr1 evaluate` per scenario costs one plan of the evaluated planner, one rule-based plan (EP's reference), "
        "one scene and two single-trajectory scores.",
    ]
    libraries = {"SciPy": scipy.__version__, "Shapely": shapely.__version__}
    report = report_text("PDM scorer speed", body, machine_line(load_before, libraries), command_line(__file__))
    print(report)
    if args.out:
        write_report(args.out, report)
    return 0


if __name__ == "__main__":
    sys.exit(main())
