"""Data-parallel training over ``torch.distributed`` (torchrun; gloo on CPUs, NCCL on GPUs): one context for every trainer.

Each rank takes a contiguous shard of the step's batch (:meth:`DistributedContext.shard`), and
the gradients of the shards are combined into the full batch's, either by
``DistributedDataParallel`` (:meth:`DistributedContext.wrap`, for a model trained through its
``forward``) or by an explicit all-reduce (:meth:`DistributedContext.sum_gradients`, for a loss
that is not a module's ``forward``, such as a policy's ``log_prob``). Rank 0 writes.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from dataclasses import dataclass

import torch
import torch.distributed as dist

from adr1.train.device import DEFAULT_DEVICE, resolve_device


@dataclass(frozen=True)
class DistributedContext:
    """This process's place in the job: ``rank`` of ``world`` processes; ``owns_group`` if it started the group."""

    rank: int = 0
    world: int = 1
    owns_group: bool = False

    @classmethod
    def setup(cls, backend: str | None = None, device: str = DEFAULT_DEVICE) -> DistributedContext:
        """Join the process group: the one already initialised, else torchrun's (``WORLD_SIZE`` > 1), else none.

        ``backend`` defaults to NCCL when the run computes on CUDA (``device``, a name for
        :func:`~adr1.train.device.resolve_device`), gloo when it computes on the CPU.
        """
        if dist.is_available() and dist.is_initialized():
            return cls(dist.get_rank(), dist.get_world_size(), False)
        world = int(os.environ.get("WORLD_SIZE", "1"))
        if world <= 1:
            return cls()
        if not dist.is_available():
            raise RuntimeError(f"WORLD_SIZE is {world} but this torch build has no torch.distributed")
        dist.init_process_group(backend or ("nccl" if resolve_device(device).type == "cuda" else "gloo"))
        return cls(dist.get_rank(), dist.get_world_size(), True)

    @property
    def is_main(self) -> bool:
        """Rank 0 writes checkpoints, metrics and pictures."""
        return self.rank == 0

    def device(self, name: str = DEFAULT_DEVICE) -> torch.device:
        """The device this rank computes on: :func:`~adr1.train.device.resolve_device` of ``name`` (``auto``: the
        ``LOCAL_RANK``'th GPU when CUDA is available, else the CPU; a ``cuda`` without an index gets ``LOCAL_RANK``'s)."""
        return resolve_device(name, self.rank if self.world > 1 else 0)

    def shard(self, size: int) -> range:
        """This rank's contiguous rows of a batch of ``size`` (sizes differ by at most one; a rank may get none)."""
        lo = self.rank * size // self.world
        return range(lo, (self.rank + 1) * size // self.world)

    def wrap(self, module: torch.nn.Module, device: torch.device) -> torch.nn.Module:
        """``module`` inside ``DistributedDataParallel`` when there are several ranks, else itself."""
        if self.world == 1:
            return module
        return torch.nn.parallel.DistributedDataParallel(module, device_ids=[device.index] if device.type == "cuda" else None)

    def broadcast_parameters(self, module: torch.nn.Module) -> None:
        """Make every rank's parameters and buffers rank 0's."""
        if self.world > 1:
            for tensor in [*module.parameters(), *module.buffers()]:
                dist.broadcast(tensor.data, src=0)

    def sum_gradients(self, parameters: Iterable[torch.nn.Parameter]) -> None:
        """Replace each gradient by its sum over ranks (a missing gradient counts as zeros), in one flat all_reduce."""
        if self.world == 1:
            return
        params = [p for p in parameters if p.requires_grad]
        grads: list[torch.Tensor] = []
        for p in params:
            if p.grad is None:
                p.grad = torch.zeros_like(p)
            grads.append(p.grad)
        flat = torch.cat([g.reshape(-1) for g in grads])
        dist.all_reduce(flat, op=dist.ReduceOp.SUM)
        offset = 0
        for g in grads:
            n = g.numel()
            g.copy_(flat[offset : offset + n].view_as(g))
            offset += n

    def gather_rows(self, local: torch.Tensor, rows: range, total: int) -> torch.Tensor:
        """The full [total, ...] tensor of which this rank holds ``local`` = rows ``rows`` (others' rows summed in)."""
        full = torch.zeros((total, *local.shape[1:]), dtype=local.dtype, device=local.device)
        full[rows.start : rows.stop] = local
        if self.world > 1:
            dist.all_reduce(full, op=dist.ReduceOp.SUM)
        return full

    def sum(self, value: torch.Tensor) -> torch.Tensor:
        """``value`` summed over ranks (a copy)."""
        out = value.detach().clone()
        if self.world > 1:
            dist.all_reduce(out, op=dist.ReduceOp.SUM)
        return out

    def mean(self, values: dict[str, float], device: torch.device) -> dict[str, float]:
        """Each value averaged over ranks (float64), the dict itself with one rank."""
        if self.world == 1:
            return values
        tensor = torch.tensor(list(values.values()), dtype=torch.float64, device=device)
        dist.all_reduce(tensor)
        return dict(zip(values, (tensor / self.world).tolist()))

    def barrier(self) -> None:
        """Wait for every rank."""
        if self.world > 1:
            dist.barrier()

    def close(self) -> None:
        """Leave the process group if this process started it."""
        if self.owns_group and dist.is_initialized():
            dist.destroy_process_group()
