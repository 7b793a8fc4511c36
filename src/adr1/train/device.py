"""The torch device of every command that runs a model, bf16 autocast on CUDA, and which process reports.

Every sub-command that runs a model takes ``--device`` (:func:`add_device_flag`) with one default,
``auto``, and :func:`resolve_device` turns the name into a :class:`torch.device`: ``auto`` is the
GPU when torch sees one and the CPU otherwise; a GPU without an index (``auto`` or ``cuda``) is
``cuda:LOCAL_RANK`` under torchrun, so each rank takes its own. Under torchrun only rank 0
(:func:`is_main_process`) prints results and writes files.

Importing this module does not import torch (``adr1 --help`` builds every parser without it).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import re
import sys
from typing import TYPE_CHECKING, Any, TypeVar

if TYPE_CHECKING:
    import torch

DEFAULT_DEVICE = "auto"
"""The ``--device`` default of every command."""
DEVICE_HELP = "torch device: auto (cuda when torch sees a GPU, else cpu), cpu, cuda or cuda:N; under torchrun, cuda is cuda:LOCAL_RANK"
_DEVICE_NAME = re.compile(r"auto|cpu|cuda(:\d+)?")
_Model = TypeVar("_Model")


def device_name(text: str) -> str:
    """``text`` if it is a device name :func:`resolve_device` takes (``auto``, ``cpu``, ``cuda``, ``cuda:N``), else a ValueError."""
    if not isinstance(text, str) or _DEVICE_NAME.fullmatch(text) is None:
        raise ValueError(f"device must be auto, cpu, cuda or cuda:N (N a GPU index), got {text!r}")
    return text


def _device_arg(text: str) -> str:
    try:
        return device_name(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


def add_device_flag(parser: argparse.ArgumentParser | argparse._ArgumentGroup, what: str = "") -> None:
    """Add ``--device`` (default :data:`DEFAULT_DEVICE`) to ``parser``; ``what`` says what runs there (help text)."""
    parser.add_argument(
        "--device", type=_device_arg, default=DEFAULT_DEVICE, metavar="DEVICE", help=f"{what + ': ' if what else ''}{DEVICE_HELP}"
    )


def resolve_device(name: str = DEFAULT_DEVICE, local_rank: int | None = None) -> torch.device:
    """The :class:`torch.device` of device name ``name`` (:func:`device_name`), made the current CUDA device if it is one.

    ``auto`` is ``cuda`` when ``torch.cuda.is_available()``, else ``cpu``. A ``cuda`` without an index
    gets ``LOCAL_RANK`` (torchrun's), else ``local_rank``, else 0. A CUDA name on a machine where torch
    sees no GPU is a ValueError saying so.
    """
    import torch

    name = device_name(name)
    if name == "auto":
        name = "cuda" if torch.cuda.is_available() else "cpu"
    device = torch.device(name)
    if device.type != "cuda":
        return device
    if not torch.cuda.is_available():
        raise ValueError(f"device {name!r}: this torch ({torch.__version__}) sees no CUDA GPU; use --device cpu or auto")
    index: int | None = device.index  # None for a bare "cuda" (torch's stubs say int)
    if index is None:
        device = torch.device("cuda", int(os.environ.get("LOCAL_RANK", local_rank if local_rank is not None else 0)))
    count = torch.cuda.device_count()
    if device.index >= count:
        raise ValueError(f"device {str(device)!r}: torch sees {count} CUDA GPU(s) here, cuda:0 .. cuda:{count - 1}")
    torch.cuda.set_device(device)
    return device


def to_device(model: _Model, device: str | torch.device) -> _Model:
    """``model`` moved to ``device`` (a name for :func:`resolve_device`, or a device) when it is a torch module (a
    learned planner or world model), else ``model`` itself untouched (rule-based planners and reference world
    models compute with NumPy; torch is then not even imported)."""
    torch = sys.modules.get("torch")
    if torch is not None and isinstance(model, torch.nn.Module):
        model.to(resolve_device(device) if isinstance(device, str) else device)
    return model


def autocast(device: torch.device, enabled: bool = True) -> Any:
    """The context a training forward runs in: bfloat16 autocast on a CUDA ``device`` when ``enabled``, else a no-op.

    The CPU never autocasts (bf16 matmuls are slower there than float32 on most CPUs, and the tests
    compare CPU runs bit for bit).
    """
    if not (enabled and device.type == "cuda"):
        return contextlib.nullcontext()
    import torch

    return torch.autocast(device_type="cuda", dtype=torch.bfloat16)


def is_main_process() -> bool:
    """True unless this process is a torchrun rank other than 0 (``RANK`` > 0): the one process that prints and writes."""
    return int(os.environ.get("RANK", "0")) == 0
