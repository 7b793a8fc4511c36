"""Training of the Impartial World Model's forecaster on real and counterfactual clips.

One loop serves the optimistic baseline and every ablation: ``MixingSettings(no_counterfactual=True)``
trains on real clips only, ``ForecasterConfig.tag`` / ``fidelity_weight`` switch TAG and the fidelity loss.
The tokenizer is frozen; clips are read as cached token tables (:mod:`adr1.world_model.tokens`).

Batches: step ``s`` takes draws ``s*B .. s*B + B - 1`` of the :class:`MixedSampler`'s epochs laid
end to end, so a batch depends only on ``(seed, step)``. Under ``torchrun`` (``WORLD_SIZE`` > 1)
rank r trains on its contiguous ``B / world`` share of every batch inside
``DistributedDataParallel`` (gloo on CPUs, NCCL on GPUs) and the averaged gradients equal the
full batch's; rank 0 writes. The device is ``device`` (:func:`~adr1.train.device.resolve_device`; ``auto``: the
GPU when there is one); on a GPU the forward runs under bfloat16 autocast (``TrainSettings.bf16``).

The loop is :func:`adr1.train.loop.fit`: ``out_dir`` holds a checkpoint in the format of
:mod:`adr1.train.checkpoint` (``config.json`` with ``world_model: "iwm"``, the weights of
tokenizer and forecaster, and a train state of AdamW moments and RNG), ``metrics.jsonl`` (at each
checkpoint also ``val_total``, ``val_tokens``, ``val_fidelity`` and ``val_accuracy``: the same losses on
every clip of the real store's ``val`` split, without scheduled sampling) and ``loss_curve.png``. A
rerun with the same settings and tokenizer weights resumes exactly; other settings are refused
naming the differing field. The training settings are a
:class:`~adr1.train.settings.TrainSettings` (defaults :data:`~adr1.world_model.presets.WORLD_MODEL_TRAINING`:
AdamW (0.9, 0.95), linear warm-up then cosine to 10 %, clipped gradients), the clip mix a
:class:`~adr1.world_model.presets.MixingSettings`; ``config.json`` keeps them under ``training``
and ``mixing``.

The fidelity loss can only steer the imagined ego if the tokenizer's decoder draws one: with the
loss on, a tokenizer whose measured reconstruction (``quality.json`` of
:mod:`~adr1.world_model.train_tokenizer`) puts the ego centroid more than
:data:`FIDELITY_TOKENIZER_LIMIT_M` from the truth, or that has no measurement, draws a warning,
and the measurement is kept in ``config.json`` under ``tokenizer_quality``.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from adr1.counterfactual.sampler import MixedSampler
from adr1.data.store import DatasetStore, open_store
from adr1.io.json_file import read_json_object
from adr1.train.batches import EpochBatches
from adr1.train.curves import plot_training_curves
from adr1.train.device import DEFAULT_DEVICE, autocast
from adr1.train.distributed import DistributedContext
from adr1.train.loop import apply_update, fit
from adr1.train.settings import TrainSettings
from adr1.world_model.checkpoint import KIND, KIND_KEY
from adr1.world_model.iwm import ImpartialWorldModel
from adr1.world_model.presets import WORLD_MODEL_TRAINING, ForecasterConfig, MixingSettings, forecaster_preset
from adr1.world_model.tokens import TokenTable, tokenize_store
from adr1.world_model.train_tokenizer import QUALITY_FILE, load_tokenizer, read_tokenizer_config, weights_sha256

CURVE_FILE = "loss_curve.png"
VALIDATION_SPLIT = "val"
"""The split of the real store a world model is validated on at each checkpoint (skipped when the store has none)."""
VALIDATION_KEYS = ("total", "tokens", "fidelity", "accuracy")
"""The parts of :meth:`ImpartialWorldModel.training_losses` logged as ``val_<key>`` at each checkpoint."""
FIDELITY_TOKENIZER_LIMIT_M = 2.0
"""Ego-centroid error (m) of the tokenizer's own reconstruction above which the fidelity loss is noise."""


class TrainingData:
    """Real and counterfactual token tables behind one index (real ``0..R-1``, counterfactual ``R..R+C-1``)."""

    def __init__(self, real: TokenTable, counterfactual: TokenTable | None, real_ratio: float, seed: int) -> None:
        self.real, self.counterfactual = real, counterfactual
        cf_size = 0 if counterfactual is None else len(counterfactual)
        self.sampler = MixedSampler(len(real), cf_size, ratio=real_ratio, seed=seed)
        self.order = EpochBatches(self.sampler.num_samples, self._epoch_indices)

    def _epoch_indices(self, epoch: int) -> np.ndarray:
        self.sampler.set_epoch(epoch)
        return self.sampler.indices()

    def draws(self, step: int, batch_size: int) -> np.ndarray:
        """The B dataset indices of ``step``."""
        return np.array(self.order.indices(step, batch_size), dtype=np.int64)

    def rows(self, indices: np.ndarray, history: int, future: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``tokens`` int64[N, H + F, h, w], future ``poses`` float32[N, F, 3] and ``prior`` codes int64[N, F, h, w] of dataset indices."""
        tokens, poses, prior = [], [], []
        for i in indices:
            table, row = (self.real, i) if i < len(self.real) else (self.counterfactual, i - len(self.real))
            assert table is not None  # indices past the real clips exist only with a counterfactual table
            tokens.append(table.tokens[row, : history + future])
            poses.append(table.poses[row, history : history + future])
            prior.append(table.prior[row, :future])
        codes, prior_codes = (torch.from_numpy(np.stack(a).astype(np.int64)) for a in (tokens, prior))
        return codes, torch.from_numpy(np.stack(poses)), prior_codes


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


def plot_losses(records: Sequence[dict[str, Any]], path: Path, title: str) -> Path:
    """Losses (log scale), future-token accuracy and the schedules per step, as a PNG at ``path``."""
    return plot_training_curves(
        records,
        {
            "losses": ("total", "tokens", "fidelity", "val_total"),
            "future-token accuracy": ("accuracy", "val_accuracy"),
            "schedule": ("lr", "scheduled_sampling", "fidelity_weight"),
        },
        path,
        log_scale=("losses",),
        suptitle=title,
    )


def check_tokenizer_frame(tokenizer_dir: Path, frame: str, warn: bool) -> str:
    """The frame the tokenizer was trained in (``anchor`` for one trained before the option); warns when it is not ``frame``."""
    trained = read_tokenizer_config(tokenizer_dir).get("data", {}).get("frame", "anchor")
    if warn and trained != frame:
        warnings.warn(
            f"{tokenizer_dir}: the tokenizer was trained on {trained}-frame frames and this world model forecasts in the "
            f"{frame} frame; its codes will describe frames it has not seen (train-tokenizer --frame {frame})",
            stacklevel=3,
        )
    return str(trained)


def tokenizer_quality_for_fidelity(tokenizer_dir: Path, fidelity_on: bool) -> dict[str, Any] | None:
    """The tokenizer's last reconstruction measurement (``None`` without one); warns when the fidelity
    loss is on and the tokenizer cannot place the ego within :data:`FIDELITY_TOKENIZER_LIMIT_M`."""
    path = tokenizer_dir / QUALITY_FILE
    quality = None
    if path.is_file():
        quality = read_json_object(path, ValueError, f"no {QUALITY_FILE}")
    if fidelity_on:
        error = None if quality is None else quality.get("ego_centroid_m")
        if error is None or error > FIDELITY_TOKENIZER_LIMIT_M:
            measured = "is not measured" if error is None else f"is {error:.1f} m"
            warnings.warn(
                f"{path}: the tokenizer's ego-centroid error {measured} (limit {FIDELITY_TOKENIZER_LIMIT_M} m); "
                "the fidelity loss will be noise until the tokenizer draws the ego (train it longer, or --no-fidelity)",
                stacklevel=4,
            )
    return quality


class _ForecasterTrainer:
    """The forecaster (tokenizer frozen) as a :class:`~adr1.train.loop.Trainer`; this rank trains on its shard of each batch."""

    kind_key, kind = KIND_KEY, KIND

    def __init__(
        self,
        model: ImpartialWorldModel,
        config: ForecasterConfig,
        settings: TrainSettings,
        training: TrainingData,
        meta: dict[str, Any],
        ctx: DistributedContext,
        device: torch.device,
        name: str,
        validation: TrainingData | None = None,
    ) -> None:
        self.generators: dict[str, torch.Generator] = {}
        self.model, self.config, self.settings, self.training, self.meta = model, config, settings, training, meta
        self.validation = validation
        self.ctx, self.device, self.name = ctx, device, f"train-world-model {name}"
        self.rows = ctx.shard(settings.batch_size)
        self.forecaster: torch.nn.Module = model.forecaster

    def parameters(self) -> Any:
        return self.model.forecaster.parameters()

    def fingerprint(self) -> dict[str, Any]:
        return {key: self.meta[key] for key in ("forecaster", "tokenizer", "mixing", "data")}

    def begin(self, start: int) -> None:
        self.forecaster = self.ctx.wrap(self.model.forecaster, self.device)
        self.model.train()

    def train_step(self, step: int, optimizer: torch.optim.Optimizer) -> dict[str, Any]:
        steps, mine = self.settings.steps, self.rows
        draws = self.training.draws(step, self.settings.batch_size)[mine.start : mine.stop]
        tokens, poses, prior = (t.to(self.device) for t in self.training.rows(draws, self.config.history, self.config.future))
        ss = scheduled_sampling_probability(self.config, step, steps)
        fidelity_weight = fidelity_weight_at(self.config, step, steps)
        with autocast(self.device, self.settings.bf16):
            parts = self.model.training_losses(
                tokens, poses, ss, _generators(self.settings.seed, step, mine), self.forecaster, fidelity_weight, prior
            )
        apply_update(parts["total"], optimizer, list(self.model.forecaster.parameters()), self.settings.grad_clip)
        logged = self.ctx.mean({k: float(v.detach()) for k, v in parts.items()}, self.device)
        return {
            **logged,
            "lr": optimizer.param_groups[0]["lr"],
            "scheduled_sampling": ss,
            "fidelity_weight": fidelity_weight,
            "real_share": float(np.mean(draws < len(self.training.real))),
        }

    def checkpoint_extra(self, step: int, record: dict[str, Any], final: bool) -> dict[str, Any]:
        if self.validation is not None:
            record.update(self.validate(step))
        return {"tokenizer_quality": self.meta["tokenizer_quality"]}

    def validate(self, step: int) -> dict[str, float]:
        """The losses and accuracy of this step's model on every validation clip (no scheduled sampling), keys ``val_*``."""
        assert self.validation is not None
        clips, size, sums = len(self.validation.real), self.settings.batch_size, dict.fromkeys(VALIDATION_KEYS, 0.0)
        self.model.eval()
        try:
            with torch.no_grad():
                for start in range(0, clips, size):
                    rows = np.arange(start, min(start + size, clips))
                    tokens, poses, prior = (t.to(self.device) for t in self.validation.rows(rows, self.config.history, self.config.future))
                    parts = self.model.training_losses(
                        tokens,
                        poses,
                        0.0,
                        _generators(self.settings.seed, step, range(start, start + len(rows))),
                        self.model.forecaster,
                        fidelity_weight_at(self.config, step, self.settings.steps),
                        prior,
                    )
                    for key in VALIDATION_KEYS:
                        sums[key] += float(parts[key]) * len(rows)
        finally:
            self.model.train()
        return {f"val_{key}": value / clips for key, value in sums.items()}

    def postfix(self, record: dict[str, Any]) -> dict[str, str]:
        return {"loss": f"{record['total']:.3f}", "acc": f"{record['accuracy']:.3f}", "fid": f"{record['fidelity']:.2f}"}

    def plot(self, records: Sequence[dict[str, Any]], out: Path) -> None:
        plot_losses(records, out / CURVE_FILE, out.name)


def train_world_model(
    data: DatasetStore | str | os.PathLike[str],
    tokenizer_dir: str | os.PathLike[str],
    out_dir: str | os.PathLike[str],
    counterfactual: DatasetStore | str | os.PathLike[str] | None = None,
    preset: str | ForecasterConfig = "tiny",
    settings: TrainSettings = WORLD_MODEL_TRAINING,
    mixing: MixingSettings | None = None,
    until: int | None = None,
    progress: bool = True,
    device: str = DEFAULT_DEVICE,
) -> dict[str, Any]:
    """Train (or resume) the forecaster to ``settings.steps`` on ``device``; returns ``step``, ``last`` (metrics record), ``out``.

    ``until`` stops after that many steps in total with a checkpoint (a later call resumes to
    ``settings.steps``; the schedules still span ``settings.steps``).

    ``data`` is the store of real clips (its ``train`` split is used), ``counterfactual`` the
    counterfactual training pool (``adr1 synthesize``'s ``train`` store; required unless
    ``mixing`` (default ``MixingSettings()``) has a real ratio of 1), ``tokenizer_dir`` an ``adr1 train-tokenizer`` output.
    Token tables are cached in ``tokenizer_dir/tokens``.
    """
    ctx = DistributedContext.setup(device=device)
    try:
        mix = mixing or MixingSettings()
        return _train(ctx, data, tokenizer_dir, out_dir, counterfactual, preset, settings, mix, until, progress, device)
    finally:
        ctx.close()


def _train(
    ctx: DistributedContext,
    data: DatasetStore | str | os.PathLike[str],
    tokenizer_dir: str | os.PathLike[str],
    out_dir: str | os.PathLike[str],
    counterfactual: DatasetStore | str | os.PathLike[str] | None,
    preset: str | ForecasterConfig,
    settings: TrainSettings,
    mixing: MixingSettings,
    until: int | None,
    progress: bool,
    device_name: str,
) -> dict[str, Any]:
    device = ctx.device(device_name)
    config = forecaster_preset(preset) if isinstance(preset, str) else preset
    store = open_store(data)
    if mixing.real_ratio < 1.0 and counterfactual is None:
        raise ValueError("a counterfactual pool is needed for a real ratio below 1 (pass --counterfactual DIR, or --no-counterfactual)")
    if settings.batch_size % ctx.world:
        raise ValueError(f"batch size {settings.batch_size} must be divisible by the {ctx.world} processes")
    tokenizer = load_tokenizer(tokenizer_dir)
    tokenizer.to(device)
    check_tokenizer_frame(Path(tokenizer_dir), config.frame, ctx.is_main)
    first = store.load_clip(store.entries(split="train")[0]["id"]) if store.entries(split="train") else None
    if first is not None and first.history != config.history:
        raise ValueError(
            f"store {store.root}: clips hold {first.history} history frames, the forecaster reads {config.history} "
            "(the prior of future frame k is built from the clip's last history frame)"
        )
    store.grid.require_same(tokenizer.config.grid, f"tokenizer {tokenizer_dir} against store {store.root}")
    cache = Path(tokenizer_dir) / "tokens"
    cf_store = None
    if mixing.real_ratio < 1.0 and counterfactual is not None:
        cf_store = open_store(counterfactual)
    real: TokenTable | None = None
    cf: TokenTable | None = None
    val: TokenTable | None = None
    for turn in ("main", "others"):  # rank 0 fills the cache, the others then read it
        if (turn == "main") == ctx.is_main:
            show = progress and ctx.is_main
            real = tokenize_store(tokenizer, store, "train", cache, config.frame, progress=show)
            cf = None if cf_store is None else tokenize_store(tokenizer, cf_store, None, cache, config.frame, progress=show)
            if ctx.is_main and VALIDATION_SPLIT in store.splits():
                val = tokenize_store(tokenizer, store, VALIDATION_SPLIT, cache, config.frame, progress=progress)
        ctx.barrier()
    assert real is not None  # every rank took one of the two turns
    training = TrainingData(real, cf, mixing.real_ratio, settings.seed)
    out = Path(out_dir)
    meta = {
        "forecaster": config.to_dict(),
        "tokenizer": tokenizer.config.to_dict(),
        "mixing": mixing.to_dict(),
        "data": {
            "real": str(Path(store.root).resolve()),
            "real_clips": len(real),
            "counterfactual": None if cf_store is None else str(Path(cf_store.root).resolve()),
            "counterfactual_clips": 0 if cf is None else len(cf),
            "tokenizer_weights_sha256": weights_sha256(tokenizer_dir),
        },
        "tokenizer_quality": tokenizer_quality_for_fidelity(Path(tokenizer_dir), config.fidelity and ctx.is_main),
    }
    torch.manual_seed(settings.seed)
    model = ImpartialWorldModel(tokenizer, config, name=out.name).to(device)
    validation = None if val is None else TrainingData(val, None, 1.0, settings.seed)
    trainer = _ForecasterTrainer(model, config, settings, training, meta, ctx, device, out.name, validation)
    result = fit(trainer, out, settings, ctx, stop=until, progress=progress)
    return {"step": result.step, "last": result.records[-1] if result.records else None, "out": str(out)}
