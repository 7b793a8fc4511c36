"""Model checkpoints: a folder of safetensors weights plus a JSON config, never a pickle.

Every trainer writes this format (through :mod:`adr1.train.loop`); ``config.json`` names the
model's kind under a key of its own (``planner`` for planners, ``world_model`` for world models,
``tokenizer`` for the scene tokenizer).
Layout (step N written as six digits or more)::

    config.json                     {"planner": kind, "format": 2, "step": N,
                                     "files": {"model": "model-00000N.safetensors",
                                               "train_state": "train_state-00000N.safetensors"},
                                     "provenance": adr1.provenance.provenance(),
                                     ...planner-specific keys}
    model-00000N.safetensors        the weights (metadata: {"step": "N"})
    train_state-00000N.safetensors  optimiser moments ``optim.<param index>.<slot>``, generator states
                                    ``rng.<name>`` (``rng.torch``: torch's global generator) (same metadata)

A save is all-or-nothing: the step-named tensor files are written first (each atomically),
then ``config.json`` is atomically replaced by one that names them; only after that are the
files of earlier steps deleted. ``config.json`` is the single commit point: a reader follows
the names in it and ignores every other file, so a run killed at any moment leaves the
previous complete checkpoint readable and resumable, and the next save removes the leftovers.
Equal tensors give equal bytes (the safetensors metadata has a single key, as it writes
metadata in no fixed order), so a resumed run can be compared to an uninterrupted one file
by file.

Loading trusts nothing in the folder: ``config.json`` is read by the bounded JSON reader, its
``step`` must be a count, :func:`load_model` compares the shapes the model config implies (built
on torch's ``meta`` device, which allocates nothing) with the weights file's header before the
model is built, and :func:`load_tensors` refuses NaN or infinite values, naming the tensor.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

from adr1.errors import Adr1Error
from adr1.io.atomic import atomic_write_bytes, temp_target
from adr1.io.json_file import read_json_object
from adr1.provenance import provenance

CHECKPOINT_FORMAT = 2
CONFIG_FILE = "config.json"
MODEL = "model"
TRAIN_STATE = "train_state"
PARTS = (MODEL, TRAIN_STATE)
"""The tensor files a checkpoint may hold; ``model`` is required."""
_STEP_FILE = re.compile(rf"^({'|'.join(PARTS)})-(\d{{6,}})\.safetensors$")


OPTIMIZER_PREFIX = "optim"
"""Prefix of the optimiser's tensors in a train-state file."""
RNG_PREFIX = "rng"
"""Prefix of the generator states in a train-state file; ``rng.torch`` is torch's global generator."""
GLOBAL_RNG = "torch"


class CheckpointError(Adr1Error, ValueError):
    """A checkpoint folder is missing a file, malformed or inconsistent; the message names the file."""


def step_file(part: str, step: int) -> str:
    """The file name of tensor file ``part`` (one of :data:`PARTS`) at ``step``."""
    if part not in PARTS:
        raise ValueError(f"checkpoint part must be one of {PARTS}, got {part!r}")
    return f"{part}-{int(step):06d}.safetensors"


KIND_KEYS = ("planner", "tokenizer", "world_model")
"""The key naming what a checkpoint holds, one per kind of checkpoint (its value is the model's kind)."""


def read_config(folder: str | os.PathLike[str], kind_key: str = "planner") -> dict[str, Any]:
    """The checkpoint's ``config.json``, checked for ``kind_key``, ``format``, ``step`` and ``files``."""
    path = Path(folder) / CONFIG_FILE
    config = read_json_object(path, CheckpointError, f"not a {kind_key.replace('_', ' ')} checkpoint (no config.json)")
    other = next((k for k in KIND_KEYS if k != kind_key and isinstance(config.get(k), str)), None)
    if kind_key not in config and other is not None:
        raise CheckpointError(
            f"{path}: a {other.replace('_', ' ')} checkpoint ({config[other]}), not a {kind_key.replace('_', ' ')} checkpoint"
        )
    for key, kind in ((kind_key, str), ("format", int), ("step", int), ("files", dict)):
        value = config.get(key)
        if not isinstance(value, kind) or (kind is int and isinstance(value, bool)):
            raise CheckpointError(f"{path}: key {key!r} must be a {kind.__name__}, got {value!r}")
    if config["step"] < 0:
        raise CheckpointError(f"{path}: key 'step' must be a count of training steps (>= 0), got {config['step']}")
    if config["format"] != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{path}: unknown checkpoint format {config['format']} (this adr1 reads {CHECKPOINT_FORMAT})")
    files = config["files"]
    if MODEL not in files or not set(files) <= set(PARTS):
        raise CheckpointError(f"{path}: key 'files' must name {MODEL!r} and optionally {TRAIN_STATE!r}, got {sorted(files)}")
    for part, name in files.items():
        if name != step_file(part, config["step"]):
            raise CheckpointError(
                f"{path}: key 'files'.{part!r} must be {step_file(part, config['step'])!r} (step {config['step']}), got {name!r}"
            )
    return config


def save_checkpoint(
    folder: str | os.PathLike[str],
    config: dict[str, Any],
    weights: dict[str, Any],
    train_state: dict[str, Any] | None = None,
    kind_key: str = "planner",
) -> Path:
    """Write a checkpoint of ``config`` (must hold ``kind_key`` and ``step``) and torch tensors; returns the folder.

    The folder's previous checkpoint stays readable until ``config.json`` is replaced; its
    tensor files (and any leftovers of interrupted saves) are deleted afterwards.
    """
    from safetensors.torch import save

    folder = Path(folder)
    step = int(config["step"])
    meta = {"step": str(step)}
    parts = {MODEL: weights} if train_state is None else {MODEL: weights, TRAIN_STATE: train_state}
    previous = _referenced_files(folder, kind_key)
    files = {}
    for part, tensors in parts.items():
        name = step_file(part, step)
        data = save({k: v.contiguous() for k, v in tensors.items()}, metadata=meta)
        if name in previous and (folder / name).is_file():
            # Re-saving the step the folder already holds: the committed file must not change under its config.
            if (folder / name).read_bytes() != data:
                raise CheckpointError(
                    f"{folder / name}: step {step} is already checkpointed with other {part} tensors; a step must name one training state"
                )
        else:
            atomic_write_bytes(folder / name, data)
        files[part] = name
    body = {**config, "provenance": provenance(), "format": CHECKPOINT_FORMAT, "files": files}
    atomic_write_bytes(folder / CONFIG_FILE, (json.dumps(body, indent=2, sort_keys=True, allow_nan=False) + "\n").encode("utf-8"))
    keep = set(files.values())
    for path in folder.iterdir():
        leftover_of = temp_target(path.name)  # a write of a killed process
        if (_STEP_FILE.match(path.name) and path.name not in keep) or (
            leftover_of is not None and (leftover_of == CONFIG_FILE or _STEP_FILE.match(leftover_of))
        ):
            path.unlink(missing_ok=True)
    return folder


def _referenced_files(folder: Path, kind_key: str) -> set[str]:
    """The tensor files the folder's current ``config.json`` names (none when there is no readable one)."""
    try:
        return set(read_config(folder, kind_key)["files"].values())
    except (FileNotFoundError, CheckpointError):
        return set()


def _part_file(folder: str | os.PathLike[str], config: dict[str, Any], part: str) -> Path:
    """The path of the tensor file ``part`` that checkpoint ``config`` names; it must exist."""
    where = Path(folder) / CONFIG_FILE
    if part not in config["files"]:
        raise CheckpointError(f"{where}: key 'files' names no {part!r} file (this checkpoint holds {sorted(config['files'])})")
    path = Path(folder) / config["files"][part]
    if not path.is_file():
        raise FileNotFoundError(2, f"checkpoint file named in {where} is missing", str(path))
    return path


def load_tensors(folder: str | os.PathLike[str], config: dict[str, Any], part: str) -> dict[str, Any]:
    """The tensors of ``part`` (``MODEL`` or ``TRAIN_STATE``) of the checkpoint ``config`` (from :func:`read_config`)."""
    from safetensors import SafetensorError, safe_open

    path = _part_file(folder, config, part)
    try:
        with safe_open(str(path), framework="pt") as f:
            meta = f.metadata() or {}
            tensors = {k: f.get_tensor(k) for k in f.keys()}  # noqa: SIM118 (safe_open is no mapping)
    except (SafetensorError, OSError, ValueError):
        raise CheckpointError(f"{path}: not a readable safetensors file (truncated or not safetensors)") from None
    if meta.get("step") != str(config["step"]):
        raise CheckpointError(
            f"{path}: holds step {meta.get('step')!r} but {CONFIG_FILE} says step {config['step']}; "
            "the file does not belong to this checkpoint"
        )
    for name, tensor in tensors.items():
        if tensor.is_floating_point() and not bool(tensor.isfinite().all()):
            bad = int((~tensor.isfinite()).sum())
            raise CheckpointError(
                f"{path}: tensor {name!r} holds {bad} NaN or infinite values of {tensor.numel()}; "
                "the checkpoint is unusable (did its training diverge?)"
            )
    return tensors


def tensor_shapes(path: str | os.PathLike[str]) -> dict[str, tuple[int, ...]]:
    """The name and shape of every tensor in the safetensors file ``path``, read from its header (no data read)."""
    from safetensors import SafetensorError, safe_open

    try:
        with safe_open(str(path), framework="pt") as f:
            return {k: tuple(f.get_slice(k).get_shape()) for k in f.keys()}  # noqa: SIM118 (safe_open is no mapping)
    except (SafetensorError, OSError, ValueError):
        raise CheckpointError(f"{path}: not a readable safetensors file (truncated or not safetensors)") from None


def _require_shapes(folder: str | os.PathLike[str], config: dict[str, Any], wanted: dict[str, tuple[int, ...]]) -> Path:
    """The model file of checkpoint ``config``, whose header must give each tensor the shape ``wanted`` has for it."""
    path = _part_file(folder, config, MODEL)
    stored = tensor_shapes(path)
    if stored != wanted:
        problems = [
            f"tensor {k!r} is {list(stored[k])} there, {list(wanted[k])} by the config"
            for k in wanted
            if stored.get(k, wanted[k]) != wanted[k]
        ]
        missing, extra = sorted(set(wanted) - set(stored)), sorted(set(stored) - set(wanted))
        problems += [f"tensors missing: {', '.join(missing[:3])}"] if missing else []
        problems += [f"tensors the config has no place for: {', '.join(extra[:3])}"] if extra else []
        more = f" (and {len(problems) - 2} more)" if len(problems) > 2 else ""
        raise CheckpointError(f"{path}: weights do not fit the config in {Path(folder) / CONFIG_FILE}: {'; '.join(problems[:2])}{more}")
    return path


def load_weights(model: Any, folder: str | os.PathLike[str], config: dict[str, Any]) -> None:
    """Load the weights of checkpoint ``config`` into ``model`` (a ``torch.nn.Module``): shapes are compared with the
    model file's header before anything is read, and non-finite weights are refused (:func:`load_tensors`)."""
    path = _require_shapes(folder, config, {k: tuple(v.shape) for k, v in model.state_dict().items()})
    try:
        model.load_state_dict(load_tensors(folder, config, MODEL), strict=True)
    except RuntimeError as err:
        raise CheckpointError(f"{path}: weights do not fit the config in {Path(folder) / CONFIG_FILE}: {err}") from None


def load_model(folder: str | os.PathLike[str], config: dict[str, Any], build: Callable[[], Any]) -> Any:
    """``build()`` (a ``torch.nn.Module`` of the checkpoint's configuration) holding the weights of checkpoint ``config``.

    The module is first built on torch's ``meta`` device, which allocates nothing, and its
    ``state_dict`` compared with the shapes in the model file's header: a configuration that does
    not fit its weights (a field edited, an absurd size) is refused naming the tensor before any
    memory is allocated; then it is built for real and loaded (:func:`load_weights`).
    """
    import torch

    with torch.device("meta"):
        _require_shapes(folder, config, {k: tuple(v.shape) for k, v in build().state_dict().items()})
    model = build()
    load_weights(model, folder, config)
    return model


def optimizer_tensors(optimizer: Any) -> dict[str, Any]:
    """The optimiser's per-parameter state as flat tensors ``optim.<index>.<slot>`` (on the CPU), for a train-state file."""
    import torch

    return {
        f"{OPTIMIZER_PREFIX}.{index}.{key}": torch.as_tensor(value).detach().cpu()
        for index, slots in optimizer.state_dict()["state"].items()
        for key, value in slots.items()
    }


def restore_optimizer(optimizer: Any, tensors: dict[str, Any]) -> None:
    """Load the ``optim.*`` tensors of :func:`optimizer_tensors` back into ``optimizer`` (its own hyper-parameters kept)."""
    state: dict[int, dict[str, Any]] = {}
    for name, value in tensors.items():
        if name.startswith(OPTIMIZER_PREFIX + "."):
            _, index, key = name.split(".", 2)
            state.setdefault(int(index), {})[key] = value
    optimizer.load_state_dict({"state": state, "param_groups": optimizer.state_dict()["param_groups"]})


def rng_tensors(generators: dict[str, Any]) -> dict[str, Any]:
    """``rng.torch`` (torch's global generator) and ``rng.<name>`` for each named generator, for a train-state file."""
    import torch

    return {
        f"{RNG_PREFIX}.{GLOBAL_RNG}": torch.get_rng_state(),
        **{f"{RNG_PREFIX}.{name}": g.get_state() for name, g in generators.items()},
    }


def restore_rng(tensors: dict[str, Any], generators: dict[str, Any], where: str) -> None:
    """Set torch's global generator and each named generator to the states of :func:`rng_tensors`."""
    import torch

    missing = sorted(n for n in [GLOBAL_RNG, *generators] if f"{RNG_PREFIX}.{n}" not in tensors)
    if missing:
        raise CheckpointError(
            f"{where}: holds no state of the generators {missing} (keys 'rng.<name>'; a train state "
            "of an older adr1 cannot be resumed: use another --out)"
        )
    torch.set_rng_state(tensors[f"{RNG_PREFIX}.{GLOBAL_RNG}"])
    for name, g in generators.items():
        g.set_state(tensors[f"{RNG_PREFIX}.{name}"])
