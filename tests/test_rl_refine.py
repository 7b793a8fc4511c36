"""GRPO refinement: one step on a hand-made reward, the loss's log π, exact resume, DDP, bad input.

Every test uses a real ``diffusion-drive`` planner, made small (one decoder layer, d = 32) and
pre-trained for two steps on the session's tiny dataset, so that a GRPO step takes well under
a second here.
"""

from __future__ import annotations

import json
import os
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
import torch.multiprocessing as mp

from adr1.config import ConfigError
from adr1.data import DatasetStore
from adr1.data.clip import FUTURE
from adr1.planning.curate import curate
from adr1.planning.diffusion.diffusion_drive import DiffusionDriveConfig, DiffusionDrivePlanner
from adr1.planning.diffusion.train import train_diffusion_drive
from adr1.planning.ego_mlp import EgoMLPConfig, train_ego_mlp
from adr1.planning.observation import observations
from adr1.planning.registry import planner_by_name, pretraining
from adr1.reward import RewardBreakdown, RewardConfig
from adr1.rl import RefineConfig, group_advantages, grpo_step, load_critic, load_policy, rl_loss, sample_groups
from adr1.rl.batches import POLICY_STREAM, ScenarioSampler, stream_seed
from adr1.rl.metrics import CURVES_FILE
from adr1.rl.refine import REFINE_FILE, concat_chains, deterministic_chains, exploration_of, refine
from adr1.train.checkpoint import read_config
from adr1.train.distributed import DistributedContext
from adr1.train.metrics import METRICS_FILE
from helpers.ddp import free_port, leave_rank

SMALL = {"d_model": 32, "heads": 2, "layers": 1, "num_anchors": 4}
"""A diffusion-drive small enough for a test: the tiny preset's schedule and sampler, fewer and narrower layers."""
QUICK = RefineConfig(group=3, batch_size=2, steps=2, lr=1e-3, bc_group=2, checkpoint_every=1)
"""Two steps of two observations with three rollouts each."""


@pytest.fixture(scope="module")
def pretrained(tiny_dataset: DatasetStore, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A small diffusion-drive checkpoint, pre-trained for two imitation steps."""
    out = tmp_path_factory.mktemp("rl_policy") / "dd"
    config = replace(DiffusionDriveConfig.preset("tiny", grid=tiny_dataset.grid), **SMALL)
    train_diffusion_drive(tiny_dataset, out, config, replace(pretraining("diffusion-drive"), steps=2, batch_size=4), progress=False)
    return out


class HandReward:
    """A critic whose reward is the final lateral position y (m) of the candidate: further left is better."""

    name = "hand-made"
    flat = False
    """A flat critic rewards every candidate 0: every advantage is 0."""

    def score(self, history: object, trajectories: np.ndarray) -> RewardBreakdown:
        g = trajectories.shape[0]
        zeros = np.zeros((g, FUTURE))
        frames = {
            "collision_frames": zeros,
            "offroad_frames": zeros,
            "clearance_frames": zeros,
            "stability_frames": zeros,
            "ttc_frames": zeros,
            "collision_hits": zeros.astype(np.int64),
            "footprint_columns": zeros.astype(np.int64),
        }
        # Every penalty term is 0 and velocity weighs 0, so the total is the "progress" given: the final y.
        progress = np.zeros(g) if self.flat else trajectories[:, -1, 1]
        return RewardBreakdown.assemble(frames, np.zeros(g), progress, np.zeros(g), RewardConfig(velocity_weight=0.0))


class FlatReward(HandReward):
    flat = True


def _step_inputs(store: DatasetStore, pretrained: Path, config: RefineConfig) -> tuple:
    """Policy, frozen reference, optimiser, step 0's items, their observation and the seeds grpo_step samples them with."""
    policy = load_policy(pretrained).eval()
    reference = load_policy(pretrained).eval().requires_grad_(False)
    optimizer = torch.optim.AdamW(policy.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    items = ScenarioSampler(store, "train", config.seed).batch(0, config.batch_size)
    obs = observations([it.input for it in items])
    seeds = [stream_seed(config.seed, 0, i, POLICY_STREAM) for i in range(len(items))]
    return policy, reference, optimizer, items, obs, seeds


def test_one_grpo_step_moves_probability_toward_the_better_candidate(tiny_dataset: DatasetStore, pretrained: Path) -> None:
    # The paper's learning rate: AdamW's first step moves every weight by about lr, and a chain's density is sharp
    # (σ = 0.04 per coordinate), so at 1e-4 both chains' log π already fall.
    config = replace(QUICK, group=2, batch_size=1, bc_weight=0.0, lr=1e-5)
    policy, reference, optimizer, items, obs, seeds = _step_inputs(tiny_dataset, pretrained, config)
    chains = sample_groups(policy, obs, config.group, seeds, "test")
    final_y = chains.trajectories[0, :, -1, 1]
    assert final_y[0] != final_y[1]
    better, worse = int(final_y.argmax()), int(final_y.argmin())
    with torch.no_grad():
        before = policy.log_prob(obs, chains)[0]
    grpo_step(0, items, policy, reference, HandReward(), optimizer, config, DistributedContext(), torch.device("cpu"))
    with torch.no_grad():
        after = policy.log_prob(obs, chains)[0]
    assert after[better] > before[better]
    assert after[worse] < before[worse]


def test_the_loss_reads_the_policys_log_prob(tiny_dataset: DatasetStore, pretrained: Path) -> None:
    config = replace(QUICK, bc_weight=0.0)
    policy, reference, optimizer, items, obs, seeds = _step_inputs(tiny_dataset, pretrained, config)
    critic = load_critic("oracle", tiny_dataset)
    chains = sample_groups(policy, obs, config.group, seeds, "test", exploration_of(config))
    with torch.no_grad():
        log_probs = policy.log_prob(obs, chains, exploration_of(config)).double()
    rewards = np.stack([critic.score(it.history, chains.trajectories[i].double().numpy()).total for i, it in enumerate(items)])
    record = grpo_step(0, items, policy, reference, critic, optimizer, config, DistributedContext(), torch.device("cpu"))
    assert record["log_prob_mean"] == pytest.approx(float(log_probs.mean()), rel=1e-6)
    assert record["reward_mean"] == pytest.approx(float(rewards.mean()), rel=1e-12)
    assert record["l_rl"] == pytest.approx(float(rl_loss(log_probs, group_advantages(rewards))), rel=1e-5, abs=1e-6)
    assert record["loss"] == record["l_rl"] and record["l_bc"] is None


def test_every_step_scores_the_deterministic_plan_and_logs_the_anchor_choice(tiny_dataset: DatasetStore, pretrained: Path) -> None:
    config = replace(QUICK, bc_weight=0.0, anchor_temperature=2.0, eta=0.5, start_noise_scale=0.5)
    policy, reference, optimizer, items, obs, seeds = _step_inputs(tiny_dataset, pretrained, config)
    critic = load_critic("oracle", tiny_dataset)
    plans = policy.plan_batch([it.input for it in items])
    plan_rewards = [critic.score(it.history, plans[i : i + 1]).total[0] for i, it in enumerate(items)]
    chains = sample_groups(policy, obs, config.group, seeds, "test", exploration_of(config))
    distinct = [len(set(c.tolist())) for c in chains.choices]
    with torch.no_grad():
        entropy = policy.choice_entropy(obs, 2.0)
        log_probs = policy.log_prob(obs, chains, exploration_of(config))
    record = grpo_step(0, items, policy, reference, critic, optimizer, config, DistributedContext(), torch.device("cpu"))
    assert record["deterministic_reward"] == pytest.approx(float(np.mean(plan_rewards)), rel=1e-9)
    assert record["anchor_entropy"] == pytest.approx(float(entropy.mean()), rel=1e-5)
    assert record["distinct_anchors"] == float(np.mean(distinct))
    assert record["log_prob_mean"] == pytest.approx(float(log_probs.mean()), rel=1e-5)  # scored at the τ and η drawn with


def test_include_deterministic_makes_the_plan_member_g_plus_one(tiny_dataset: DatasetStore, pretrained: Path) -> None:
    config = replace(QUICK, bc_weight=0.0, include_deterministic=True, anchor_temperature=3.0, eta=1.5)
    policy, reference, optimizer, items, obs, seeds = _step_inputs(tiny_dataset, pretrained, config)
    critic = load_critic("oracle", tiny_dataset)
    explore = exploration_of(config)
    group = concat_chains(
        [sample_groups(policy, obs, config.group, seeds, "test", explore), deterministic_chains(policy, obs, "test")], dim=1
    )
    assert group.group == config.group + 1
    with torch.no_grad():
        log_probs = policy.log_prob(obs, group, explore).double()
    assert bool(torch.isfinite(log_probs).all())  # the η = 0 chain has a finite density under η = 1.5: σ is floored
    rewards = np.stack([critic.score(it.history, group.trajectories[i].double().numpy()).total for i, it in enumerate(items)])
    record = grpo_step(0, items, policy, reference, critic, optimizer, config, DistributedContext(), torch.device("cpu"))
    assert record["reward_mean"] == pytest.approx(float(rewards.mean()), rel=1e-12)
    assert record["deterministic_reward"] == pytest.approx(float(rewards[:, -1].mean()), rel=1e-12)
    assert record["log_prob_mean"] == pytest.approx(float(log_probs.mean()), rel=1e-5)
    assert record["l_rl"] == pytest.approx(float(rl_loss(log_probs, group_advantages(rewards))), rel=1e-5, abs=1e-6)


def test_the_entropy_bonus_alone_widens_the_anchor_choice(tiny_dataset: DatasetStore, pretrained: Path) -> None:
    # A flat critic gives every advantage 0, so L = -β H is all the step follows; the briefly pre-trained choice is
    # nearly uniform (H ≈ log 4), so its logits are spread first, to leave the entropy room to grow. Plain gradient
    # descent with a small step, so that the first-order change (+β |∇H|² lr) is what the step makes.
    config = replace(QUICK, bc_weight=0.0, entropy_weight=0.5, anchor_temperature=0.5)
    policy, reference, _, items, obs, _ = _step_inputs(tiny_dataset, pretrained, config)
    optimizer = torch.optim.SGD(policy.parameters(), lr=1e-4)
    with torch.no_grad():
        policy.confidence_head[2].weight.mul_(100.0)
        before = float(policy.choice_entropy(obs, 0.5).mean())
    record = grpo_step(0, items, policy, reference, FlatReward(), optimizer, config, DistributedContext(), torch.device("cpu"))
    assert record["l_rl"] == 0.0 and record["flat_groups"] == 1.0
    assert record["anchor_entropy"] == pytest.approx(before, rel=1e-6)
    assert record["loss"] == pytest.approx(-0.5 * before, rel=1e-6)
    with torch.no_grad():
        assert float(policy.choice_entropy(obs, 0.5).mean()) > before


def test_refine_writes_an_evaluable_checkpoint_and_resumes_exactly(tiny_dataset: DatasetStore, pretrained: Path, tmp_path: Path) -> None:
    whole = refine(pretrained, "constant-velocity", tiny_dataset, tmp_path / "whole", QUICK, progress=False)
    assert whole.step == 2 and whole.resumed_from == 0 and [r["step"] for r in whole.records] == [1, 2]
    for name in (REFINE_FILE, METRICS_FILE, CURVES_FILE):
        assert (tmp_path / "whole" / name).is_file(), name
    planner = planner_by_name(str(tmp_path / "whole"))
    assert isinstance(planner, DiffusionDrivePlanner)
    inputs = [it.input for it in ScenarioSampler(tiny_dataset, "train").batch(0, 2)]
    assert np.isfinite(planner.plan_batch(inputs)).all()
    assert read_config(tmp_path / "whole")["refine"]["policy"]["path"] == str(pretrained.resolve())
    assert not torch.equal(planner.state_dict()["trajectory_head.weight"], load_policy(pretrained).state_dict()["trajectory_head.weight"])

    half = refine(pretrained, "constant-velocity", tiny_dataset, tmp_path / "resumed", replace(QUICK, steps=1), progress=False)
    assert half.step == 1
    resumed = refine(pretrained, "constant-velocity", tiny_dataset, tmp_path / "resumed", QUICK, progress=False)
    assert resumed.resumed_from == 1
    assert resumed.records == whole.records
    meta = read_config(tmp_path / "whole")
    model = meta["files"]["model"]
    assert (tmp_path / "resumed" / model).read_bytes() == (tmp_path / "whole" / model).read_bytes()
    lines = (tmp_path / "resumed" / METRICS_FILE).read_text().splitlines()
    assert [json.loads(line) for line in lines] == whole.records

    with pytest.raises(ValueError, match=r"field refine\.config\.lr is 0\.001 there, 0\.01 now"):
        refine(pretrained, "constant-velocity", tiny_dataset, tmp_path / "resumed", replace(QUICK, lr=1e-2), progress=False)
    with pytest.raises(ValueError, match=r"field refine\.world_model is 'constant-velocity' there, 'copy-last' now"):
        refine(pretrained, "copy-last", tiny_dataset, tmp_path / "resumed", QUICK, progress=False)


DDP_RUNS: dict[str, dict] = {
    "reference-chains": {"bc": "reference-chains"},
    "expert-denoising": {"bc": "expert-denoising"},
    # Every option that reads the whole batch (batch standardisation, the shuffled null control) or changes the groups.
    "explore": {
        "shuffle_advantages": True,
        "advantage_norm": "batch",
        "advantage_std_floor": 0.1,
        "include_deterministic": True,
        "entropy_weight": 0.1,
        "anchor_temperature": 2.0,
        "eta": 0.5,
        "start_noise_scale": 0.5,
    },
}
"""The runs of the DDP test: overrides of its config."""


def _ddp_worker(rank: int, world: int, port: int, pretrained: str, data: str, out: str, config: dict) -> None:
    """One rank as torchrun starts it (its environment variables), refining once per run of DDP_RUNS; saves its final parameters."""
    import torch.distributed as dist

    torch.set_num_threads(1)
    os.environ.update(RANK=str(rank), LOCAL_RANK=str(rank), WORLD_SIZE=str(world), MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port))
    dist.init_process_group("gloo")
    try:
        for bc, overrides in DDP_RUNS.items():
            result = refine(pretrained, "oracle", data, Path(out) / bc, RefineConfig.from_dict({**config, **overrides}), progress=False)
            torch.save({k: v.detach().clone() for k, v in result.policy.state_dict().items()}, Path(out) / bc / f"rank{rank}.pt")
    finally:
        dist.destroy_process_group()
    leave_rank()


def test_two_gloo_ranks_end_where_one_process_on_the_full_batch_ends(tiny_dataset: DatasetStore, pretrained: Path, tmp_path: Path) -> None:
    # An odd batch, so the ranks hold 1 and 2 observations; the paper's learning rate.
    config = replace(QUICK, batch_size=3, lr=1e-5, checkpoint_every=2)
    out = tmp_path / "ddp"
    mp.spawn(_ddp_worker, args=(2, free_port(), str(pretrained), str(tiny_dataset.root), str(out), config.to_dict()), nprocs=2)
    for bc, overrides in DDP_RUNS.items():
        single = refine(pretrained, "oracle", tiny_dataset, tmp_path / f"single-{bc}", replace(config, **overrides), progress=False)
        ranks = [torch.load(out / bc / f"rank{r}.pt") for r in range(2)]
        for name, value in single.policy.state_dict().items():
            assert torch.equal(ranks[0][name], ranks[1][name]), (bc, name)
            # Sums over shards round differently from one batched sum, and AdamW divides a gradient by its own
            # size: a weight whose exact gradient is nearly 0 (an attention key bias, a conv tap on an input
            # channel that is almost always empty) turns that rounding into up to a step of lr. So each weight
            # may differ by less than one lr, and a tensor on average by 1 % of lr; a shard missing from the
            # all-reduce moves whole tensors by about lr.
            gap = (ranks[0][name] - value).abs()
            assert gap.max() < config.lr and gap.mean() < 0.01 * config.lr, (bc, name, float(gap.max()), float(gap.mean()))
        ddp_records = [json.loads(line) for line in (out / bc / METRICS_FILE).read_text().splitlines()]
        assert len(ddp_records) == len(single.records) == 2
        for a, b in zip(ddp_records, single.records):
            assert a.keys() == b.keys()
            for key in a:
                if a[key] is None or b[key] is None:  # a diagnostic undefined on this batch (no group to rank)
                    assert a[key] is b[key], (bc, key)
                    continue
                # Losses are sums of float32 log-densities of order 100: they agree to about 1e-5 of that.
                assert a[key] == pytest.approx(b[key], rel=1e-5, abs=1e-4), (bc, key)


def test_bad_input_is_refused_with_a_clear_error(tiny_dataset: DatasetStore, pretrained: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    with pytest.raises(FileNotFoundError, match="not a registered world model name"):
        refine(pretrained, "no-such-model", tiny_dataset, out, QUICK, progress=False)
    assert not out.exists()
    with pytest.raises(ValueError, match="is the --policy checkpoint"):
        refine(pretrained, "oracle", tiny_dataset, pretrained, QUICK, progress=False)

    ego_mlp = tmp_path / "ego_mlp"
    train_ego_mlp(tiny_dataset, ego_mlp, EgoMLPConfig(hidden=8, depth=1), replace(pretraining("ego-mlp"), steps=1), progress=False)
    with pytest.raises(ValueError, match=r"planner .ego-mlp. cannot be refined by GRPO: it needs a diffusion planner"):
        refine(ego_mlp, "oracle", tiny_dataset, out, QUICK, progress=False)

    val_only = DatasetStore.create(tmp_path / "val_only", tiny_dataset.grid, "val-only")
    val_only.add(tiny_dataset.load(tiny_dataset.entries("val")[0]["id"]), "val")
    with pytest.raises(ValueError, match=r"split 'train' holds no scenarios to refine on"):
        refine(pretrained, "oracle", val_only, out, QUICK, progress=False)

    broken = load_policy(pretrained).eval()
    with torch.no_grad():
        broken.trajectory_head.bias.fill_(float("nan"))
    items = ScenarioSampler(tiny_dataset, "train").batch(0, 1)
    with pytest.raises(
        ValueError,
        match=r"policy diffusion-drive sampling scenarios \['.*'\], observation 0: "
        r"trajectory 0 pose 0 field x is NaN or infinite",
    ):
        grpo_step(
            0,
            items,
            broken,
            broken,
            load_critic("oracle", tiny_dataset),
            torch.optim.AdamW(broken.parameters()),
            QUICK,
            DistributedContext(),
            torch.device("cpu"),
        )


def test_refine_runs_from_the_command_line(
    tiny_dataset: DatasetStore, pretrained: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from adr1.cli import main

    out = tmp_path / "cli"
    common = ["--policy", str(pretrained), "--world-model", "oracle", "--data", str(tiny_dataset.root), "--out", str(out)]
    small = [
        "--group",
        "2",
        "--batch-size",
        "1",
        "--anchor-temperature",
        "2",
        "--shuffle-advantages",
        "--ego-source",
        "commanded",
        "--quiet",
    ]
    assert main(["refine", *common, "--steps", "2", *small]) == 0
    printed = capsys.readouterr().out
    assert f"wrote refined planner checkpoint {out}" in printed and str(out / METRICS_FILE) in printed
    assert "resumed from" not in printed
    for name in ("config.json", METRICS_FILE, REFINE_FILE, CURVES_FILE):
        assert (out / name).is_file(), name
    records = [json.loads(line) for line in (out / METRICS_FILE).read_text().splitlines()]
    assert [r["step"] for r in records] == [1, 2] and all("deterministic_reward" in r and "anchor_entropy" in r for r in records)
    settings = json.loads((out / REFINE_FILE).read_text())["config"]
    assert settings["anchor_temperature"] == 2.0 and settings["shuffle_advantages"] is True and settings["eta"] is None
    assert settings["ego_source"] == "commanded" == json.loads((out / "config.json").read_text())["refine"]["config"]["ego_source"]

    assert main(["refine", *common, "--steps", "3", *small]) == 0
    printed = capsys.readouterr().out
    assert "resumed from step 2" in printed and f"wrote refined planner checkpoint {out}" in printed
    assert [json.loads(line)["step"] for line in (out / METRICS_FILE).read_text().splitlines()] == [1, 2, 3]

    with pytest.raises(SystemExit) as exited:
        main(["refine", "--help"])
    assert exited.value.code == 0
    help_text = capsys.readouterr().out
    shown = " ".join(help_text[help_text.index("GRPO settings (RefineConfig):") :].split())  # argparse wraps the help text
    for flag, default in (
        ("--shuffle-advantages", "False"),
        ("--advantage-norm {group,batch}", "group"),
        ("--advantage-std-floor", "0.0"),
        ("--anchor-temperature", "2.0"),
        ("--entropy-weight", "0.0"),
        ("--start-noise-scale", "0.5"),
        ("--eta X", "None"),
        ("--include-deterministic", "False"),
    ):
        assert flag in shown, flag
        after = shown[shown.index(flag) :]
        assert f"(default: {default})" in after[: after.index("--", 2)], flag

    assert main(["refine", *common, "--steps", "1", "--anchor-temperature", "0", "--quiet"]) == 2
    captured = capsys.readouterr()
    lines = [line for line in captured.err.splitlines() if line.strip()]
    assert len(lines) == 1 and "--anchor-temperature" in lines[0] and "positive" in lines[0], captured.err


def test_curated_train_scenarios_are_those_the_curation_keeps(tiny_dataset: DatasetStore, tmp_path: Path) -> None:
    root = tmp_path / "data"
    shutil.copytree(tiny_dataset.root, root)
    store = DatasetStore.open(root)
    with pytest.raises(ValueError, match=r"no curation of split 'train'.*adr1 curate --data .* --splits train"):
        ScenarioSampler(store, "train", curated=True)
    kept = curate(store, ("train",), progress=False, announce=lambda _: None)["splits"]["train"]["kept_ids"]
    if kept:
        assert ScenarioSampler(store, "train", curated=True).ids == kept
    else:  # the rule may keep nothing of three small logs: then there is nothing to refine on, and it says so
        with pytest.raises(ValueError, match="holds no scenarios"):
            ScenarioSampler(store, "train", curated=True)
    assert len(ScenarioSampler(store, "train").ids) == sum(e["kind"] == "scenario" for e in store.entries("train"))


def test_the_critic_fields_of_a_refine_config_are_checked() -> None:
    for fields, name in (
        ({"horizon": 5}, "horizon"),
        ({"frames": 8, "horizon": 7}, "horizon"),
        ({"reward": "mine"}, "reward"),
        ({"aggregation": "product"}, "aggregation"),
        ({"train_scenarios": "hard"}, "train_scenarios"),
        ({"tracked": "yes"}, "tracked"),
    ):
        with pytest.raises(ConfigError, match=name):
            RefineConfig(**fields)
    assert RefineConfig(frames=8, horizon=8).horizon == 8
    assert RewardConfig.preset("six-terms").effective_weights["ttc"] == 0.0 and RewardConfig.preset("six-terms").contact_margin == 0.0
    assert RewardConfig.preset("paper", aggregation="gated") == RewardConfig.paper(aggregation="gated")
