"""Speed and size of the world model: imagined rollouts per second, training steps, parameter counts.

    python benchmarks/world_model_speed.py --checkpoint runs/iwm/iwm --clips runs/main/counterfactual/rfb \
        --out docs/benchmarks/world_model_speed.md

Rollouts per second are for ``imagine`` with G = 8 and G = 64 trajectories in one call, against
the baseline of the same G rollouts imagined one call at a time (G = 1), in the same process.
Training steps are timed for the tokenizer (batch 8) and the forecaster (batch 4 and 8, with
scheduled sampling and the fidelity loss on) at ``tiny``. The ``paper`` presets are built and
counted; ``--paper-step`` also times one forward/backward of each at batch 1 on this CPU.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from adr1.data.store import DatasetStore
from adr1.occupancy.classes import FREE
from adr1.world_model import History
from adr1.world_model.checkpoint import load_iwm
from adr1.world_model.iwm import ImpartialWorldModel
from adr1.world_model.presets import forecaster_preset, tokenizer_preset
from adr1.world_model.tokenizer import SceneTokenizer, parameter_count
from report import command_line, load_average, machine_line, report_text, write_report
from timing import median_time, median_times
from tokenizer_speed import step_seconds as tokenizer_step_seconds


def rollout_speed(model: ImpartialWorldModel, history: History, groups: tuple[int, ...], repeats: int) -> list[str]:
    lines = [
        "| G | one call for all G (s) | G calls of one rollout (s) | rollouts/s batched | rollouts/s one by one | speed-up |",
        "|---|---|---|---|---|---|",
    ]
    rng = np.random.default_rng(0)
    for g in groups:
        t = 0.5 * np.arange(1, 7)
        trajectories = np.zeros((g, 6, 3))
        trajectories[..., 0] = rng.uniform(2, 12, (g, 1)) * t
        trajectories[..., 1] = rng.uniform(-1, 1, (g, 1)) * t**2
        batched, single = median_times(
            [lambda: model.imagine(history, trajectories), lambda: [model.imagine(history, trajectories[i : i + 1]) for i in range(g)]],
            repeats,
        )
        lines.append(f"| {g} | {batched:.2f} | {single:.2f} | {g / batched:.2f} | {g / single:.2f} | {single / batched:.2f}× |")
    return lines


def training_steps(store: DatasetStore, repeats: int) -> list[str]:
    """Seconds per training step of the tiny tokenizer and forecaster on real frames of ``store``."""
    tokenizer = SceneTokenizer(tokenizer_preset("tiny"))
    clip = store.load_clip(store.entries()[0]["id"])
    split = max(store.splits(), key=store.splits().get)
    lines = [
        f"- tokenizer, batch 8: {tokenizer_step_seconds(store, split, repeats):.2f} s per step "
        "(the trainer's real step, loss and optimiser included; ratios: `benchmarks/tokenizer_speed.py`)"
    ]
    model = ImpartialWorldModel(tokenizer, forecaster_preset("tiny"))
    fopt = torch.optim.AdamW(model.forecaster.parameters())
    with torch.no_grad():
        codes = model.tokenizer.encode(torch.from_numpy(clip.semantics.astype(np.int64)), torch.from_numpy(clip.ego))[1]
    poses = torch.from_numpy(np.asarray(clip.ego_poses[clip.history :], dtype=np.float32))
    for batch in (4, 8):
        tokens, future = codes[None].expand(batch, -1, -1, -1), poses[None].expand(batch, -1, -1)

        def forecaster_step() -> None:
            parts = model.training_losses(tokens, future, 0.5, [torch.Generator().manual_seed(i) for i in range(batch)])
            fopt.zero_grad()
            parts["total"].backward()
            fopt.step()

        lines.append(
            f"- forecaster, batch {batch} (scheduled sampling 0.5, fidelity on 1 frame per clip): "
            f"{median_time(forecaster_step, repeats):.2f} s per step"
        )
    return lines


def paper_presets(step: bool) -> list[str]:
    tokenizer = SceneTokenizer(tokenizer_preset("paper"))
    tokenizer_parameters = parameter_count(tokenizer)  # counted before the IWM freezes the tokenizer
    model = ImpartialWorldModel(tokenizer, forecaster_preset("paper"))
    lines = [
        f"- paper tokenizer: {tokenizer_parameters:,} parameters (latent {tokenizer.config.latent_shape})",
        f"- paper forecaster: {parameter_count(model.forecaster):,} parameters "
        f"({model.forecaster.token_shape[0]}×{model.forecaster.token_shape[1]} tokens per frame)",
    ]
    if step:
        grid = tokenizer.config.grid
        sem = torch.full((1, *grid.shape), FREE, dtype=torch.long)
        sem[..., 0] = 11
        ego = torch.zeros((1, *grid.shape), dtype=torch.bool)
        codes = torch.zeros((1, 10, *tokenizer.config.latent_shape), dtype=torch.long)
        poses = torch.zeros((1, 6, 3))
        poses[..., 0] = torch.arange(1, 7) * 2.0

        def tokenizer_step() -> None:
            class_logits, ego_logits, _, vq = tokenizer(sem, ego)
            (class_logits.float().logsumexp(1).mean() + ego_logits.mean() + vq).backward()

        def forecaster_step() -> None:
            model.training_losses(codes, poses, 0.0, [torch.Generator()])["total"].backward()

        lines += [
            f"- paper tokenizer, one forward/backward at batch 1 on this CPU: {median_time(tokenizer_step, 1):.1f} s",
            f"- paper forecaster, one forward/backward at batch 1 on this CPU: {median_time(forecaster_step, 1):.1f} s",
        ]
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--checkpoint", type=Path, help="a trained world model (default: a tiny model at initialisation)")
    parser.add_argument("--clips", type=Path, default=Path("runs/main/counterfactual/rfb"))
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--paper-step", action="store_true")
    parser.add_argument("--out", type=Path, default=Path("docs/benchmarks/world_model_speed.md"))
    args = parser.parse_args(argv)
    load = load_average()
    torch.manual_seed(0)
    store = DatasetStore.open(args.clips)
    clip = store.load_clip(store.entries()[0]["id"])
    model = (
        load_iwm(args.checkpoint)
        if args.checkpoint
        else ImpartialWorldModel(SceneTokenizer(tokenizer_preset("tiny")), forecaster_preset("tiny")).eval()
    )
    body = [
        "Rollouts of the tiny world model "
        + (f"`{args.checkpoint}`" if args.checkpoint else "(at initialisation)")
        + f" on clip `{clip.id}` (H = 4 history frames → F = 6 imagined frames, decoded to the 100×100×8 grid):",
        "",
        *rollout_speed(model, History.from_clip(clip), (8, 64), args.repeats),
        "",
        "Training steps (tiny):",
        "",
        *training_steps(store, args.repeats),
        "",
        "Paper presets:",
        "",
        *paper_presets(args.paper_step),
        "",
        "I²-World reports 2.9 GB of training memory and 37 FPS for forecasting on a GPU; no GPU was lent to this "
        "measurement, so the paper preset's GPU time and memory are not measured here.",
    ]
    write_report(
        args.out, report_text("World-model speed", body, machine_line(load, {"torch": torch.__version__}), command_line(__file__, argv))
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
