"""Training of the Impartial World Model's forecaster on real and counterfactual clips.

One loop serves the optimistic baseline and every ablation: ``counterfactual=False`` trains on
real clips only, ``ForecasterConfig.tag`` / ``fidelity_weight`` switch TAG and the fidelity loss.
The tokenizer is frozen; clips are read as cached token tables (:mod:`adr1.world_model.tokens`).

Batches: step ``s`` takes draws ``s*B .. s*B + B - 1`` of the :class:`MixedSampler`'s epochs laid
end to end, so a batch depends only on ``(seed, step)``. Under ``torchrun`` (``WORLD_SIZE`` > 1)
rank r trains on its contiguous ``B / world`` share of every batch inside
``DistributedDataParallel`` (gloo on CPUs, NCCL on GPUs) and the averaged gradients equal the
full batch's; rank 0 writes. On a GPU the forward runs under bfloat16 autocast.

``out_dir`` holds a checkpoint in the format of :mod:`adr1.planning.checkpoint` (``config.json``
with ``world_model: "iwm"``, the weights of tokenizer and forecaster, and a train state of AdamW
moments and RNG), ``metrics.jsonl`` and ``loss_curve.png``. A rerun with the same settings
and tokenizer weights resumes exactly; other settings are refused naming the differing field.

The fidelity loss can only steer the imagined ego if the tokenizer's decoder draws one: with the
loss on, a tokenizer whose measured reconstruction (``quality.json`` of
:mod:`~adr1.world_model.train_tokenizer`) puts the ego centroid more than
:data:`FIDELITY_TOKENIZER_LIMIT_M` from the truth, or that has no measurement, draws a warning,
and the measurement is kept in ``config.json`` under ``tokenizer_quality``.
"""

from __future__ import annotations

import json
import math
import os
import warnings
from dataclasses import asdict, dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.distributed as dist
from tqdm import tqdm

from adr1.counterfactual.sampler import DEFAULT_REAL_RATIO, MixedSampler
from adr1.data.metrics_log import read_metrics, write_metrics
from adr1.data.store import DatasetStore
from adr1.world_model.checkpoint import CONFIG_FILE, WorldModelCheckpointError, read_iwm_config, save_iwm
from adr1.world_model.iwm import ImpartialWorldModel
from adr1.world_model.presets import ForecasterConfig, forecaster_preset
from adr1.world_model.tokens import TokenTable, tokenize_store
from adr1.world_model.train_tokenizer import QUALITY_FILE, read_checkpoint_info
from adr1.world_model.train_tokenizer import load_checkpoint as load_tokenizer

CURVE_FILE = "loss_curve.png"
FIDELITY_TOKENIZER_LIMIT_M = 2.0
"""Ego-centroid error (m) of the tokenizer's own reconstruction above which the fidelity loss is noise."""


@dataclass(frozen=True)
class TrainingSettings:
    """Optimisation and data settings (what, besides the architecture, a resumed run must share).

    ``steps`` in total; ``batch_size`` clips per step over all ranks; AdamW with ``lr``,
    ``weight_decay``, betas (0.9, 0.95), linear warm-up over ``warmup_steps`` then cosine decay
    to 10 % of ``lr``; gradient norm clipped at ``grad_clip``; ``real_ratio`` of the draws are
    real clips, the rest counterfactual (``counterfactual=False`` forces 1.0); ``seed`` fixes
    the initial weights and every draw.
    """

    steps: int = 400
    batch_size: int = 8
    lr: float = 1e-3
    weight_decay: float = 0.01
    warmup_steps: int = 20
    grad_clip: float = 1.0
    real_ratio: float = DEFAULT_REAL_RATIO
    counterfactual: bool = True
    seed: int = 0

    def __post_init__(self) -> None:
        if self.steps < 0 or self.batch_size < 1 or self.warmup_steps < 0:
            raise ValueError(f"steps must be >= 0, batch_size >= 1, warmup_steps >= 0; got {self.steps}, {self.batch_size}, "
                             f"{self.warmup_steps}")
        if not (self.lr > 0 and self.grad_clip > 0 and self.weight_decay >= 0):
            raise ValueError(f"lr and grad_clip must be positive and weight_decay >= 0; got {self.lr}, {self.grad_clip}, "
                             f"{self.weight_decay}")
        if not 0.0 <= self.real_ratio <= 1.0:
            raise ValueError(f"real_ratio must be in [0, 1], got {self.real_ratio}")
        if not self.counterfactual and self.real_ratio != 1.0:
            object.__setattr__(self, "real_ratio", 1.0)

    def learning_rate(self, step: int) -> float:
        """The learning rate of 0-based ``step``."""
        if step < self.warmup_steps:
            return self.lr * (step + 1) / self.warmup_steps
        span = max(self.steps - self.warmup_steps, 1)
        return self.lr * (0.1 + 0.45 * (1.0 + math.cos(math.pi * min((step - self.warmup_steps) / span, 1.0))))


@dataclass(frozen=True)
class DistributedContext:
    """``rank`` of ``world`` processes and this process's ``device``."""

    rank: int
    world: int
    device: torch.device

    @property
    def is_main(self) -> bool:
        return self.rank == 0


def distributed_context() -> DistributedContext:
    """Join the ``torchrun`` process group when ``WORLD_SIZE`` > 1 (NCCL with CUDA, else gloo)."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    cuda = torch.cuda.is_available()
    local = int(os.environ.get("LOCAL_RANK", "0"))
    device = torch.device(f"cuda:{local}" if cuda else "cpu")
    if cuda:
        torch.cuda.set_device(device)
    if world > 1 and not dist.is_initialized():
        dist.init_process_group("nccl" if cuda else "gloo")
    return DistributedContext(dist.get_rank() if world > 1 else 0, world, device)


class TrainingData:
    """Real and counterfactual token tables behind one index (real ``0..R-1``, counterfactual ``R..R+C-1``)."""

    def __init__(self, real: TokenTable, counterfactual: TokenTable | None, settings: TrainingSettings) -> None:
        self.real, self.counterfactual = real, counterfactual
        cf_size = 0 if counterfactual is None else len(counterfactual)
        self.sampler = MixedSampler(len(real), cf_size, ratio=settings.real_ratio, seed=settings.seed)
        self._epoch = lru_cache(maxsize=2)(self._epoch_indices)

    def _epoch_indices(self, epoch: int) -> np.ndarray:
        self.sampler.set_epoch(epoch)
        return self.sampler.indices()

    def draws(self, step: int, batch_size: int) -> np.ndarray:
        """The B dataset indices of ``step``."""
        n = self.sampler.num_samples
        positions = range(step * batch_size, (step + 1) * batch_size)
        return np.array([self._epoch(p // n)[p % n] for p in positions], dtype=np.int64)

    def rows(self, indices: np.ndarray, history: int, future: int) -> tuple[torch.Tensor, torch.Tensor]:
        """``tokens`` int64[N, H + F, h, w] and future ``poses`` float32[N, F, 3] of dataset indices."""
        tokens, poses = [], []
        for i in indices:
            table, row = (self.real, i) if i < len(self.real) else (self.counterfactual, i - len(self.real))
            assert table is not None  # indices past the real clips exist only with a counterfactual table
            tokens.append(table.tokens[row, : history + future])
            poses.append(table.poses[row, history: history + future])
        return torch.from_numpy(np.stack(tokens).astype(np.int64)), torch.from_numpy(np.stack(poses))


def _ramp(share: float, step: int, steps: int) -> float:
    """0 at 0-based ``step`` 0, rising linearly to 1 at ``share`` of ``steps``, then 1."""
    return min(step / max(share * steps, 1.0), 1.0)


def scheduled_sampling_probability(config: ForecasterConfig, step: int, steps: int) -> float:
    """Probability of feeding a predicted frame at 0-based ``step``: a linear ramp to its maximum."""
    return config.scheduled_sampling_max * _ramp(config.scheduled_sampling_ramp, step, steps)


def fidelity_weight_at(config: ForecasterConfig, step: int, steps: int) -> float:
    """λ of the fidelity loss at 0-based ``step``: a linear ramp from 0 to ``config.fidelity_weight``."""
    return config.fidelity_weight * _ramp(config.fidelity_ramp, step, steps)


def _generators(seed: int, step: int, draws: range) -> list[torch.Generator]:
    return [torch.Generator().manual_seed(int(np.random.SeedSequence([seed, step, j]).generate_state(1)[0])) for j in draws]


def _write_outputs(out: Path, records: list[dict[str, Any]], title: str) -> None:
    from adr1.viz.curves import plot_training_curves

    write_metrics(out, records)
    if records:
        plot_training_curves(records, {"losses": ("total", "tokens", "fidelity"), "future-token accuracy": ("accuracy",),
                                       "schedule": ("lr", "scheduled_sampling", "fidelity_weight")}, out / CURVE_FILE, log_scale=("losses",),
                             suptitle=title)


def tokenizer_quality_for_fidelity(tokenizer_dir: Path, fidelity_on: bool) -> dict[str, Any] | None:
    """The tokenizer's last reconstruction measurement (``None`` without one); warns when the fidelity
    loss is on and the tokenizer cannot place the ego within :data:`FIDELITY_TOKENIZER_LIMIT_M`."""
    path = tokenizer_dir / QUALITY_FILE
    quality = None
    if path.is_file():
        try:
            quality = json.loads(path.read_text())
        except json.JSONDecodeError as err:
            raise ValueError(f"{path}: not JSON: {err}") from None
    if fidelity_on:
        error = None if quality is None else quality.get("ego_centroid_m")
        if error is None or error > FIDELITY_TOKENIZER_LIMIT_M:
            measured = "is not measured" if error is None else f"is {error:.1f} m"
            warnings.warn(f"{path}: the tokenizer's ego-centroid error {measured} (limit {FIDELITY_TOKENIZER_LIMIT_M} m); "
                          "the fidelity loss will be noise until the tokenizer draws the ego (train it longer, or --no-fidelity)",
                          stacklevel=3)
    return quality


def _mean_over_ranks(values: dict[str, float], ctx: DistributedContext) -> dict[str, float]:
    if ctx.world == 1:
        return values
    tensor = torch.tensor(list(values.values()), dtype=torch.float64, device=ctx.device)
    dist.all_reduce(tensor)
    return dict(zip(values, (tensor / ctx.world).tolist()))


def train_world_model(data: DatasetStore | str | os.PathLike[str], tokenizer_dir: str | os.PathLike[str],
                      out_dir: str | os.PathLike[str], counterfactual: DatasetStore | str | os.PathLike[str] | None = None,
                      preset: str | ForecasterConfig = "tiny", settings: TrainingSettings = TrainingSettings(),
                      checkpoint_every: int = 50, until: int | None = None, progress: bool = True) -> dict[str, Any]:
    """Train (or resume) the forecaster to ``settings.steps``; returns ``step``, ``last`` (metrics record), ``out``.

    ``until`` stops after that many steps in total with a checkpoint (a later call resumes to
    ``settings.steps``; the schedules still span ``settings.steps``).

    ``data`` is the store of real clips (its ``train`` split is used), ``counterfactual`` the
    counterfactual training pool (``adr1 synthesize``'s ``train`` store; required unless
    ``settings.counterfactual`` is off), ``tokenizer_dir`` an ``adr1 train-tokenizer`` output.
    Token tables are cached in ``tokenizer_dir/tokens``.
    """
    ctx = distributed_context()
    config = forecaster_preset(preset) if isinstance(preset, str) else preset
    store = data if isinstance(data, DatasetStore) else DatasetStore.open(data)
    if settings.counterfactual and settings.real_ratio < 1.0 and counterfactual is None:
        raise ValueError("a counterfactual pool is needed for a real ratio below 1 (pass --counterfactual DIR, or --no-counterfactual)")
    if settings.batch_size % ctx.world:
        raise ValueError(f"batch size {settings.batch_size} must be divisible by the {ctx.world} processes")
    if checkpoint_every < 1:
        raise ValueError(f"checkpoint_every must be positive, got {checkpoint_every}")
    tokenizer, _, _ = load_tokenizer(tokenizer_dir)
    tokenizer.to(ctx.device)
    store.grid.require_same(tokenizer.config.grid, f"tokenizer {tokenizer_dir} against store {store.root}")
    cache = Path(tokenizer_dir) / "tokens"
    cf_store = None
    if settings.counterfactual and settings.real_ratio < 1.0 and counterfactual is not None:
        cf_store = counterfactual if isinstance(counterfactual, DatasetStore) else DatasetStore.open(counterfactual)
    tables: dict[str, TokenTable] = {}
    for turn in ("main", "others"):  # rank 0 fills the cache, the others then read it
        if (turn == "main") == ctx.is_main:
            tables["real"] = tokenize_store(tokenizer, store, "train", cache, progress=progress and ctx.is_main)
            if cf_store is not None:
                tables["cf"] = tokenize_store(tokenizer, cf_store, None, cache, progress=progress and ctx.is_main)
        if ctx.world > 1:
            dist.barrier()
    training = TrainingData(tables["real"], tables.get("cf"), settings)
    out = Path(out_dir)
    meta = {
        "forecaster": config.to_dict(), "tokenizer": tokenizer.config.to_dict(), "training": asdict(settings),
        "data": {"real": str(Path(store.root).resolve()), "real_clips": len(tables["real"]),
                 "counterfactual": None if cf_store is None else str(Path(cf_store.root).resolve()),
                 "counterfactual_clips": len(tables["cf"]) if "cf" in tables else 0,
                 "tokenizer_weights_sha256": read_checkpoint_info(Path(tokenizer_dir))["weights_sha256"]},
        "tokenizer_quality": tokenizer_quality_for_fidelity(Path(tokenizer_dir), config.fidelity and ctx.is_main),
    }
    torch.manual_seed(settings.seed)
    model = ImpartialWorldModel(tokenizer, config, name=out.name).to(ctx.device)
    optimizer = torch.optim.AdamW(model.forecaster.parameters(), lr=settings.lr, betas=(0.9, 0.95), weight_decay=settings.weight_decay)
    start = 0
    if (out / CONFIG_FILE).is_file():
        start = _resume(out, meta, model, optimizer)
    forecaster: torch.nn.Module = model.forecaster
    if ctx.world > 1:
        forecaster = torch.nn.parallel.DistributedDataParallel(forecaster, device_ids=[ctx.device.index] if ctx.device.type == "cuda" else None)
    records = read_metrics(out, start) if ctx.is_main else []
    share = settings.batch_size // ctx.world
    mine = range(ctx.rank * share, (ctx.rank + 1) * share)
    model.train()
    stop = settings.steps if until is None else min(int(until), settings.steps)
    bar = tqdm(range(start, stop), desc=f"train-world-model {out.name}", initial=start, total=settings.steps,
               disable=not (progress and ctx.is_main))
    for step in bar:
        draws = training.draws(step, settings.batch_size)[mine.start: mine.stop]
        tokens, poses = (t.to(ctx.device) for t in training.rows(draws, config.history, config.future))
        lr = settings.learning_rate(step)
        for group in optimizer.param_groups:
            group["lr"] = lr
        ss = scheduled_sampling_probability(config, step, settings.steps)
        fidelity_weight = fidelity_weight_at(config, step, settings.steps)
        with torch.autocast(device_type="cuda", dtype=torch.bfloat16, enabled=ctx.device.type == "cuda"):
            parts = model.training_losses(tokens, poses, ss, _generators(settings.seed, step, mine), forecaster, fidelity_weight)
        optimizer.zero_grad(set_to_none=True)
        parts["total"].backward()
        torch.nn.utils.clip_grad_norm_(model.forecaster.parameters(), settings.grad_clip)
        optimizer.step()
        logged = _mean_over_ranks({k: float(v.detach()) for k, v in parts.items()}, ctx)
        record = {"step": step + 1, **logged, "lr": lr, "scheduled_sampling": ss, "fidelity_weight": fidelity_weight,
                  "real_share": float(np.mean(draws < len(training.real)))}
        if ctx.is_main:
            records.append(record)
            bar.set_postfix(loss=f"{record['total']:.3f}", acc=f"{record['accuracy']:.3f}", fid=f"{record['fidelity']:.2f}")
            if (step + 1) % checkpoint_every == 0 or step + 1 == stop:
                save_iwm(out, model, optimizer, step + 1, meta)
                _write_outputs(out, records, out.name)
    if ctx.world > 1:
        dist.barrier()
    return {"step": max(stop, start), "last": records[-1] if records else None, "out": str(out)}


def _resume(out: Path, meta: dict[str, Any], model: ImpartialWorldModel, optimizer: torch.optim.Optimizer) -> int:
    """Load the checkpoint in ``out`` into ``model`` and ``optimizer`` after checking it was made with ``meta``."""
    from adr1.world_model.checkpoint import load_train_state, load_weights

    stored = read_iwm_config(out)
    for key in ("forecaster", "tokenizer", "training", "data"):
        if stored.get(key) != meta[key]:
            old, new = stored.get(key) or {}, meta[key]
            differ = sorted(k for k in set(old) | set(new) if old.get(k) != new.get(k))
            raise WorldModelCheckpointError(f"{out / CONFIG_FILE}: field {key!r} differs from this run's in {differ}; "
                                            "use another --out or the same settings")
    load_weights(out, stored, model)
    load_train_state(out, stored, optimizer)
    return int(stored["step"])
