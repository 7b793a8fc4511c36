"""Training of the scene tokenizer on every frame of a dataset's train split.

The loop is :func:`adr1.train.loop.fit`. ``out_dir`` holds a checkpoint in the one format of
:mod:`adr1.train.checkpoint` (``config.json`` with ``tokenizer: "scene-tokenizer"``, the model
config under ``config``, the training settings (:class:`~adr1.train.settings.TrainSettings`,
defaults :data:`~adr1.world_model.presets.TOKENIZER_TRAINING`) under ``training`` and the split under ``split``; the step-named
``model-*.safetensors`` with the weights and ``train_state-*.safetensors`` with AdamW moments and
torch's RNG state), ``metrics.jsonl`` (one record per step: step, losses, codebook usage,
perplexity; at every checkpoint also the reconstruction quality on validation frames, keys
``val_*``), ``quality.json`` (the last such measurement, per class:
:mod:`~adr1.world_model.tokenizer_quality`) and ``loss_curve.png``. A fresh run starts the
decoder at the class prior of its first batches
(:meth:`~adr1.world_model.tokenizer.SceneTokenizer.init_output_bias`). A rerun with the same
``out_dir`` resumes from the checkpoint; the batch order depends only on ``(seed, step)``, so a
resumed run continues exactly as an uninterrupted one.

The model trains on ``device`` (:func:`~adr1.train.device.resolve_device`; ``auto``: the GPU when
there is one), its forward under bfloat16 autocast on a GPU (``TrainSettings.bf16``). Under
``torchrun`` (``WORLD_SIZE`` > 1) rank r reads and trains on its contiguous ``B / world`` frames of
every batch inside ``DistributedDataParallel`` (gloo on CPUs, NCCL on GPUs), the codebook's EMA sums
its statistics over the ranks, and the logged metrics are those of the whole batch; rank 0 writes.
Equal to one process on the whole batch up to float rounding when the loss's parts decompose over
frames: the focal, ego and VQ terms do when every frame has as many valid voxels (procedural data in the
anchor frame; ego-centred frames lose the voxels their warp does not cover);
the Lovász term, computed over all valid voxels of a batch, and the k-means initialisation of the
codebook (sampled per rank) do not (docs/training.md).

A folder of the format before (``tokenizer.json`` + one ``tokenizer.safetensors``) is refused
with a message saying so; retrain it into a new folder.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from adr1.data.frames import FrameWindow
from adr1.data.store import DatasetStore, open_store
from adr1.io.atomic import atomic_write_bytes
from adr1.occupancy.frames import check_frame
from adr1.train.batches import EpochBatches
from adr1.train.checkpoint import CONFIG_FILE, MODEL, CheckpointError, load_model, read_config, save_checkpoint
from adr1.train.curves import plot_training_curves
from adr1.train.device import DEFAULT_DEVICE, autocast
from adr1.train.distributed import DistributedContext
from adr1.train.loop import apply_update, fit
from adr1.train.run import differing_fields
from adr1.train.settings import TrainSettings
from adr1.world_model.losses import LOVASZ_BINS, LOVASZ_MODES, codebook_usage, tokenizer_loss
from adr1.world_model.presets import TOKENIZER_TRAINING, TokenizerConfig, tokenizer_preset
from adr1.world_model.tokenizer import SceneTokenizer, class_ids
from adr1.world_model.tokenizer_quality import class_frequencies, reconstruction_quality

KIND_KEY = "tokenizer"
KIND = "scene-tokenizer"
CURVE_FILE = "loss_curve.png"
QUALITY_FILE = "quality.json"
OLD_FORMAT_FILES = ("tokenizer.json", "tokenizer.safetensors")
"""The files of a tokenizer folder of the format before the shared checkpoint (refused)."""
PRIOR_BATCHES = 4
"""Training batches whose class shares start the decoder's output bias."""


class FrameSampler:
    """Every frame of every clip of one split (and of every clip of ``extra`` stores), in convention ``frame``;
    item ``i`` is frame ``i % T`` of clip ``i // T``.

    Ego-centred (``frame = "ego"``) frame k of a clip is seen from the clip's pose k: for a
    counterfactual clip the future frames are the logged world warped into the counterfactual
    ego frames, where the ego may overlap an obstacle or stand off the road
    (:meth:`~adr1.data.frames.FrameWindow.in_frame`).

    ``batch(step, size)`` gives the frames of training step ``step`` (0-based): an epoch-wise
    permutation seeded by ``(seed, epoch)`` (:class:`~adr1.train.batches.EpochBatches`), so any
    step's batch can be rebuilt without state. Each clip is read from the store once, on first use,
    and kept: class ids as bytes, ego body and valid mask as packed bits, 1.25 bytes a voxel
    (a split of 360 ten-frame clips of the tiny grid: 360 MB), so no step waits for the disk.
    """

    def __init__(self, store: DatasetStore, split: str, seed: int, frame: str = "ego", extra: Sequence[DatasetStore] = ()) -> None:
        self.frame = check_frame(frame, "tokenizer frame")
        self.clips = [(store, e["id"]) for e in store.entries(split=split)]
        if not self.clips:
            raise ValueError(f"store {store.root}: split {split!r} has no items (splits: {store.splits()})")
        for other in extra:
            store.grid.require_same(other.grid, f"store {other.root} against store {store.root}")
            self.clips += [(other, e["id"]) for e in other.entries()]
        self.frames = store.load_clip(self.clips[0][1]).num_frames
        self.seed = seed
        self._clips: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        self.order = EpochBatches(len(self), self._epoch_order)

    def __len__(self) -> int:
        return len(self.clips) * self.frames

    def _clip_arrays(self, clip_index: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(semantics uint8[T, X, Y, Z], ego, valid)`` of one clip, ego and valid as ``np.packbits`` of each flat frame."""
        if clip_index not in self._clips:
            store, clip_id = self.clips[clip_index]
            clip = store.load_clip(clip_id)
            if clip.num_frames != self.frames:
                raise ValueError(f"store {store.root}: clip {clip.id!r} has {clip.num_frames} frames, the first has {self.frames}")
            window = FrameWindow.of_clip(clip, 0, clip.num_frames).in_frame(self.frame)
            ego, valid = (np.packbits(np.asarray(m, dtype=bool).reshape(self.frames, -1), axis=1) for m in (window.ego, window.valid))
            self._clips[clip_index] = (np.asarray(window.semantics, dtype=np.uint8), ego, valid)
        return self._clips[clip_index]

    def _epoch_order(self, epoch: int) -> torch.Tensor:
        return torch.randperm(len(self), generator=torch.Generator().manual_seed(self.seed * 1_000_003 + epoch))

    def batch(self, step: int, size: int, rows: range | None = None) -> dict[str, torch.Tensor]:
        """``semantics`` uint8[B, X, Y, Z] class ids, ``ego`` bool[B, X, Y, Z], ``valid`` bool[B, X, Y, Z] of step ``step``
        (only the batch's ``rows``, if given: a rank's shard)."""
        items = self.order.indices(step, size)
        if rows is not None:
            items = items[rows.start : rows.stop]
        arrays = [self._clip_arrays(i // self.frames) for i in items]
        frames = [i % self.frames for i in items]
        semantics = np.stack([a[0][f] for a, f in zip(arrays, frames)])
        voxels = semantics[0].size
        masks = [
            np.unpackbits(np.stack([a[k][f] for a, f in zip(arrays, frames)]), axis=1, count=voxels).view(bool).reshape(semantics.shape)
            for k in (1, 2)
        ]
        return {"semantics": torch.from_numpy(semantics), "ego": torch.from_numpy(masks[0]), "valid": torch.from_numpy(masks[1])}


def save_tokenizer(folder: str | os.PathLike[str], model: SceneTokenizer, step: int = 0) -> Path:
    """Write ``model`` as a tokenizer checkpoint without a train state (loadable, not resumable); returns the folder."""
    weights = {k: v.detach().cpu() for k, v in model.state_dict().items()}
    return save_checkpoint(folder, {KIND_KEY: KIND, "step": int(step), "config": model.config.to_dict()}, weights, kind_key=KIND_KEY)


def refuse_old_format(folder: Path) -> None:
    """Raise :class:`~adr1.train.checkpoint.CheckpointError` for a tokenizer folder of the format before (no ``config.json``)."""
    if not (folder / CONFIG_FILE).is_file() and (folder / OLD_FORMAT_FILES[0]).is_file():
        raise CheckpointError(
            f"{folder}: a tokenizer of an older adr1 ({' + '.join(OLD_FORMAT_FILES)}), which this adr1 no "
            "longer reads; retrain it: adr1 train-tokenizer --data DATA --out NEW_FOLDER"
        )


def read_tokenizer_config(folder: str | os.PathLike[str]) -> dict[str, Any]:
    """The tokenizer checkpoint's ``config.json``; a folder of the old format is refused with a message saying so."""
    folder = Path(folder)
    refuse_old_format(folder)
    meta = read_config(folder, KIND_KEY)
    if meta[KIND_KEY] != KIND:
        raise CheckpointError(f"{folder / CONFIG_FILE}: key {KIND_KEY!r} is {meta[KIND_KEY]!r}, expected {KIND!r}")
    if not isinstance(meta.get("config"), dict):
        raise CheckpointError(f"{folder / CONFIG_FILE}: missing object field 'config'")
    return meta


def weights_sha256(folder: str | os.PathLike[str]) -> str:
    """The sha256 of the tokenizer checkpoint's weights file (what a world model trained on it records)."""
    meta = read_tokenizer_config(folder)
    return hashlib.sha256((Path(folder) / meta["files"][MODEL]).read_bytes()).hexdigest()


def load_tokenizer(folder: str | os.PathLike[str], expected: TokenizerConfig | None = None) -> SceneTokenizer:
    """The tokenizer saved in ``folder`` (train mode, on the CPU).

    With ``expected``, a checkpoint of another grid or configuration raises
    :class:`~adr1.train.checkpoint.CheckpointError` naming the file and the differing fields.
    """
    folder = Path(folder)
    meta = read_tokenizer_config(folder)
    where = folder / CONFIG_FILE
    try:
        config = TokenizerConfig.from_dict(meta["config"], where=f"{where}: field 'config'")
    except ValueError as err:
        raise CheckpointError(str(err)) from None
    if expected is not None and config != expected:
        if not config.grid.same_as(expected.grid):
            raise CheckpointError(
                f"{where}: field 'config.grid' is {config.grid.shape} ({config.grid.name}); "
                f"this run uses grid {expected.grid.shape} ({expected.grid.name})"
            )
        raise CheckpointError(
            f"{where}: tokenizer config (preset {config.name!r}) differs from the expected one "
            f"(preset {expected.name!r}): field {'; field '.join(differing_fields(config.to_dict(), expected.to_dict()))}"
        )
    return load_model(folder, meta, lambda: SceneTokenizer(config))


def plot_loss_curve(records: Sequence[dict[str, Any]], path: Path) -> Path:
    """Loss parts (log scale), codebook usage and perplexity per step, as a PNG at ``path``."""
    return plot_training_curves(
        records,
        {
            "tokenizer losses": ("total", "class", "lovasz", "ego", "vq"),
            "codebook used (fraction)": ("codebook_usage",),
            "codebook perplexity": ("perplexity",),
            "validation reconstruction IoU (%)": ("val_miou", "val_obstacle_iou", "val_dynamic_iou", "val_ego_iou"),
        },
        path,
        log_scale=("tokenizer losses",),
    )


def _validation_batches(
    store: DatasetStore, split: str, frames: int, batch_size: int, seed: int, frame: str
) -> list[dict[str, torch.Tensor]]:
    """The first ``frames`` frames (in the seeded order, convention ``frame``) of the store's ``split``, or none without that split."""
    if frames <= 0 or split not in store.splits():
        return []
    sampler = FrameSampler(store, split, seed, frame)
    size = min(batch_size, frames)
    batches = [sampler.batch(step, size) for step in range(-(-frames // size))]
    left = frames - size * (len(batches) - 1)
    batches[-1] = {key: value[:left] for key, value in batches[-1].items()}
    return batches


class _TokenizerTrainer:
    """The scene tokenizer as a :class:`~adr1.train.loop.Trainer`: reconstruction of sampled frames (this rank's shard of
    each batch), validation at checkpoints."""

    kind_key, kind, name = KIND_KEY, KIND, "train-tokenizer"

    def __init__(
        self,
        config: TokenizerConfig,
        sampler: FrameSampler,
        validation: list[dict[str, torch.Tensor]],
        settings: TrainSettings,
        split: str,
        out: Path,
        ctx: DistributedContext,
        device: torch.device,
        lovasz: str = "histogram",
        data: dict[str, Any] | None = None,
    ) -> None:
        self.lovasz, self.data = lovasz, data or {}
        self.generators: dict[str, torch.Generator] = {}
        self.config, self.sampler, self.validation, self.settings = config, sampler, validation, settings
        self.split, self.out = split, out
        self.batch_size, self.ctx, self.device, self.rows = settings.batch_size, ctx, device, ctx.shard(settings.batch_size)
        torch.manual_seed(sampler.seed)
        self.model = SceneTokenizer(config, distributed=ctx.world > 1)
        self.model.init_output_bias(
            *class_frequencies(
                (sampler.batch(step, self.batch_size) for step in range(PRIOR_BATCHES)), self.model.num_classes, config.grid.shape[2]
            )
        )
        self.model.to(device)
        self.forward: torch.nn.Module = self.model
        self.quality: dict[str, Any] | None = None

    def parameters(self) -> Any:
        return self.model.parameters()

    def fingerprint(self) -> dict[str, Any]:
        return {"config": self.config.to_dict(), "split": self.split, "data": self.data}

    def begin(self, start: int) -> None:
        self.forward = self.ctx.wrap(self.model, self.device)
        self.model.train()

    def train_step(self, step: int, optimizer: torch.optim.Optimizer) -> dict[str, Any]:
        batch = {k: v.to(self.device) for k, v in self.sampler.batch(step, self.batch_size, self.rows).items()}
        with autocast(self.device, self.settings.bf16):
            class_logits, ego_logits, indices, vq_loss = self.forward(batch["semantics"], batch["ego"])
        class_logits, ego_logits, vq_loss = class_logits.float(), ego_logits.float(), vq_loss.float()
        parts = tokenizer_loss(
            class_logits, ego_logits, vq_loss, batch["semantics"], batch["ego"], batch["valid"], self.config, self.lovasz
        )
        apply_update(parts["total"], optimizer, list(self.model.parameters()), self.settings.grad_clip)
        usage, perplexity = codebook_usage(self.ctx.gather_rows(indices, self.rows, self.batch_size), self.config.codebook_size)
        with torch.no_grad():
            valid = batch["valid"]
            hits = self.ctx.sum(torch.stack([(class_ids(class_logits) == batch["semantics"])[valid].sum(), valid.sum()]).double())
            accuracy = float(hits[0] / hits[1]) if bool(hits[1] > 0) else 0.0
        logged = self.ctx.mean({k: float(v.detach()) for k, v in parts.items()}, self.device)
        return {**logged, "accuracy": accuracy, "codebook_usage": usage, "perplexity": perplexity}

    def checkpoint_extra(self, step: int, record: dict[str, Any], final: bool) -> dict[str, Any]:
        if self.validation:
            self.quality = {"step": step, **reconstruction_quality(self.model, self.validation)}
            record.update({f"val_{key}": self.quality[key] for key in ("miou", "obstacle_iou", "dynamic_iou", "ego_iou", "ego_centroid_m")})
            atomic_write_bytes(self.out / QUALITY_FILE, (json.dumps(self.quality, indent=1) + "\n").encode())
        return {"lovasz": {"mode": self.lovasz, "bins": LOVASZ_BINS}}

    def postfix(self, record: dict[str, Any]) -> dict[str, str]:
        return {"loss": f"{record['total']:.3f}", "acc": f"{record['accuracy']:.3f}", "codes": f"{record['codebook_usage']:.2f}"}

    def plot(self, records: Sequence[dict[str, Any]], out: Path) -> None:
        plot_loss_curve(records, out / CURVE_FILE)


def train_tokenizer(
    store_or_path: DatasetStore | str | os.PathLike[str],
    out_dir: str | os.PathLike[str],
    preset: str | TokenizerConfig = "tiny",
    settings: TrainSettings = TOKENIZER_TRAINING,
    progress: bool = True,
    split: str = "train",
    validation_frames: int = 16,
    validation_split: str = "val",
    device: str = DEFAULT_DEVICE,
    lovasz: str = "histogram",
    frame: str = "ego",
    counterfactual: DatasetStore | str | os.PathLike[str] | None = None,
) -> dict[str, Any]:
    """Train (or resume) a tokenizer to ``settings.steps`` total steps on ``device``; returns a summary dict.

    It reads every frame of the store's ``split`` and, with ``counterfactual`` (a pool of
    ``adr1 synthesize``), every frame of that pool too, in convention ``frame`` (``"ego"``:
    each frame ego-centred at its own pose; ``"anchor"``: as stored); validation frames are seen
    in the same convention. Both are recorded in ``config.json`` (``data``) and are part of the resume key.

    ``preset`` is a preset name or a :class:`TokenizerConfig`; its grid must be the store's.
    A checkpoint already in ``out_dir`` is resumed (its config and settings must equal this
    run's, else :class:`~adr1.train.run.RunMismatchError` naming the fields). A checkpoint is
    written every ``settings.checkpoint_every`` steps and at the end, each with the reconstruction
    quality on ``validation_frames`` frames of ``validation_split`` (skipped when 0 or the
    store has no such split). ``lovasz`` is the Lovász term's ``mode``
    (:func:`~adr1.world_model.losses.lovasz_softmax`: ``"histogram"``, or the exact ``"sort"``); it is
    recorded in ``config.json`` (``lovasz``) but not part of the resume key, so a checkpoint
    made before the option, or with the other mode, resumes (the two agree to 2/K).
    Summary keys: ``step``, ``last`` (the final metrics record),
    ``quality`` (the last measurement of this call or ``None``; rank 0's), ``out``. Under torchrun every rank
    calls this; the batch size must be divisible by the number of ranks.
    """
    ctx = DistributedContext.setup(device=device)
    try:
        return _train(
            ctx,
            store_or_path,
            Path(out_dir),
            preset,
            settings,
            progress,
            (split, validation_frames, validation_split),
            device,
            lovasz,
            frame,
            counterfactual,
        )
    finally:
        ctx.close()


def _train(
    ctx: DistributedContext,
    store_or_path: DatasetStore | str | os.PathLike[str],
    out: Path,
    preset: str | TokenizerConfig,
    settings: TrainSettings,
    progress: bool,
    splits: tuple[str, int, str],
    device: str,
    lovasz: str,
    frame: str,
    counterfactual: DatasetStore | str | os.PathLike[str] | None,
) -> dict[str, Any]:
    split, validation_frames, validation_split = splits
    if lovasz not in LOVASZ_MODES:
        raise ValueError(f"train_tokenizer: lovasz must be one of {LOVASZ_MODES}, got {lovasz!r}")
    if settings.batch_size % ctx.world:
        raise ValueError(f"batch size {settings.batch_size} must be divisible by the {ctx.world} processes")
    store = open_store(store_or_path)
    config = tokenizer_preset(preset) if isinstance(preset, str) else preset
    store.grid.require_same(config.grid, f"tokenizer preset {config.name!r} vs store {store.root}")
    refuse_old_format(out)
    extra = [] if counterfactual is None else [open_store(counterfactual)]
    sampler = FrameSampler(store, split, settings.seed, frame, extra)
    validation = _validation_batches(store, validation_split, validation_frames, settings.batch_size, settings.seed, frame)
    data = {"frame": sampler.frame, "counterfactual": None if not extra else str(Path(extra[0].root).resolve())}
    trainer = _TokenizerTrainer(config, sampler, validation, settings, split, out, ctx, ctx.device(device), lovasz, data)
    result = fit(trainer, out, settings, ctx, progress=progress)
    return {"step": result.step, "last": result.records[-1] if result.records else None, "quality": trainer.quality, "out": str(out)}
