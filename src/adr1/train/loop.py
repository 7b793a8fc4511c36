"""The training loop every trainer runs through: resume-or-refuse, steps, checkpoints, metrics, curves, progress.

A trainer (:class:`Trainer`) supplies its model, the parameters to optimise, its named
generators, its fingerprint and one step; :func:`fit` does the rest, the same for all:

1. builds the optimiser of the :class:`~adr1.train.settings.TrainSettings`;
2. resumes from a checkpoint in ``out`` (:mod:`adr1.train.checkpoint`) after checking that its
   ``config.json`` holds the trainer's kind, fingerprint and training settings (:func:`~adr1.train.run.require_same_run`):
   the model's weights, the optimiser's moments, torch's global generator and every named
   generator; ``metrics.jsonl`` is cut back to the checkpoint's step (:mod:`adr1.train.metrics`);
3. for each step sets the learning rate of :func:`~adr1.train.schedule.learning_rate`, calls
   :meth:`Trainer.train_step` and appends its record to ``metrics.jsonl``;
4. writes a checkpoint every ``checkpoint_every`` steps and after the last step (the last one
   step ``stop``), with the trainer's extra ``config.json`` keys and the settings under ``training``;
5. draws the curves at the end. Only rank 0 writes; all ranks step.

A resumed run therefore continues exactly as an uninterrupted one, provided the trainer's draws
depend only on ``(seed, step)`` or on its named generators.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import torch
from tqdm import tqdm

from adr1.io.atomic import remove_leftover_temps
from adr1.train.checkpoint import (
    CONFIG_FILE,
    TRAIN_STATE,
    CheckpointError,
    load_tensors,
    load_weights,
    optimizer_tensors,
    read_config,
    restore_optimizer,
    restore_rng,
    rng_tensors,
    save_checkpoint,
)
from adr1.train.distributed import DistributedContext
from adr1.train.metrics import append_metrics, read_metrics, write_metrics
from adr1.train.run import require_same_run
from adr1.train.schedule import learning_rate
from adr1.train.settings import TrainSettings


class Trainer(Protocol):
    """What a trainer supplies to :func:`fit`."""

    kind_key: str
    """The ``config.json`` key naming the checkpoint's kind (``planner``, ``world_model``, ``tokenizer``)."""
    kind: str
    """Its value (``ego-mlp``, ``iwm``, ...)."""
    generators: dict[str, torch.Generator]
    """Generators the train state saves as ``rng.<name>`` (torch's global one is always saved)."""

    @property
    def model(self) -> torch.nn.Module:
        """What the checkpoint's model file holds (its ``state_dict``)."""

    name: str
    """Shown on the progress bar."""

    def parameters(self) -> Iterable[torch.nn.Parameter]:
        """The parameters the optimiser updates."""

    def fingerprint(self) -> dict[str, Any]:
        """Top-level ``config.json`` keys a resumed run must share (settings, data, model configs, inputs)."""

    def begin(self, start: int) -> None:
        """Called once the model and optimiser hold the checkpoint of step ``start`` (0 for a fresh run)."""

    def train_step(self, step: int, optimizer: torch.optim.Optimizer) -> dict[str, Any]:
        """One update at 0-based ``step`` (the learning rate already set; :func:`apply_update` does the
        optimiser part); returns the step's metrics (JSON-ready)."""

    def checkpoint_extra(self, step: int, record: dict[str, Any], final: bool) -> dict[str, Any]:
        """More ``config.json`` keys for the checkpoint of ``step`` (rank 0 only; may add keys to ``record``)."""

    def postfix(self, record: dict[str, Any]) -> dict[str, str]:
        """What the progress bar shows of a record."""

    def plot(self, records: Sequence[dict[str, Any]], out: Path) -> None:
        """Draw the run's curves into ``out`` (rank 0, at the end, when there are records)."""


@dataclass
class FitResult:
    """What :func:`fit` leaves: the step it ``resumed_from``, the ``step`` reached, every metrics ``records`` (rank 0's
    full history; other ranks': this call's) and ``config``, the ``config.json`` of the folder's checkpoint (rank 0)."""

    resumed_from: int
    step: int
    records: list[dict[str, Any]]
    config: dict[str, Any] | None


def apply_update(
    loss: torch.Tensor,
    optimizer: torch.optim.Optimizer,
    parameters: Sequence[torch.nn.Parameter],
    grad_clip: float | None,
    reduce: Callable[[Sequence[torch.nn.Parameter]], None] | None = None,
) -> float | None:
    """Back-propagate ``loss``, combine gradients over ranks with ``reduce`` (if given), clip their global norm at
    ``grad_clip`` (if set) and take the optimiser step; returns the norm before clipping (``None`` unclipped)."""
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    if reduce is not None:
        reduce(parameters)
    norm = None if grad_clip is None else float(torch.nn.utils.clip_grad_norm_(parameters, grad_clip))
    optimizer.step()
    return norm


def resume(out: Path, trainer: Trainer, optimizer: torch.optim.Optimizer, settings: TrainSettings) -> int:
    """Load the checkpoint in ``out`` into the trainer's model, ``optimizer`` and generators; returns its step (0 without one).

    A checkpoint of another kind, fingerprint or training settings (:meth:`TrainSettings.resume_key`, against
    ``config.json``'s ``training``) raises :class:`~adr1.train.run.RunMismatchError` naming each field.
    """
    where = out / CONFIG_FILE
    if not where.is_file():
        return 0
    config = read_config(out, trainer.kind_key)
    wanted = settings.resume_key()
    stored = config.get("training")
    stored = {k: stored.get(k) for k in wanted} if isinstance(stored, dict) else stored
    require_same_run(
        {**config, "training": stored}, {trainer.kind_key: trainer.kind, **trainer.fingerprint(), "training": wanted}, where, "a checkpoint"
    )
    load_weights(trainer.model, out, config)
    if TRAIN_STATE not in config["files"]:
        raise CheckpointError(f"{where}: names no train_state file to resume from")
    state = load_tensors(out, config, TRAIN_STATE)
    restore_optimizer(optimizer, state)
    restore_rng(state, trainer.generators, str(out / config["files"][TRAIN_STATE]))
    return int(config["step"])


def fit(
    trainer: Trainer,
    out: Path,
    settings: TrainSettings,
    ctx: DistributedContext = DistributedContext(),
    stop: int | None = None,
    progress: bool = True,
) -> FitResult:
    """Train (or resume) ``trainer`` to ``settings.steps`` (or ``stop``, if smaller) with checkpoints in ``out``."""
    out = Path(out)
    parameters = list(trainer.parameters())
    optimizer = settings.make_optimizer(parameters)
    start = resume(out, trainer, optimizer, settings)
    stop = settings.steps if stop is None else min(int(stop), settings.steps)
    records: list[dict[str, Any]] = []
    if ctx.is_main:
        out.mkdir(parents=True, exist_ok=True)
        remove_leftover_temps(out)
        records = read_metrics(out, start)
        write_metrics(out, records)
    ctx.broadcast_parameters(trainer.model)
    trainer.begin(start)
    bar = tqdm(
        total=settings.steps, initial=min(start, settings.steps), desc=trainer.name, unit="step", disable=not (progress and ctx.is_main)
    )
    for step in range(start, stop):
        lr = learning_rate(settings, step)
        for group in optimizer.param_groups:
            group["lr"] = lr
        record = {"step": step + 1, **trainer.train_step(step, optimizer)}
        records.append(record)
        due = (step + 1) % settings.checkpoint_every == 0 or step + 1 == stop
        if ctx.is_main:
            extra = trainer.checkpoint_extra(step + 1, record, step + 1 == stop) if due else {}
            append_metrics(out, record)
            if due:
                meta = {**extra, **trainer.fingerprint(), "training": settings.to_dict(), trainer.kind_key: trainer.kind, "step": step + 1}
                weights = {k: v.detach().cpu() for k, v in trainer.model.state_dict().items()}
                save_checkpoint(
                    out, meta, weights, {**optimizer_tensors(optimizer), **rng_tensors(trainer.generators)}, kind_key=trainer.kind_key
                )
        if due:
            ctx.barrier()
        bar.update(1)
        bar.set_postfix(trainer.postfix(record))
    bar.close()
    config = None
    if ctx.is_main:
        if records:
            trainer.plot(records, out)
        config = read_config(out, trainer.kind_key) if (out / CONFIG_FILE).is_file() else None
    return FitResult(resumed_from=start, step=max(start, stop), records=records, config=config)
