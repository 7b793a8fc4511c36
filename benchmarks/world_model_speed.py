"""Speed and size of the world model: imagination, training steps, parameter counts.

    python benchmarks/world_model_speed.py --checkpoint runs/demo/world_models/iwm --clips runs/demo/counterfactual/rfb \
        --out docs/benchmarks/world_model_speed.md

Imagination is ``imagine`` as the critic calls it (G trajectories in one call), timed with the
KV-cached rollout (``ImpartialWorldModel.cached_rollout``, the default) against the reference
rollout that re-decodes every earlier frame (``cached_rollout=False``), on the same inputs in
the same process, taking turns; the table also says whether both gave the same futures and how
many distinct frames the tokenizer decoded. The class reduction of the decoded logits is timed
both ways (``argmax`` over the ``[N, C, X, Y, Z]`` view, ``max`` in the decoder's memory order) on
the same logits. Training steps: the tokenizer (batch 8) and the forecaster's real step
(``train-world-model``'s own step: its loss with scheduled sampling at its maximum and the
fidelity loss at its full weight, clipped AdamW update) at batch 4 and 8. The ``paper`` presets
are built and counted; ``--paper-step`` also times one forward/backward of each at batch 1.
``--threads`` sets torch's intra-op threads.
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from adr1.data.store import DatasetStore
from adr1.occupancy.classes import FREE
from adr1.train.distributed import DistributedContext
from adr1.world_model import History, Imagination
from adr1.world_model.checkpoint import load_iwm
from adr1.world_model.iwm import ImpartialWorldModel
from adr1.world_model.presets import WORLD_MODEL_TRAINING, forecaster_preset, tokenizer_preset
from adr1.world_model.tokenizer import SceneTokenizer, parameter_count
from adr1.world_model.tokens import TokenTable, clip_frames
from adr1.world_model.train_world_model import TrainingData, _ForecasterTrainer
from report import command_line, load_average, machine_line, report_text, write_report
from timing import median_time, median_times
from tokenizer_speed import step_seconds as tokenizer_step_seconds


def _trajectories(g: int, rng: np.random.Generator) -> np.ndarray:
    """float[G, 6, 3]: G plausible plans (forward speeds 2..12 m/s, gentle curves), anchor frame."""
    t = 0.5 * np.arange(1, 7)
    trajectories = np.zeros((g, 6, 3))
    trajectories[..., 0] = rng.uniform(2, 12, (g, 1)) * t
    trajectories[..., 1] = rng.uniform(-1, 1, (g, 1)) * t**2
    return trajectories


def _imagine(model: ImpartialWorldModel, history: History, trajectories: np.ndarray, cached: bool) -> Imagination:
    model.cached_rollout = cached
    try:
        return model.imagine(history, trajectories)
    finally:
        model.cached_rollout = True


def _decode_in_chunks(model: ImpartialWorldModel, frames: torch.Tensor, size: int) -> None:
    model.decode_batch = size
    model.decode(frames)


def rollout_speed(model: ImpartialWorldModel, history: History, groups: tuple[int, ...], repeats: int) -> list[str]:
    """Rows of ``imagine`` with and without the rollout cache for each G, and the rollout (forecaster) alone."""
    lines = [
        "| G | imagine, cached (s) | imagine, `cached_rollout=False` (s) | speed-up | rollout alone, cached / uncached (s) "
        f"| the prior ({model.config.prior}): warp + encode (s) | same futures | frames decoded |",
        "|---|---|---|---|---|---|---|---|",
    ]
    rng = np.random.default_rng(0)
    tokens = model.encode_history(history)
    decoded: list[torch.Tensor] = []
    for g in groups:
        trajectories = _trajectories(g, rng)
        new, old = median_times(
            [lambda: _imagine(model, history, trajectories, True), lambda: _imagine(model, history, trajectories, False)], repeats
        )
        poses = torch.from_numpy(trajectories).float()
        batch = tokens[None].expand(g, -1, -1, -1)
        codes = (model.motion_prior(history, trajectories) or (None, None))[1]
        (prior_s,) = median_times([lambda: model.motion_prior(history, trajectories)], repeats)
        roll_new, roll_old = median_times(
            [lambda: model.rollout(batch, poses, True, codes), lambda: model.rollout(batch, poses, False, codes)], repeats
        )
        a, b = _imagine(model, history, trajectories, True), _imagine(model, history, trajectories, False)
        same = np.array_equal(a.semantics, b.semantics) and np.array_equal(a.ego, b.ego)
        frames = model.rollout(batch, poses, prior_codes=codes).flatten(0, 1)
        distinct = len(torch.unique(frames.flatten(1), dim=0))
        decoded.append(frames)
        lines.append(
            f"| {g} | {new:.2f} | {old:.2f} | {old / new:.2f}× | {roll_new:.2f} / {roll_old:.2f} ({roll_old / roll_new:.2f}×) "
            f"| {prior_s if codes is not None else 0:.2f} | {'yes' if same else 'NO'} | {distinct} of {len(frames)} |"
        )
    with torch.no_grad():
        class_logits, _ = model.tokenizer.decode(model.latents(torch.cat(decoded)[:16]))
    strided, ordered = median_times(
        [lambda: class_logits.argmax(dim=1), lambda: class_logits.permute(0, 1, 4, 2, 3).max(dim=1).indices], repeats
    )
    every = torch.cat(decoded)
    default = model.decode_batch
    small, large = median_times([lambda: _decode_in_chunks(model, every, default), lambda: _decode_in_chunks(model, every, 16)], repeats)
    model.decode_batch = default
    lines += [
        "",
        f"Decoding those {len(every)} frames {default} at a time (`decode_batch`, the default) {small:.2f} s, "
        f"16 at a time {large:.2f} s ({large / small:.2f}×).",
        "",
        f"Class ids of {len(class_logits)} decoded frames: `argmax` over the `[N, C, X, Y, Z]` view {1000 * strided:.0f} ms, "
        f"`max` in the decoder's memory order `[N, C, Z, X, Y]` {1000 * ordered:.0f} ms ({strided / ordered:.1f}×; "
        "`decode` uses the latter, the same first maximal class).",
    ]
    return lines


def training_steps(store: DatasetStore, repeats: int, model: ImpartialWorldModel | None = None) -> list[str]:
    """Seconds per training step of the tiny tokenizer and of ``model``'s forecaster (default: tiny at initialisation) on ``store``."""
    tokenizer = SceneTokenizer(tokenizer_preset("tiny"))
    split = max(store.splits(), key=store.splits().get)
    lines = [
        f"- tokenizer, batch 8: {tokenizer_step_seconds(store, split, repeats):.2f} s per step "
        "(the trainer's real step, loss and optimiser included; ratios: `benchmarks/tokenizer_speed.py`)"
    ]
    return lines + forecaster_steps(model or ImpartialWorldModel(tokenizer, forecaster_preset("tiny")), store, repeats)


def forecaster_steps(model: ImpartialWorldModel, store: DatasetStore, repeats: int, clips: int = 8) -> list[str]:
    """Seconds per real training step of ``model``'s forecaster (``train-world-model``'s step) on the first ``clips`` clips."""
    rows = [store.load_clip(e["id"]) for e in store.entries()[:clips]]
    frames = [clip_frames(c, model.frame) for c in rows]
    codes = [[model.tokenizer.codes(s, e).numpy().astype(np.int16) for s, e in ((f[0], f[1]), (f[2], f[3]))] for f in frames]
    table = TokenTable(
        ids=np.array([c.id for c in rows]),
        tokens=np.stack([c[0] for c in codes]),
        prior=np.stack([c[1] for c in codes]),
        poses=np.stack([np.asarray(c.ego_poses, dtype=np.float32) for c in rows]),
    )
    lines = []
    for batch in (4, 8):
        settings = replace(WORLD_MODEL_TRAINING, batch_size=batch, steps=100)
        trainer = _ForecasterTrainer(
            model, model.config, settings, TrainingData(table, None, 1.0, 0), {}, DistributedContext(), torch.device("cpu"), "speed"
        )
        trainer.begin(0)
        optimizer = settings.make_optimizer(list(trainer.parameters()))
        step = settings.steps - 1  # past both ramps: scheduled sampling at its maximum, the fidelity loss at full weight
        seconds = median_time(lambda: trainer.train_step(step, optimizer), repeats)
        with torch.no_grad():
            history = model.latents(torch.from_numpy(table.tokens[:batch, : model.config.history].astype(np.int64)))
            poses = torch.from_numpy(table.poses[:batch, model.config.history :])
            encode = median_time(lambda: model.forecaster.encode(history, poses), repeats)
        lines.append(
            f"- forecaster, batch {batch} (scheduled sampling {model.config.scheduled_sampling_max}, fidelity on "
            f"{model.config.fidelity_frames or model.config.future} frame(s) per clip): {seconds:.2f} s per step; "
            f"the second encoding of the history that scheduled sampling no longer runs took {encode:.2f} s "
            f"(without the shared encoding a step would take about {(seconds + encode) / seconds:.2f}× as long)"
        )
    model.eval()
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
            model.training_losses(codes, poses, 0.0, [torch.Generator()], prior_codes=codes[:, 4:])["total"].backward()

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
    parser.add_argument("--groups", type=int, nargs="+", default=[8, 32], help="G, the trajectories of one imagine call")
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    parser.add_argument("--paper-step", action="store_true")
    parser.add_argument("--out", type=Path, default=Path("docs/benchmarks/world_model_speed.md"))
    args = parser.parse_args(argv)
    load = load_average()
    torch.set_num_threads(args.threads)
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
        + f" on clip `{clip.id}` (H = 4 history frames → F = 6 imagined frames, decoded to the 100×100×8 grid), "
        f"{args.threads} torch thread(s), median of {args.repeats} after a warm-up:",
        "",
        *rollout_speed(model, History.from_clip(clip).in_frame(model.frame), tuple(args.groups), args.repeats),
        "",
        "Training steps (tiny" + (f"; the forecaster of `{args.checkpoint}`" if args.checkpoint else "") + "):",
        "",
        *training_steps(store, args.repeats, model if args.checkpoint else None),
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
