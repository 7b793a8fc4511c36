"""Training of the scene tokenizer on every frame of a dataset's train split.

``out_dir`` holds ``tokenizer.safetensors`` (model, AdamW state, torch RNG state),
``tokenizer.json`` (config, step, optimiser hyper-parameters, sha256 of the weights file),
``metrics.jsonl`` (one record per step: step, losses, codebook usage, perplexity; at every
checkpoint also the reconstruction quality on validation frames, keys ``val_*``),
``quality.json`` (the last such measurement, per class: :mod:`~adr1.world_model.tokenizer_quality`) and
``loss_curve.png``. A fresh run starts the decoder at the class prior of its first batches
(:meth:`~adr1.world_model.tokenizer.SceneTokenizer.init_output_bias`). A rerun with the same
``out_dir`` resumes from the checkpoint; the batch order depends only on ``(seed, step)``, so a
resumed run continues exactly as an uninterrupted one.
"""

from __future__ import annotations

import hashlib
import json
import os
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors.torch import load as load_safetensors
from safetensors.torch import save as save_safetensors
from tqdm import tqdm

from adr1.train.metrics import read_metrics, write_metrics
from adr1.io.atomic import atomic_write_bytes
from adr1.data.store import DatasetStore
from adr1.train.checkpoint import optimizer_tensors, restore_optimizer
from adr1.world_model.losses import codebook_usage, tokenizer_loss
from adr1.world_model.presets import TokenizerConfig, tokenizer_preset
from adr1.world_model.tokenizer import SceneTokenizer
from adr1.world_model.tokenizer_quality import class_frequencies, reconstruction_quality

WEIGHTS_FILE = "tokenizer.safetensors"
CONFIG_FILE = "tokenizer.json"
CURVE_FILE = "loss_curve.png"
QUALITY_FILE = "quality.json"
OPTIMIZER_PREFIX = "optim"
PRIOR_BATCHES = 4
"""Training batches whose class shares start the decoder's output bias."""
CHECKPOINT_VERSION = 1


class TokenizerCheckpointError(ValueError):
    """A tokenizer checkpoint is unreadable or belongs to another grid or configuration."""


class FrameSampler:
    """Every frame of every clip of one split; item ``i`` is frame ``i % T`` of clip ``i // T``.

    ``batch(step, size)`` gives the frames of training step ``step`` (0-based): an epoch-wise
    permutation seeded by ``(seed, epoch)``, so any step's batch can be rebuilt without state.
    """

    def __init__(self, store: DatasetStore, split: str, seed: int, cache_clips: int = 16) -> None:
        self.store = store
        self.ids = [e["id"] for e in store.entries(split=split)]
        if not self.ids:
            raise ValueError(f"store {store.root}: split {split!r} has no items (splits: {store.splits()})")
        self.frames = store.load_clip(self.ids[0]).num_frames
        self.seed = seed
        self._load = lru_cache(maxsize=cache_clips)(self._clip_arrays)
        self._order = lru_cache(maxsize=2)(self._epoch_order)

    def __len__(self) -> int:
        return len(self.ids) * self.frames

    def _clip_arrays(self, clip_index: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        clip = self.store.load_clip(self.ids[clip_index])
        if clip.num_frames != self.frames:
            raise ValueError(f"store {self.store.root}: clip {clip.id!r} has {clip.num_frames} frames, the first has {self.frames}")
        return clip.semantics, clip.ego, clip.valid

    def _epoch_order(self, epoch: int) -> torch.Tensor:
        return torch.randperm(len(self), generator=torch.Generator().manual_seed(self.seed * 1_000_003 + epoch))

    def batch(self, step: int, size: int) -> dict[str, torch.Tensor]:
        """``semantics`` uint8[B, X, Y, Z] class ids, ``ego`` bool[B, X, Y, Z], ``valid`` bool[B, X, Y, Z] of step ``step``."""
        positions = range(step * size, (step + 1) * size)
        items = [int(self._order(p // len(self))[p % len(self)]) for p in positions]
        arrays = [self._load(i // self.frames) for i in items]
        frames = [i % self.frames for i in items]
        return {key: torch.from_numpy(np.stack([a[k][f] for a, f in zip(arrays, frames)]))
                for k, key in enumerate(("semantics", "ego", "valid"))}


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def save_checkpoint(out_dir: Path, model: SceneTokenizer, optimizer: torch.optim.Optimizer, step: int,
                    training: dict[str, Any] | None = None) -> None:
    """Write weights, optimiser state and RNG state (safetensors), then the JSON that names them (atomically).

    ``training`` (JSON-ready: batch size, seed, split) is kept so a resumed run can refuse other settings.
    """
    tensors = {f"model.{k}": v.detach().contiguous() for k, v in model.state_dict().items()}
    tensors.update(optimizer_tensors(optimizer, OPTIMIZER_PREFIX))
    tensors["rng.torch"] = torch.get_rng_state()
    atomic_write_bytes(out_dir / WEIGHTS_FILE, save_safetensors(tensors))
    info = {"version": CHECKPOINT_VERSION, "config": model.config.to_dict(), "step": step,
            "optimizer": {"param_groups": optimizer.state_dict()["param_groups"]}, "training": training or {}, "weights_sha256": _sha256(out_dir / WEIGHTS_FILE)}
    atomic_write_bytes(out_dir / CONFIG_FILE, (json.dumps(info, indent=1) + "\n").encode())


def read_checkpoint_info(out_dir: Path) -> dict[str, Any]:
    """The checkpoint's JSON, checked for the fields :func:`load_checkpoint` reads."""
    path = Path(out_dir) / CONFIG_FILE
    try:
        info = json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise TokenizerCheckpointError(f"{path}: not JSON: {err}") from None
    for key in ("version", "config", "step", "optimizer", "weights_sha256"):
        if key not in info:
            raise TokenizerCheckpointError(f"{path}: missing field {key!r}")
    if info["version"] != CHECKPOINT_VERSION:
        raise TokenizerCheckpointError(f"{path}: field 'version' is {info['version']}, this code reads {CHECKPOINT_VERSION}")
    return info


def load_checkpoint(out_dir: str | os.PathLike[str], expected: TokenizerConfig | None = None
                    ) -> tuple[SceneTokenizer, torch.optim.Optimizer, int]:
    """``(model, optimizer, step)`` from ``out_dir``, and the torch RNG restored to the checkpoint's.

    The AdamW optimiser gets the checkpoint's hyper-parameters (``param_groups``) and moments.

    With ``expected``, a checkpoint of another grid or configuration raises
    :class:`TokenizerCheckpointError` naming the file and the differing fields.
    """
    out_dir = Path(out_dir)
    info = read_checkpoint_info(out_dir)
    json_path, weights_path = out_dir / CONFIG_FILE, out_dir / WEIGHTS_FILE
    config = TokenizerConfig.from_dict(info["config"], where=f"{json_path}: field 'config'")
    if expected is not None and config != expected:
        if not config.grid.same_as(expected.grid):
            raise TokenizerCheckpointError(f"{json_path}: field 'config.grid' is {config.grid.shape} ({config.grid.name}); "
                                           f"this run uses grid {expected.grid.shape} ({expected.grid.name})")
        old, new = config.to_dict(), expected.to_dict()
        differ = sorted(k for k in new if old[k] != new[k])
        raise TokenizerCheckpointError(f"{json_path}: checkpoint config (preset {config.name!r}) differs from this run's "
                                       f"(preset {expected.name!r}) in {differ}; use another --out or the same settings")
    if not weights_path.is_file():
        raise TokenizerCheckpointError(f"{weights_path}: missing (named by {json_path})")
    if _sha256(weights_path) != info["weights_sha256"]:
        raise TokenizerCheckpointError(f"{weights_path}: sha256 differs from field 'weights_sha256' of {json_path}")
    tensors = load_safetensors(weights_path.read_bytes())
    model = SceneTokenizer(config)
    model_state = {k[len("model."):]: v for k, v in tensors.items() if k.startswith("model.")}
    try:
        model.load_state_dict(model_state, strict=True)
    except RuntimeError as err:
        raise TokenizerCheckpointError(f"{weights_path}: weights do not fit the config in {json_path}: {err}") from None
    optimizer = torch.optim.AdamW(model.parameters())
    restore_optimizer(optimizer, tensors, OPTIMIZER_PREFIX, info["optimizer"]["param_groups"])
    torch.set_rng_state(tensors["rng.torch"])
    return model, optimizer, int(info["step"])


def plot_loss_curve(records: list[dict[str, Any]], path: Path) -> Path:
    """Loss parts (log scale), codebook usage and perplexity per step, as a PNG at ``path``."""
    from adr1.train.curves import plot_training_curves

    return plot_training_curves(records, {"tokenizer losses": ("total", "class", "lovasz", "ego", "vq"),
                                          "codebook used (fraction)": ("codebook_usage",), "codebook perplexity": ("perplexity",),
                                          "validation reconstruction IoU (%)": ("val_miou", "val_obstacle_iou", "val_dynamic_iou", "val_ego_iou")},
                                path, log_scale=("tokenizer losses",))


def _validation_batches(store: DatasetStore, split: str, frames: int, batch_size: int, seed: int) -> list[dict[str, torch.Tensor]]:
    """The first ``frames`` frames (in the seeded order) of the store's ``split``, or none without that split."""
    if frames <= 0 or split not in store.splits():
        return []
    sampler = FrameSampler(store, split, seed)
    size = min(batch_size, frames)
    batches = [sampler.batch(step, size) for step in range(-(-frames // size))]
    left = frames - size * (len(batches) - 1)
    batches[-1] = {key: value[:left] for key, value in batches[-1].items()}
    return batches


def train_tokenizer(store_or_path: DatasetStore | str | os.PathLike[str], out_dir: str | os.PathLike[str],
                    preset: str | TokenizerConfig = "tiny", steps: int = 1000, batch_size: int = 8, lr: float = 1e-3,
                    seed: int = 0, progress: bool = True, checkpoint_every: int = 100, split: str = "train",
                    validation_frames: int = 16, validation_split: str = "val") -> dict[str, Any]:
    """Train (or resume training) a tokenizer to ``steps`` total steps; returns a summary dict.

    ``preset`` is a preset name or a :class:`TokenizerConfig`; its grid must be the store's.
    A checkpoint already in ``out_dir`` is resumed (its config must equal this run's, else
    :class:`TokenizerCheckpointError`). A checkpoint is written every ``checkpoint_every``
    steps and at the end, each with the reconstruction quality on ``validation_frames`` frames
    of ``validation_split`` (skipped when 0 or the store has no such split). Summary keys:
    ``step``, ``last`` (the final metrics record), ``quality`` (the last measurement or
    ``None``), ``out``.
    """
    store = store_or_path if isinstance(store_or_path, DatasetStore) else DatasetStore.open(store_or_path)
    config = tokenizer_preset(preset) if isinstance(preset, str) else preset
    store.grid.require_same(config.grid, f"tokenizer preset {config.name!r} vs store {store.root}")
    if steps < 0 or batch_size <= 0 or checkpoint_every <= 0:
        raise ValueError(f"steps must be >= 0 and batch_size, checkpoint_every positive; got {steps}, {batch_size}, {checkpoint_every}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    sampler = FrameSampler(store, split, seed)
    training = {"batch_size": batch_size, "lr": lr, "seed": seed, "split": split}
    if (out / CONFIG_FILE).is_file():
        saved = read_checkpoint_info(out).get("training", {})
        differ = sorted(k for k in training if saved.get(k) != training[k])
        if differ:
            raise TokenizerCheckpointError(f"{out / CONFIG_FILE}: field 'training' has {saved}; this run asks for {training} "
                                           f"(differs in {differ}); use another --out or the same settings")
        model, optimizer, start = load_checkpoint(out, expected=config)
    else:
        torch.manual_seed(seed)
        model, start = SceneTokenizer(config), 0
        model.init_output_bias(*class_frequencies((sampler.batch(step, batch_size) for step in range(PRIOR_BATCHES)),
                                                  model.num_classes, config.grid.shape[2]))
        optimizer = torch.optim.AdamW(model.parameters(), lr=lr)
    records = read_metrics(out, start)
    validation = _validation_batches(store, validation_split, validation_frames, batch_size, seed)
    quality = None
    model.train()
    bar = tqdm(range(start, steps), desc="train-tokenizer", disable=not progress, initial=start, total=steps)
    for step in bar:
        batch = sampler.batch(step, batch_size)
        class_logits, ego_logits, indices, vq_loss = model(batch["semantics"], batch["ego"])
        parts = tokenizer_loss(class_logits, ego_logits, vq_loss, batch["semantics"], batch["ego"], batch["valid"], config)
        optimizer.zero_grad(set_to_none=True)
        parts["total"].backward()
        optimizer.step()
        usage, perplexity = codebook_usage(indices, config.codebook_size)
        with torch.no_grad():
            valid = batch["valid"]
            accuracy = float((class_logits.argmax(1) == batch["semantics"])[valid].float().mean()) if bool(valid.any()) else 0.0
        record = {"step": step + 1, **{k: float(v.detach()) for k, v in parts.items()}, "accuracy": accuracy,
                  "codebook_usage": usage, "perplexity": perplexity}
        records.append(record)
        bar.set_postfix(loss=f"{record['total']:.3f}", acc=f"{accuracy:.3f}", codes=f"{usage:.2f}")
        if (step + 1) % checkpoint_every == 0 or step + 1 == steps:
            if validation:
                quality = {"step": step + 1, **reconstruction_quality(model, validation)}
                record.update({f"val_{key}": quality[key] for key in ("miou", "obstacle_iou", "dynamic_iou", "ego_iou", "ego_centroid_m")})
                atomic_write_bytes(out / QUALITY_FILE, (json.dumps(quality, indent=1) + "\n").encode())
            save_checkpoint(out, model, optimizer, step + 1, training)
            write_metrics(out, records)
    if records:
        plot_loss_curve(records, out / CURVE_FILE)
    return {"step": max(steps, start), "last": records[-1] if records else None, "quality": quality, "out": str(out)}
