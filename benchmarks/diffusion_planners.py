"""The diffusion planners' stochastic chains on held-out scenarios, and their speed.

Quality: for every scenario of ``--split``, each planner checkpoint's deterministic plan and
``--group`` stochastic chains (one generator seeded ``--seed``) are PDM-scored against the
scenario's true future, EP normalised by the rule-based reference as ``adr1 evaluate`` does.
The table gives the deterministic PDMS, the mean over the stochastic samples, the collision
rate among them, the share of scenarios where at least one sample collides, the best and
worst sample per scenario, and the spread of the samples' 4 s end points. This is what GRPO
starts from: a policy that is reasonable but imperfect, with chains that differ.

Speed: per planner, in one process, median of ``--repeats`` runs after a warm-up on
``--batch`` observations: the deterministic plan (the baseline), stochastic sampling of G
chains, ``log_prob`` of those chains with its backward pass (a GRPO step's policy part),
and one imitation training step at the checkpoint's batch size. Run from the repository root:

    python benchmarks/diffusion_planners.py --data runs/main/data --planner DIR [--planner DIR ...] \
        --out docs/benchmarks/diffusion_planners.md --figure docs/diffusion_planners/chains.png
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np
import torch

from adr1.data.store import DatasetStore
from adr1.planning import PDMConfig, PDMScene, PlannerInput, ProgressReferences, score_trajectories
from adr1.planning.diffusion.base import DiffusionPlanner
from adr1.planning.diffusion.data import ExpertSet
from adr1.planning.diffusion.train import parameter_count
from adr1.planning.evaluate import scenario_split
from adr1.planning.observation import observations
from report import command_line, load_average, machine_line, report_text, write_report
from timing import median_time


def sample_quality(
    planner: DiffusionPlanner,
    scenarios: list,
    inputs: list[PlannerInput],
    references: list[float],
    scenes: list[PDMScene],
    group: int,
    seed: int,
) -> dict[str, float]:
    """Scores of the deterministic plans and of ``group`` stochastic samples per scenario (percentages, PDMS x 100)."""
    generator = torch.Generator().manual_seed(seed)
    config = PDMConfig()
    det, samples, spread, anchors = [], [], [], []
    for lo in range(0, len(inputs), 8):
        obs = observations(inputs[lo : lo + 8])
        plans = planner.sample(obs, 1, stochastic=False).trajectories[:, 0].double().numpy()
        chains = planner.sample(obs, group, generator)
        for i, k in enumerate(range(lo, lo + len(obs))):
            det.append(score_trajectories(scenarios[k], plans[i], references[k], config, scenes[k]))
            traj = chains.trajectories[i].double().numpy()
            samples.append(score_trajectories(scenarios[k], traj, references[k], config, scenes[k]))
            end = traj[:, -1, :2]
            spread.append(float(np.sqrt(((end - end.mean(0)) ** 2).sum(-1).mean())))
            if chains.choices is not None:
                anchors.append(len(set(chains.choices[i].tolist())))
    pdms = np.stack([s.pdms for s in samples])
    collide = np.stack([s.collision for s in samples])
    return {
        "det_pdms": 100 * float(np.mean([d.pdms[0] for d in det])),
        "det_collision": 100 * float(np.mean([d.collision[0] for d in det])),
        "sample_pdms": 100 * float(pdms.mean()),
        "sample_collision": 100 * float(collide.mean()),
        "any_collision": 100 * float(collide.any(1).mean()),
        "sample_dac": 100 * float(np.stack([s.dac for s in samples]).mean()),
        "sample_comfort": 100 * float(np.stack([s.comfort for s in samples]).mean()),
        "best_pdms": 100 * float(pdms.max(1).mean()),
        "worst_pdms": 100 * float(pdms.min(1).mean()),
        "spread_m": float(np.mean(spread)),
        "anchors": float(np.mean(anchors)) if anchors else float("nan"),
    }


def chains_figure(
    planners: dict[str, DiffusionPlanner],
    scenarios: list,
    inputs: list[PlannerInput],
    scenes: list[PDMScene],
    references: list[float],
    group: int,
    seed: int,
    count: int,
    path: str,
) -> None:
    """BEV panels (scenarios x planners): the G samples (blue; red when they collide), the deterministic plan and the expert.

    The scenarios shown are the ``count`` whose samples spread most (summed over the planners), one per log.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    from adr1.viz import draw_frame, save_figure_png

    drawn = {}
    for name, planner in planners.items():
        obs = observations(inputs)
        det = planner.sample(obs, 1, stochastic=False).trajectories[:, 0].double().numpy()
        samples = planner.sample(obs, group, torch.Generator().manual_seed(seed)).trajectories.double().numpy()
        drawn[name] = (det, samples)
    spread = sum(np.linalg.norm(s[:, :, -1, :2] - s[:, :, -1, :2].mean(1, keepdims=True), axis=-1).mean(1) for _, s in drawn.values())
    chosen, logs = [], set()
    for k in np.argsort(-spread, kind="stable"):
        log = scenarios[k].clip.id.rsplit("-k", 1)[0]
        if log not in logs and len(chosen) < count:
            chosen.append(int(k))
            logs.add(log)
    fig, axes = plt.subplots(len(chosen), len(planners), figsize=(4.6 * len(planners), 5.4 * len(chosen)), squeeze=False)
    for row, k in enumerate(chosen):
        scenario, inp = scenarios[k], inputs[k]
        for col, (name, (det, samples)) in enumerate(drawn.items()):
            ax = axes[row, col]
            hits = score_trajectories(scenario, samples[k], references[k], PDMConfig(), scenes[k]).collision
            legend = draw_frame(
                ax,
                inp.occupancy,
                inp.grid,
                agents=inp.agents,
                ego_pose=(0.0, 0.0, 0.0),
                trajectories=[(scenario.expert_trajectory, "black", "expert", "none"), (det[k], "orange", "deterministic plan", "end")],
                title=f"{planners[name].kind}: {scenario.clip.id} ({inp.command}, {inp.ego_speed:.1f} m/s)\n"
                f"{int(hits.sum())} of {group} samples collide",
                legend_ncol=3,
            )
            for traj, hit in zip(samples[k], hits):
                ax.plot(traj[:, 1], traj[:, 0], "-", color="red" if hit else "royalblue", lw=0.8, alpha=0.6, zorder=5)
            ax.set_xlim(25, -25)
            ax.set_ylim(-8, inp.grid.range_max[0])
            handles = [
                *legend.legend_handles,
                Line2D([], [], color="royalblue", lw=0.8, label=f"{group} samples"),
                Line2D([], [], color="red", lw=0.8, label="sample that collides"),
            ]
            ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.1), ncol=3, fontsize=7, frameon=False)
    fig.tight_layout()
    save_figure_png(fig, path)
    plt.close(fig)
    print(f"wrote {path}")


def speed(planner: DiffusionPlanner, data: ExpertSet, batch: int, group: int, repeats: int) -> dict[str, float]:
    """Milliseconds per observation (per step for training) of planning, sampling, log_prob + backward, one imitation step."""
    obs, _ = data.batch(slice(0, batch))
    generator = torch.Generator().manual_seed(0)
    chains = planner.sample(obs, group, generator)

    def log_prob_step() -> None:
        planner.zero_grad(set_to_none=True)
        planner.log_prob(obs, chains).mean().backward()

    train_batch = planner.config.batch_size
    rows = torch.arange(train_batch) % len(data)
    train_obs, expert = data.batch(rows)

    def imitation_step() -> None:
        planner.zero_grad(set_to_none=True)
        planner.imitation_loss(train_obs, expert, generator).backward()

    n = len(obs)
    return {
        "plan": 1e3 * median_time(lambda: planner.sample(obs, 1, stochastic=False), repeats) / n,
        "sample": 1e3 * median_time(lambda: planner.sample(obs, group, generator), repeats) / n,
        "log_prob": 1e3 * median_time(log_prob_step, repeats) / n,
        "train_step": 1e3 * median_time(imitation_step, repeats),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", required=True, help="dataset folder of Scenarios")
    parser.add_argument("--planner", action="append", required=True, metavar="CHECKPOINT", help="a diffusion planner checkpoint (repeat)")
    parser.add_argument("--split", default="test")
    parser.add_argument("--group", type=int, default=16, help="stochastic chains per scenario (G)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--batch", type=int, default=8, help="observations per timed call")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", default=None, help="write the Markdown report here")
    parser.add_argument("--figure", default=None, help="write a PNG of the chains of the most spread scenarios here")
    parser.add_argument("--figure-scenarios", type=int, default=3)
    args = parser.parse_args()

    load_before = load_average()
    store = DatasetStore.open(args.data)
    split = scenario_split(store, args.split)
    entries = [e for e in store.entries(split) if e["kind"] == "scenario"]
    scenarios = [store.load(e["id"]) for e in entries]
    inputs = [PlannerInput.from_scenario(s) for s in scenarios]
    scenes = [PDMScene.from_scenario(s) for s in scenarios]
    progress_references = ProgressReferences()
    references = [progress_references.of(s, scene) for s, scene in zip(scenarios, scenes)]
    data = ExpertSet.load(store, split, progress=False)
    planners = {path: DiffusionPlanner.from_checkpoint(path) for path in args.planner}
    quality = {p: sample_quality(m, scenarios, inputs, references, scenes, args.group, args.seed) for p, m in planners.items()}
    timing = {p: speed(m, data, args.batch, args.group, args.repeats) for p, m in planners.items()}
    if args.figure:
        chains_figure(planners, scenarios, inputs, scenes, references, args.group, args.seed, args.figure_scenarios, args.figure)

    def label(path: str) -> str:
        m = planners[path]
        return f"{m.kind} (`{path}`, {parameter_count(m) / 1e6:.2f} M parameters, {m.num_steps} DDIM steps)"

    g = args.group
    body = [
        f"{len(scenarios)} scenarios of the `{split}` split of `{args.data}`; G = {g} stochastic chains per scenario "
        f"(generator seed {args.seed}), each scored with the PDM score against the true future. PDMS x 100, rates in percent; "
        "'any collision' is the share of scenarios where at least one of the G samples collides; best / worst is the mean "
        "over scenarios of the best / worst sample's PDMS; spread is the RMS distance of the samples' 4 s end points from "
        "their mean (m); anchors is the mean number of different anchors drawn per scenario (diffusion-drive).",
        "",
        "| planner | deterministic PDMS | coll. % | sample PDMS | sample coll. % | any collision % | sample DAC | sample C "
        "| best / worst of G | spread m | anchors |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for path, q in quality.items():
        anchors = "–" if np.isnan(q["anchors"]) else f"{q['anchors']:.1f}"
        body.append(
            f"| {label(path)} | {q['det_pdms']:.1f} | {q['det_collision']:.1f} | {q['sample_pdms']:.1f} | "
            f"{q['sample_collision']:.1f} | {q['any_collision']:.1f} | {q['sample_dac']:.1f} | {q['sample_comfort']:.1f} | "
            f"{q['best_pdms']:.1f} / {q['worst_pdms']:.1f} | {q['spread_m']:.2f} | {anchors} |"
        )
    body += [
        "",
        f"Speed, {args.batch} observations per call, median of {args.repeats} after a warm-up, one process "
        f"(torch threads: {torch.get_num_threads()}, OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS', 'unset')}): "
        "milliseconds per observation (per step for training).",
        "",
        f"| planner | deterministic plan (baseline) | sample G = {g} | log_prob + backward, G = {g} | imitation step (batch) |",
        "|---|---|---|---|---|",
    ]
    for path, t in timing.items():
        m = planners[path]
        body.append(
            f"| {m.kind} | {t['plan']:.1f} ms (1.0x) | {t['sample']:.1f} ms ({t['sample'] / t['plan']:.1f}x) | "
            f"{t['log_prob']:.1f} ms ({t['log_prob'] / t['plan']:.1f}x) | {t['train_step']:.0f} ms ({m.config.batch_size}) |"
        )
    report = report_text(
        "Diffusion planners: stochastic chains and speed",
        body,
        machine_line(load_before, {"PyTorch": torch.__version__}),
        command_line(__file__),
    )
    print(report)
    if args.out:
        write_report(args.out, report)
    return 0


if __name__ == "__main__":
    sys.exit(main())
