"""How real does the procedural world look? Compare it with Occ3D-nuScenes and NAVSIM.

Generates ``--logs`` procedural logs at the ``occ3d`` preset and compares their current
frames with the one real Occ3D-nuScenes frame in ``../shared/data`` (class fractions, the
z levels each ground class sits at, obstacle heights) and the expert's 4 s trajectories
with the 20 NAVSIM k-means anchors, and measures the driving-command mix (NAVSIM's rule) of
the expert over ``--command-logs`` more logs (simulated only, windows every 1 s). Writes
``docs/realism.md`` and its pictures.

    python benchmarks/realism.py --logs 12 --seed 0 --command-logs 60 --out docs
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from adr1.data import DatasetStore
from adr1.data.clip import COMMAND_LATERAL_THRESHOLD_M
from adr1.occ3d.frame import load_occ3d_labels
from adr1.occupancy import CLASS_NAMES, FREE, GROUND, NUM_CLASSES, OCC3D, PALETTE
from adr1.viz import FrameView, side_by_side_png
from adr1.world.clips import anchor_keyframes, expert_trajectory
from adr1.world.generate import generate, planned_logs, simulate_drawn_log
from adr1.world.simulate import WorldConfig
from report import command_line, write_report
from sensor_coverage import kept_section

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "data"
REAL_FRAME = SHARED / "occ3d-nuscenes-sample" / "29796060110c4163b07f06eff4af0753" / "labels.npz"
ANCHORS = SHARED / "navsim-anchors" / "kmeans_navsim_traj_20.npy"
HEIGHT_CLASSES = (3, 4, 10, 15, 16)


def column_tops(semantics: np.ndarray, cls: int) -> np.ndarray:
    """Height (m, top of the voxel) of the highest voxel of class ``cls`` in every column holding it."""
    has = semantics == cls
    cols = has.any(axis=-1)
    top = OCC3D.shape[2] - 1 - np.argmax(has[..., ::-1], axis=-1)
    return OCC3D.range_min[2] + (top[cols] + 1) * OCC3D.voxel[2]


def frame_stats(frames: list[np.ndarray]) -> dict:
    """Class fractions, ground z-level shares and obstacle column heights over frames."""
    hist = np.zeros(NUM_CLASSES)
    levels = {c: np.zeros(OCC3D.shape[2]) for c in sorted(GROUND)}
    heights: dict[int, list[np.ndarray]] = {c: [] for c in HEIGHT_CLASSES}
    for sem in frames:
        hist += np.bincount(sem.ravel(), minlength=NUM_CLASSES)
        for c in levels:
            levels[c] += np.bincount(np.nonzero(sem == c)[2], minlength=OCC3D.shape[2])
        for c in HEIGHT_CLASSES:
            heights[c].append(column_tops(sem, c))
    return {"hist": hist, "levels": levels, "heights": {c: np.concatenate(h) for c, h in heights.items()}}


def ade(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Average displacement (m) between every trajectory of ``a`` [N, 8, 2] and of ``b`` [M, 8, 2]: [N, M]."""
    return np.linalg.norm(a[:, None] - b[None], axis=-1).mean(axis=-1)


def trajectory_stats(traj: np.ndarray) -> dict[str, float]:
    """Summary of 4 s trajectories [N, 8, 2]: final progress, lateral offset, speed."""
    steps = np.diff(np.concatenate([np.zeros((traj.shape[0], 1, 2)), traj], axis=1), axis=1)
    speed = np.linalg.norm(steps, axis=-1) / 0.5
    return {
        "final x median (m)": float(np.median(traj[:, -1, 0])),
        "final x max (m)": float(traj[:, -1, 0].max()),
        "final |y| median (m)": float(np.median(np.abs(traj[:, -1, 1]))),
        "final |y| max (m)": float(np.abs(traj[:, -1, 1]).max()),
        "mean speed median (m/s)": float(np.median(speed.mean(axis=1))),
        **command_mix(traj),
    }


def command_mix(traj: np.ndarray) -> dict[str, float]:
    """Shares of 4 s trajectories [N, 8, 2] by NAVSIM's command rule (final lateral offset beyond ±2 m, left positive)."""
    y = traj[:, -1, 1]
    t = COMMAND_LATERAL_THRESHOLD_M
    return {
        "share left (y_final > 2 m)": float(np.mean(y > t)),
        "share straight": float(np.mean(np.abs(y) <= t)),
        "share right (y_final < -2 m)": float(np.mean(y < -t)),
        "share turning (|y_final| > 2 m)": float(np.mean(np.abs(y) > t)),
    }


def simulated_expert(logs: int, seed: int, config: WorldConfig, stride: int = 2) -> tuple[np.ndarray, list[str]]:
    """The expert's 4 s trajectories [N, 8, 2] of ``logs`` logs drawn as ``adr1 generate`` draws them, every ``stride``
    keyframes, and each window's topology."""
    trajs, topologies = [], []
    for name, _, entropy in planned_logs(seed, logs, 0):
        log, _, _ = simulate_drawn_log(name, entropy, config)
        for a in anchor_keyframes(log, stride):
            trajs.append(expert_trajectory(log, a)[:, :2])
            topologies.append(log.topology)
    return np.stack(trajs), topologies


def _table(header: list[str], rows: list[list[str]]) -> str:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--logs", type=int, default=12)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=str(ROOT / "docs"))
    parser.add_argument("--data", default=None, help="an existing occ3d-preset dataset to use instead of generating one")
    parser.add_argument("--command-logs", type=int, default=60, help="logs simulated (not rendered) for the command mix")
    args = parser.parse_args(argv)
    out = Path(args.out)
    (out / "realism").mkdir(parents=True, exist_ok=True)
    real, _, _camera = load_occ3d_labels(REAL_FRAME)
    with tempfile.TemporaryDirectory() as tmp:
        data = Path(args.data) if args.data else Path(tmp) / "realism"
        if not args.data:
            generate(data, "occ3d", logs=args.logs, seed=args.seed, stride=4, test_stride=4)
        store = DatasetStore.open(data)
        scenarios = [store.load(e["id"]) for e in store.entries()]
    frames = [s.clip.semantics[s.clip.history - 1] for s in scenarios]
    sim, ref = frame_stats(frames), frame_stats([real])

    sim_frac = sim["hist"] / sim["hist"].sum()
    ref_frac = ref["hist"] / ref["hist"].sum()
    occ_sim = sim["hist"][:FREE] / sim["hist"][:FREE].sum()
    occ_ref = ref["hist"][:FREE] / ref["hist"][:FREE].sum()
    class_rows = [
        [
            f"{c} {CLASS_NAMES[c]}",
            f"{100 * ref_frac[c]:.3f}",
            f"{100 * sim_frac[c]:.3f}",
            f"{100 * occ_ref[c]:.2f}" if c < FREE else "",
            f"{100 * occ_sim[c]:.2f}" if c < FREE else "",
        ]
        for c in range(NUM_CLASSES)
    ]

    def share(v: np.ndarray) -> str:
        return ", ".join(f"z{k}: {100 * x:.0f}%" for k, x in enumerate(v / max(v.sum(), 1)) if x >= 0.01) or "absent"

    def q(v: np.ndarray) -> str:
        return f"{np.median(v):.1f} / {np.percentile(v, 90):.1f} (n={v.size})" if v.size else "absent"

    level_rows = []
    for c, lv in sim["levels"].items():
        r, s = ref["levels"][c], lv
        level_rows.append([f"{c} {CLASS_NAMES[c]}", share(r), share(s)])
    height_rows = []
    for c in HEIGHT_CLASSES:
        r, s = ref["heights"][c], sim["heights"][c]
        height_rows.append([f"{c} {CLASS_NAMES[c]}", q(r), q(s)])

    anchors = np.load(ANCHORS, allow_pickle=False).astype(np.float64)
    expert = np.stack([s.expert_trajectory[:, :2] for s in scenarios]).astype(np.float64)
    d = ade(anchors, expert)
    coverage = d.min(axis=1)
    nearest = d.min(axis=0)
    traj_rows = [[k, f"{v:.2f}", f"{trajectory_stats(expert)[k]:.2f}"] for k, v in trajectory_stats(anchors).items()]
    many, topologies = simulated_expert(args.command_logs, args.seed, WorldConfig())
    mixes = {
        "NAVSIM k-means anchors (20 cluster centres, each counted once)": command_mix(anchors),
        f"procedural expert, the {len(expert)} windows above": command_mix(expert),
        f"procedural expert, {len(many)} windows (every 1 s) of {args.command_logs} more logs": command_mix(many),
    }
    for topology in sorted(set(topologies)):
        pick = np.array([t == topology for t in topologies])
        mixes[f"  of which {topology} ({int(pick.sum())} windows)"] = command_mix(many[pick])
    mix_keys = list(command_mix(anchors))
    mix_rows = [[name, *(f"{m[k]:.2f}" for k in mix_keys)] for name, m in mixes.items()]

    fig, ax = plt.subplots(1, 2, figsize=(12, 5.5))
    for a, (name, tr) in zip(ax, (("NAVSIM k-means anchors (20)", anchors), (f"procedural expert ({len(expert)})", expert))):
        for t in tr:
            a.plot(-t[:, 1], t[:, 0], "-", lw=0.8, alpha=0.6)
        a.set_title(name)
        a.set_xlabel("-y (m, right +)")
        a.set_ylabel("x (m, forward)")
        a.set_xlim(-15, 15)
        a.set_ylim(-2, 50)
        a.set_aspect("equal")
    fig.tight_layout()
    fig.savefig(out / "realism" / "trajectories.png", dpi=90)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(11, 4))
    x = np.arange(FREE)
    ax.bar(x - 0.2, 100 * occ_ref, 0.4, label="real Occ3D frame", color=[PALETTE[c] / 255 for c in x], edgecolor="k")
    ax.bar(x + 0.2, 100 * occ_sim, 0.4, label="procedural (mean)", color=[PALETTE[c] / 255 for c in x], edgecolor="k", hatch="//")
    ax.set_xticks(x, [CLASS_NAMES[c] for c in x], rotation=45, ha="right")
    ax.set_ylabel("% of occupied voxels")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "realism" / "class_fractions.png", dpi=90)
    plt.close(fig)

    pick = max(range(len(scenarios)), key=lambda i: len(scenarios[i].clip.agents.at_frame(scenarios[i].clip.history - 1)))
    real_view = FrameView(semantics=real, grid=OCC3D, title=f"{REAL_FRAME.parent.name[:12]}... (ego frame)")
    sim_view = FrameView.from_clip(scenarios[pick].clip)
    side_by_side_png(
        [real_view, sim_view],
        ["real Occ3D-nuScenes", f"procedural {scenarios[pick].clip.id}"],
        out / "realism" / "bev_real_vs_procedural.png",
    )

    command = command_line(__file__, argv)
    text = f"""# Realism of the procedural world

Measured by `{command}`: {len(frames)} current frames from {args.logs} procedural logs at the
`occ3d` preset (200x200x16 at 0.4 m), against the single real Occ3D-nuScenes frame in
`../shared/data/occ3d-nuscenes-sample` (loaded and rendered through `adr1.occ3d.frame.load_occ3d_labels`
and `adr1.viz`), and {len(expert)} expert 4 s trajectories against the 20 NAVSIM k-means anchors.
One real frame is a thin reference: these tables show whether the world is in the right regime,
not that it matches nuScenes' statistics.

![real vs procedural](realism/bev_real_vs_procedural.png)

## Class fractions

% of all voxels, and % of occupied (non-free) voxels.

{_table(["class", "real % all", "procedural % all", "real % occupied", "procedural % occupied"], class_rows)}

![class fractions](realism/class_fractions.png)

## z levels of the ground classes

Share of each ground class's voxels per z index (z0 = [-1.0, -0.6] m).

{_table(["class", "real", "procedural"], level_rows)}

## Obstacle heights

Top of the highest voxel of the class in each column holding it, median / 90th percentile, metres
(the grid ends at 5.4 m).

{_table(["class", "real", "procedural"], height_rows)}

## Expert trajectories vs NAVSIM anchors

{_table(["statistic", "NAVSIM anchors", "procedural expert"], traj_rows)}

Coverage: for each NAVSIM anchor, the average displacement to the nearest procedural expert
trajectory: median {np.median(coverage):.2f} m, max {coverage.max():.2f} m. For each expert
trajectory, the distance to the nearest anchor: median {np.median(nearest):.2f} m, 90th percentile
{np.percentile(nearest, 90):.2f} m.

![trajectories](realism/trajectories.png)

## Driving-command mix

NAVSIM's rule (`adr1.data.clip.driving_command`): the expert's final lateral offset
beyond ±2 m is a left or right command. The anchors are k-means cluster centres, each counted
once, so their mix shows which manoeuvres NAVSIM's expert trajectories span, not how often each
occurs; the procedural rows count windows. The world's defaults (`WorldConfig`: topology
weights straight / curve / T-junction / intersection, junction turns, long-tail rate) set the
procedural mix.

{_table(["windows", "left", "straight", "right", "turning"], mix_rows)}
"""
    print(text)
    write_report(out / "realism.md", text + kept_section(out / "realism.md"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
