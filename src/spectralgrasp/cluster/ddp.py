"""Data-parallel training under torchrun: the few calls a training loop needs, and nothing else.

`torchrun --nproc_per_node N [--nnodes M --rdzv-endpoint HOST:PORT] $(which spectralgrasp) train ...`
starts N processes per node and gives each RANK, WORLD_SIZE, LOCAL_RANK and the rendezvous
address in its environment. `init_distributed()` reads them: without them (a plain
`spectralgrasp train`) it returns a one-process context and every helper below is a no-op, so the
training loop is the same code in both cases.

What changes with N processes (DistributedDataParallel):
  * every process holds a full copy of the model; each optimiser step, the gradients are averaged
    over the processes (an all-reduce inside `backward()`), so the copies stay identical;
  * each process sees 1/N of every epoch (`shard_sampler`: a DistributedSampler, which shuffles
    with the same seed on every rank and gives rank r every N-th index, padding the last round
    so every rank does the same number of steps, which the all-reduce needs);
  * with the per-process batch unchanged the global batch is N times larger: an epoch has N times
    fewer optimiser steps. That is the usual DDP convention; it is why N-process accuracy matches
    the 1-process run only within a tolerance, not bit for bit;
  * only rank 0 writes (`ctx.is_writer`); metrics that every rank computes on its own shard are
    averaged with `all_reduce_mean` before rank 0 reports them.
Backend: gloo on CPU, nccl when the process has a GPU (one GPU per process, `LOCAL_RANK`).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class DistContext:
    """Where this process stands in a torchrun job (a one-process job without torchrun)."""

    rank: int = 0
    world_size: int = 1
    local_rank: int = 0
    backend: str | None = None  # None: no process group
    device: str = "cpu"

    @property
    def distributed(self) -> bool:
        return self.backend is not None

    @property
    def is_writer(self) -> bool:
        """Only rank 0 writes the model folder, logs and figures."""
        return self.rank == 0


def launched_by_torchrun() -> bool:
    return "RANK" in os.environ and "WORLD_SIZE" in os.environ


def init_distributed(device: str | None = None) -> DistContext:
    """Join the torchrun job this process belongs to (gloo on CPU, nccl on GPU), or return the
    one-process context. `device` 'cpu' forces gloo even where there is a GPU."""
    if not launched_by_torchrun():
        return DistContext(device=device or "cpu")
    import torch
    import torch.distributed as dist

    rank, world = int(os.environ["RANK"]), int(os.environ["WORLD_SIZE"])
    local = int(os.environ.get("LOCAL_RANK", "0"))
    use_gpu = device != "cpu" and torch.cuda.is_available()
    backend = "nccl" if use_gpu else "gloo"
    dev = "cpu"
    if use_gpu:
        torch.cuda.set_device(local)
        dev = f"cuda:{local}"
    if not dist.is_initialized():
        dist.init_process_group(backend=backend)
    return DistContext(rank=rank, world_size=world, local_rank=local, backend=backend, device=dev)


def wrap_model(model: Any, ctx: DistContext) -> Any:
    """The model to train: DistributedDataParallel in a torchrun job, the model itself otherwise.
    Save `unwrap(model)`, not the wrapper."""
    if not ctx.distributed:
        return model
    from torch.nn.parallel import DistributedDataParallel

    return DistributedDataParallel(model, device_ids=[ctx.local_rank] if ctx.device.startswith("cuda") else None)


def unwrap(model: Any) -> Any:
    return getattr(model, "module", model)


def shard_sampler(dataset: Any, ctx: DistContext, shuffle: bool = True, seed: int = 0) -> Any:
    """A DistributedSampler over a map-style dataset in a torchrun job; None otherwise (the
    DataLoader then shuffles as before). Call `set_epoch(sampler, epoch)` every epoch."""
    if not ctx.distributed:
        return None
    from torch.utils.data.distributed import DistributedSampler

    return DistributedSampler(
        dataset, num_replicas=ctx.world_size, rank=ctx.rank, shuffle=shuffle, seed=seed, drop_last=False
    )


def set_epoch(sampler: Any, epoch: int) -> None:
    if sampler is not None:
        sampler.set_epoch(epoch)


def all_reduce_mean(value: float, ctx: DistContext, weight: float = 1.0) -> float:
    """The weighted mean of `value` over the ranks (each rank's `weight`, e.g. its sample count)."""
    if not ctx.distributed:
        return float(value)
    import torch
    import torch.distributed as dist

    t = torch.tensor(
        [float(value) * weight, float(weight)],
        dtype=torch.float64,
        device=ctx.device if ctx.backend == "nccl" else "cpu",
    )
    dist.all_reduce(t)
    return float(t[0] / t[1]) if float(t[1]) else float("nan")


def barrier(ctx: DistContext) -> None:
    if ctx.distributed:
        import torch.distributed as dist

        dist.barrier()


def shutdown(ctx: DistContext) -> None:
    if ctx.distributed:
        import torch.distributed as dist

        if dist.is_initialized():
            dist.destroy_process_group()


__all__ = [
    "DistContext",
    "init_distributed",
    "launched_by_torchrun",
    "wrap_model",
    "unwrap",
    "shard_sampler",
    "set_epoch",
    "all_reduce_mean",
    "barrier",
    "shutdown",
]
