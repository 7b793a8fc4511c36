"""Speed of the scene tokenizer's training step, as ratios on identical inputs in one process.

    python benchmarks/tokenizer_speed.py --data runs/demo/data --out docs/benchmarks/tokenizer_speed.md

Every variant is the trainer's real ``train_step`` (:class:`adr1.world_model.train_tokenizer._TokenizerTrainer`:
sampling the batch, forward, the real loss, backward, AdamW step, codebook usage and accuracy) at
the ``tiny`` preset, batch 8, on the store's ``train`` frames; the variants start from the same
weights and take turns on the same steps, so the batches are identical:

- ``baseline``: the train step of the git revision ``--baseline`` (its ``train_tokenizer.py``,
  ``losses.py`` and ``tokenizer.py`` read from git and run here: its clip cache of 16, its loss,
  its convolution head, its strided argmax);
- ``sort``: this tree with the exact Lovász option (``lovasz="sort"``);
- ``histogram``: this tree as it trains by default (``lovasz="histogram"``, K bins).

The first steps of a run read clips (the demo's 120 steps draw 960 of 3600 frames, so most
batches hit a clip read before with this tree's cache and almost none with a cache of 16); the
sampler alone is timed over ``--sampler-steps`` steps for both. The Lovász histogram's error is
measured on one real batch: the loss value against the bound 2/K, and the gradient over every
parameter against the sorted one; ``--quality-steps`` trains the three variants side by side and
compares their reconstruction of validation frames.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
import types
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import torch

from adr1.data.store import DatasetStore
from adr1.train.distributed import DistributedContext
from adr1.world_model import train_tokenizer as current
from adr1.world_model.losses import LOVASZ_BINS, tokenizer_loss
from adr1.world_model.presets import TOKENIZER_TRAINING, tokenizer_preset
from adr1.world_model.tokenizer_quality import reconstruction_quality
from report import command_line, load_average, machine_line, report_text, write_report
from timing import median_times

ROOT = Path(__file__).resolve().parents[1]


def module_at(revision: str, path: str, name: str) -> types.ModuleType:
    """The module ``path`` of git ``revision``, executed here under ``name`` (its imports resolve to this tree)."""
    source = subprocess.run(["git", "show", f"{revision}:{path}"], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    module = types.ModuleType(name)
    module.__file__ = f"{revision}:{path}"
    sys.modules[name] = module
    exec(compile(source, module.__file__, "exec"), module.__dict__)
    return module


def baseline_module(revision: str) -> types.ModuleType:
    """``train_tokenizer`` of ``revision`` with the ``tokenizer_loss`` and ``SceneTokenizer`` of that revision."""
    losses = module_at(revision, "src/adr1/world_model/losses.py", "baseline_losses")
    tokenizer = module_at(revision, "src/adr1/world_model/tokenizer.py", "baseline_tokenizer")
    module = module_at(revision, "src/adr1/world_model/train_tokenizer.py", "baseline_train_tokenizer")
    module.tokenizer_loss, module.SceneTokenizer = losses.tokenizer_loss, tokenizer.SceneTokenizer
    return module


class Variant:
    """One trainer and its optimiser; :meth:`step` runs its next real training step."""

    def __init__(self, module: types.ModuleType, store: DatasetStore, split: str, batch: int, out: Path, **options: Any) -> None:
        settings = replace(TOKENIZER_TRAINING, batch_size=batch)
        sampler = module.FrameSampler(store, split, settings.seed)
        ctx = DistributedContext.setup()
        self.trainer = module._TokenizerTrainer(
            tokenizer_preset("tiny"), sampler, [], settings, split, out, ctx, torch.device("cpu"), **options
        )
        self.trainer.begin(0)
        self.optimizer = settings.make_optimizer(self.trainer.parameters())
        self.next = 0

    def step(self) -> None:
        torch.manual_seed(self.next)  # every variant's step s draws the same random numbers (k-means, dead codes)
        self.trainer.train_step(self.next, self.optimizer)
        self.next += 1


def step_seconds(store: DatasetStore, split: str, repeats: int, batch: int = 8) -> float:
    """Median seconds of this tree's real tokenizer training step (``tiny``, default options) after one warm-up step."""
    with tempfile.TemporaryDirectory() as out:
        variant = Variant(current, store, split, batch, Path(out))
        return median_times([variant.step], repeats)[0]


def thread_lines(store: DatasetStore, split: str, repeats: int, batch: int, out: Path) -> list[str]:
    variant = Variant(current, store, split, batch, out)

    def at(threads: int) -> Callable[[], None]:
        def run() -> None:
            torch.set_num_threads(threads)
            variant.step()

        return run

    one, two = median_times([at(1), at(2)], repeats)
    return [
        f"- this tree's step at 1 torch thread: {one:.2f} s, at 2 threads: {two:.2f} s (2 / 1: {two / one:.2f})",
    ]


def step_lines(revision: str, store: DatasetStore, split: str, repeats: int, batch: int, out: Path) -> list[str]:
    baseline = Variant(baseline_module(revision), store, split, batch, out / "baseline")
    sort = Variant(current, store, split, batch, out / "sort", lovasz="sort")
    histogram = Variant(current, store, split, batch, out / "histogram", lovasz="histogram")
    old, exact, fast = median_times([baseline.step, sort.step, histogram.step], repeats)
    return [
        "| variant | s per step (median) | / baseline |",
        "|---|---|---|",
        f"| baseline (`{revision}`) | {old:.2f} | 1.00 |",
        f'| this tree, `lovasz="sort"` (exact) | {exact:.2f} | {exact / old:.2f} |',
        f'| this tree, `lovasz="histogram"` (K = {LOVASZ_BINS}, default) | {fast:.2f} | {fast / old:.2f} |',
        "",
        f"Speed-up of the default step over the baseline: {old / fast:.2f}×; of the histogram over the exact sort: {exact / fast:.2f}×.",
    ]


def sampler_lines(revision: str, store: DatasetStore, split: str, steps: int, batch: int) -> list[str]:
    times = []
    for module in (baseline_module(revision), current):
        sampler = module.FrameSampler(store, split, TOKENIZER_TRAINING.seed)
        start = time.perf_counter()
        for step in range(steps):
            sampler.batch(step, batch)
        times.append(time.perf_counter() - start)
    old, new = times
    return [f"- drawing {steps} batches of {batch} (a fresh sampler): baseline {old:.1f} s, this tree {new:.1f} s ({new / old:.2f})"]


def histogram_error_lines(store: DatasetStore, split: str, batch: int, out: Path, warm_steps: int) -> list[str]:
    """Loss and gradient of the histogram against the sort on one real batch, after ``warm_steps`` training steps."""
    variant = Variant(current, store, split, batch, out)
    for _ in range(warm_steps):
        variant.step()
    trainer = variant.trainer
    frames = trainer.sampler.batch(10_000, batch)
    class_logits, ego_logits, _, vq = trainer.model(frames["semantics"], frames["ego"])
    results = {}
    for mode in ("sort", "histogram"):
        parts = tokenizer_loss(
            class_logits, ego_logits, vq, frames["semantics"], frames["ego"], frames["valid"], trainer.config, lovasz=mode
        )
        grads = torch.autograd.grad(parts["total"], list(trainer.model.parameters()), retain_graph=True, allow_unused=True)
        flat = torch.cat([g.reshape(-1) for g in grads if g is not None])
        results[mode] = (float(parts["lovasz"].detach()), flat)
    (exact, g_exact), (approx, g_approx) = results["sort"], results["histogram"]
    relative = float((g_approx - g_exact).norm() / g_exact.norm())
    cosine = float(torch.nn.functional.cosine_similarity(g_approx, g_exact, dim=0))
    return [
        f"- after {warm_steps} steps, on a batch of {batch} real frames: Lovász term {exact:.5f} (sort) vs {approx:.5f} (histogram), "
        f"difference {abs(approx - exact):.2e} (bound 2/K = {2 / LOVASZ_BINS:.2e})",
        f"- gradient of the total loss over all {g_exact.numel():,} parameters: relative difference {relative:.2e}, cosine {cosine:.6f}",
    ]


def quality_lines(revision: str, store: DatasetStore, split: str, steps: int, batch: int, frames: int, out: Path) -> list[str]:
    """Reconstruction quality on ``frames`` validation frames after ``steps`` steps of the baseline and of both Lovász modes."""
    validation = current._validation_batches(store, "val", frames, batch, TOKENIZER_TRAINING.seed)
    variants = {
        f"baseline (`{revision}`)": Variant(baseline_module(revision), store, split, batch, out / "q-baseline"),
        '`lovasz="sort"`': Variant(current, store, split, batch, out / "q-sort", lovasz="sort"),
        '`lovasz="histogram"`': Variant(current, store, split, batch, out / "q-histogram"),
    }
    seconds = dict.fromkeys(variants, 0.0)
    for _ in range(steps):
        for name, variant in variants.items():
            start = time.perf_counter()
            variant.step()
            seconds[name] += time.perf_counter() - start
    lines = [
        f"| after {steps} steps | training s | mIoU | obstacle IoU | dynamic IoU | ego IoU |",
        "|---|---|---|---|---|---|",
    ]
    for name, variant in variants.items():
        q = reconstruction_quality(variant.trainer.model, validation)
        cells = [f"{q[k]:.1f}" if q[k] is not None else "–" for k in ("miou", "obstacle_iou", "dynamic_iou", "ego_iou")]
        lines.append(f"| {name} | {seconds[name]:.0f} | {' | '.join(cells)} |")
    return [*lines, "", f"(reconstruction of {frames} frames of the `val` split: `adr1.world_model.tokenizer_quality`, IoUs in %)"]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--data", type=Path, default=Path("runs/demo/data"), help="a dataset store with a train split")
    parser.add_argument("--baseline", default="main", help="git revision whose train step is the baseline")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--batch", type=int, default=8)
    parser.add_argument("--threads", type=int, default=1, help="torch threads for the ratios")
    parser.add_argument("--sampler-steps", type=int, default=120)
    parser.add_argument("--warm-steps", type=int, default=20, help="training steps before the histogram's error is measured")
    parser.add_argument("--quality-steps", type=int, default=40, help="training steps before the reconstruction is compared (0: skip)")
    parser.add_argument("--quality-frames", type=int, default=16)
    parser.add_argument("--out", type=Path, default=Path("docs/benchmarks/tokenizer_speed.md"))
    args = parser.parse_args(argv)
    load = load_average()
    store = DatasetStore.open(args.data)
    revision = subprocess.run(["git", "rev-parse", "--short", args.baseline], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        threads = thread_lines(store, "train", args.repeats, args.batch, out / "threads")
        torch.set_num_threads(args.threads)
        steps = step_lines(revision.strip(), store, "train", args.repeats, args.batch, out)
        sampler = sampler_lines(revision.strip(), store, "train", args.sampler_steps, args.batch)
        error = histogram_error_lines(store, "train", args.batch, out / "error", args.warm_steps)
        quality = (
            quality_lines(revision.strip(), store, "train", args.quality_steps, args.batch, args.quality_frames, out)
            if args.quality_steps
            else []
        )
    body = [
        f"The tokenizer's real training step (`tiny`, batch {args.batch}) on the train frames of `{args.data}`, "
        f"medians of {args.repeats} steps after one warm-up step, the variants taking turns on the same steps.",
        "",
        "Threads (this tree's step; this machine's 2 cores are shared with other jobs):",
        "",
        *threads,
        "",
        f"Steps at {args.threads} torch thread{'s' * (args.threads > 1)}:",
        "",
        *steps,
        "",
        "Sampler:",
        "",
        *sampler,
        "",
        f"Histogram against sort (K = {LOVASZ_BINS}):",
        "",
        *error,
        *(["", "Reconstruction at equal steps (same initial weights, same batches):", "", *quality] if quality else []),
    ]
    write_report(
        args.out,
        report_text("Tokenizer training speed", body, machine_line(load, {"torch": torch.__version__}), command_line(__file__, argv)),
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
