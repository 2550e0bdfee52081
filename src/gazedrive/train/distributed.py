"""Multi-process data-parallel training on ``torch.distributed`` (gloo on CPU, nccl on CUDA).

Launch the normal CLI under torchrun, for example::

    torchrun --standalone --nproc-per-node 2 -m gazedrive.cli train driver --data DS --out RUN
    torchrun --standalone --nproc-per-node 2 -m gazedrive.cli.train driver --data DS --out RUN
    torchrun --standalone --nproc-per-node 2 --no-python gazedrive train driver --data DS --out RUN

torchrun sets ``RANK``/``WORLD_SIZE``/``LOCAL_RANK``; :func:`init` picks them up (a plain
run is world size 1 and needs no process group). Every rank holds the whole dataset and the
same model; each global batch is split into contiguous per-rank shards, every rank computes
the gradient of its shard, and one all-reduce of a flat buffer sums the shard gradients
weighted by shard size — the full-batch mean gradient, whatever the number of ranks. Only
rank 0 writes files; all ranks read checkpoints when resuming.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from datetime import timedelta

import torch
import torch.distributed as dist


@dataclass(frozen=True)
class DistContext:
    rank: int = 0
    world: int = 1
    local_rank: int = 0
    device: torch.device = field(default_factory=lambda: torch.device("cpu"))

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    @property
    def active(self) -> bool:
        return self.world > 1


def init(device: str = "auto") -> DistContext:
    """Join the torchrun process group if there is one; choose the device."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    local_rank = int(os.environ.get("LOCAL_RANK", "0"))
    use_cuda = device == "cuda" or (device == "auto" and torch.cuda.is_available())
    if use_cuda:
        torch.cuda.set_device(local_rank)
        dev = torch.device("cuda", local_rank)
    else:
        dev = torch.device("cpu")
    if world > 1 and not dist.is_initialized():
        backend = "nccl" if dev.type == "cuda" else "gloo"
        dist.init_process_group(backend, timeout=timedelta(minutes=30))
    return DistContext(rank=rank, world=world, local_rank=local_rank, device=dev)


def shutdown(ctx: DistContext) -> None:
    if ctx.active and dist.is_initialized():
        dist.destroy_process_group()


def barrier(ctx: DistContext) -> None:
    if ctx.active:
        dist.barrier()


def all_reduce_gradients(ctx: DistContext, params: list[torch.Tensor], weight: float) -> None:
    """``grad ← Σ_ranks weight_r · grad_r`` for every parameter, in one flat all-reduce."""
    grads = [p.grad for p in params]
    if not ctx.active:
        if weight != 1.0:
            torch._foreach_mul_(grads, weight)
        return
    flat = torch.cat([g.reshape(-1) for g in grads]).mul_(weight)
    dist.all_reduce(flat)
    offset = 0
    for g in grads:
        n = g.numel()
        g.copy_(flat[offset : offset + n].view_as(g))
        offset += n


def all_reduce_sum(ctx: DistContext, values: torch.Tensor) -> torch.Tensor:
    """Sum a small float64 tensor (metric sums and counts) over the ranks."""
    if ctx.active:
        values = values.to(ctx.device, copy=True)
        dist.all_reduce(values)
        values = values.cpu()
    return values
