"""Data-parallel GRPO over ``torch.distributed`` (torchrun; gloo on CPU, NCCL on GPUs).

Each rank takes a contiguous shard of the step's batch of observations (groups stay whole, so
advantages need no communication), scales its loss by its share of the batch, and the
gradients are summed over ranks with ``all_reduce``: the sum of the scaled shard gradients is
the gradient of the full-batch mean, so every rank takes the same optimiser step as a single
process on the whole batch. ``log_prob`` is not a module's ``forward``, so
``DistributedDataParallel``'s hooks would not see it; the gradients are reduced explicitly.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from collections.abc import Iterable

import torch
import torch.distributed as dist


@dataclass(frozen=True)
class Ranks:
    """This process's place in the job: ``rank`` of ``world`` processes; ``owns_group`` if it started the group."""

    rank: int = 0
    world: int = 1
    owns_group: bool = False

    @classmethod
    def setup(cls, backend: str | None = None) -> Ranks:
        """Join the process group: the one already initialised, else torchrun's (``WORLD_SIZE`` > 1), else none.

        ``backend`` defaults to NCCL when CUDA is available, gloo otherwise.
        """
        if dist.is_available() and dist.is_initialized():
            return cls(dist.get_rank(), dist.get_world_size(), False)
        world = int(os.environ.get("WORLD_SIZE", "1"))
        if world <= 1:
            return cls()
        if not dist.is_available():
            raise RuntimeError(f"WORLD_SIZE is {world} but this torch build has no torch.distributed")
        dist.init_process_group(backend or ("nccl" if torch.cuda.is_available() else "gloo"))
        return cls(dist.get_rank(), dist.get_world_size(), True)

    @property
    def is_main(self) -> bool:
        """Rank 0 writes checkpoints, metrics and pictures."""
        return self.rank == 0

    def shard(self, size: int) -> range:
        """This rank's contiguous rows of a batch of ``size`` (sizes differ by at most one; a rank may get none)."""
        lo = self.rank * size // self.world
        return range(lo, (self.rank + 1) * size // self.world)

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
            g.copy_(flat[offset:offset + n].view_as(g))
            offset += n

    def gather_rows(self, local: torch.Tensor, rows: range, total: int) -> torch.Tensor:
        """The full [total, ...] tensor of which this rank holds ``local`` = rows ``rows`` (others' rows summed in)."""
        full = torch.zeros((total, *local.shape[1:]), dtype=local.dtype, device=local.device)
        full[rows.start:rows.stop] = local
        if self.world > 1:
            dist.all_reduce(full, op=dist.ReduceOp.SUM)
        return full

    def sum(self, value: torch.Tensor) -> torch.Tensor:
        """``value`` summed over ranks (a copy)."""
        out = value.detach().clone()
        if self.world > 1:
            dist.all_reduce(out, op=dist.ReduceOp.SUM)
        return out

    def barrier(self) -> None:
        """Wait for every rank."""
        if self.world > 1:
            dist.barrier()

    def close(self) -> None:
        """Leave the process group if this process started it."""
        if self.owns_group and dist.is_initialized():
            dist.destroy_process_group()
