"""Does the critic's reward rank candidate plans as the PDM score does? The alignment table of docs/refine.md.

    python benchmarks/reward_alignment.py --demo runs/demo --out docs/benchmarks/reward_alignment.md

For up to ``--scenarios`` scenarios of the train split and of the curated test split of a finished
demo, the IL diffusion-drive policy samples ``--group`` stochastic chains per scenario exactly as
GRPO does (seeded per scenario), and every critic variant below rewards them with the oracle (the
true future, so only the reward is judged); the same plans are PDM-scored against the true future.
Reported per variant and split (:mod:`adr1.rl.alignment`): the share of PDM at-fault collisions and
drivable-area failures the reward penalises (recall), the false-alarm shares, and the mean
within-group Spearman correlation of reward and PDMS, each with a 95 % bootstrap interval over logs.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from adr1.data.store import DatasetStore
from adr1.planning.curation import read_curation
from adr1.planning.interface import PlannerInput
from adr1.planning.observation import observations
from adr1.planning.pdm import score_trajectories
from adr1.planning.reference import ProgressReferences
from adr1.planning.scene import PDMScene
from adr1.reward import RewardConfig
from adr1.rl.alignment import AlignmentCounts
from adr1.rl.batches import POLICY_STREAM, stream_seed
from adr1.rl.critics import WorldModelCritic
from adr1.rl.refine import load_policy, sample_groups
from adr1.stats.bootstrap import ratio_interval
from adr1.world_model.protocol import History, load_world_model
from report import command_line, load_average, machine_line, report_text, write_report

SIX_TERMS = {"ttc_weight": 0.0, "comfort_weight": 0.0}
BOX = {"contact_margin": 0.0}


@dataclass(frozen=True)
class Variant:
    """A critic setting: its reward and how it reads the plan."""

    name: str
    reward: RewardConfig
    horizon: int
    tracked: bool


VARIANTS: tuple[Variant, ...] = (
    Variant("six terms, plan poses 1-6, box as it is (before)", RewardConfig(**SIX_TERMS, **BOX), 6, False),
    Variant("six terms, plan poses 1-8 (7-8 extrapolated)", RewardConfig(**SIX_TERMS, **BOX), 8, False),
    Variant("six terms, tracked poses 1-8", RewardConfig(**SIX_TERMS, **BOX), 8, True),
    Variant("six terms, tracked 1-8, half-voxel margin", RewardConfig(**SIX_TERMS), 8, True),
    Variant("+ TTC and comfort (the default)", RewardConfig(), 8, True),
    Variant("+ TTC and comfort, gated like PDMS", RewardConfig(aggregation="gated"), 8, True),
)


def split_ids(store: DatasetStore, split: str, limit: int) -> list[str]:
    """The first ``limit`` scenario ids of ``train``, or of the curated ``test`` split."""
    if split == "train":
        ids = [e["id"] for e in store.entries("train") if e["kind"] == "scenario"]
    else:
        curation = read_curation(store)
        if curation is None:
            raise SystemExit(f"{store.root}: no curation.json; run the demo's generate stage first")
        ids = list(curation["splits"]["test"]["kept_ids"])
    return ids[:limit]


def measure(demo: Path, split: str, limit: int, group: int, seed: int) -> dict[str, dict[str, AlignmentCounts]]:
    """Per variant name, per log: the alignment counts of ``split``."""
    store = DatasetStore.open(demo / "data")
    policy = load_policy(demo / "policies" / "diffusion-drive")
    oracle = load_world_model("oracle", data=store, frame="anchor")
    critics = {v.name: WorldModelCritic(oracle, v.reward, horizon=v.horizon, tracked=v.tracked) for v in VARIANTS}
    references = ProgressReferences()
    log_of = {e["id"]: str(e.get("log", e["id"])) for e in store.entries()}
    counts: dict[str, dict[str, AlignmentCounts]] = {v.name: {} for v in VARIANTS}
    for n, sid in enumerate(tqdm(split_ids(store, split, limit), desc=f"alignment on {split}", unit="scenario")):
        scenario = store.load_scenario(sid)
        obs = observations([PlannerInput.from_scenario(scenario)], torch.device("cpu"))
        chains = sample_groups(policy, obs, group, [stream_seed(seed, n, 0, POLICY_STREAM)], f"scenario {sid}")
        plans = chains.trajectories[0].double().numpy()
        scene = PDMScene.from_scenario(scenario)
        pdm = score_trajectories(scenario, plans, references.of(scenario, scene), scene=scene)
        history = History.from_clip(scenario.clip)
        for name, critic in critics.items():
            counts[name].setdefault(log_of[sid], AlignmentCounts()).add_group(critic.score(history, plans), pdm)
    return counts


def cell(per_log: dict[str, AlignmentCounts], part: str, whole: str) -> str:
    """``value [low, high]`` (×100 for shares) of Σ part / Σ whole over logs."""
    logs = list(per_log.values())
    num = np.array([float(getattr(c, part)) for c in logs])
    den = np.array([float(getattr(c, whole)) for c in logs])
    if den.sum() == 0:
        return "n/a"
    scale = 1.0 if part == "spearman_sum" else 100.0
    iv = ratio_interval(num, den).scaled(scale)
    digits = 2 if scale == 1.0 else 0
    return f"{iv.value:.{digits}f} [{iv.low:.{digits}f}, {iv.high:.{digits}f}]"


def table(counts: dict[str, dict[str, AlignmentCounts]]) -> list[str]:
    """One Markdown row per variant."""
    lines = [
        "| reward | collision recall % | DA recall % | collision false alarms % | DA false alarms % | Spearman | "
        "collisions / DA failures / plans |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, per_log in counts.items():
        total = sum(per_log.values(), AlignmentCounts())
        lines.append(
            f"| {name} | {cell(per_log, 'collisions_seen', 'collisions')} | {cell(per_log, 'offroad_seen', 'offroad')} | "
            f"{cell(per_log, 'false_collisions', 'collision_free')} | {cell(per_log, 'false_offroad', 'on_road')} | "
            f"{cell(per_log, 'spearman_sum', 'ranked_groups')} | {total.collisions} / {total.offroad} / {total.candidates} |"
        )
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--demo", type=Path, default=Path("runs/demo"))
    parser.add_argument("--out", type=Path, default=Path("docs/benchmarks/reward_alignment.md"))
    parser.add_argument("--scenarios", type=int, default=120, help="scenarios per split (default: 120)")
    parser.add_argument("--group", type=int, default=16, help="chains sampled per scenario (default: 16)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    load = load_average()
    body = [
        f"Oracle critic (the true future) on plans sampled from the IL diffusion-drive policy of `{args.demo}`: "
        f"{args.group} stochastic chains per scenario, as GRPO samples them, on up to {args.scenarios} scenarios of each split. "
        "Recall: the share of the plans with a PDM at-fault collision (drivable-area failure) whose reward has a collision "
        "(off-road) penalty; false alarms: the share of the plans without one that are penalised anyway; Spearman: the mean "
        "within-group rank correlation of the reward and PDMS. Brackets: 95 % bootstrap intervals over logs.",
    ]
    for split, title in (("train", "Train scenarios (uncurated)"), ("test", "Held-out test scenarios (curated split)")):
        body += ["", f"## {title}", "", *table(measure(args.demo, split, args.scenarios, args.group, args.seed))]

    write_report(args.out, report_text("Reward alignment with the PDM score", body, machine_line(load), command_line(__file__, argv)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
