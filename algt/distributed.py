"""Process-group helpers for ``torchrun`` (DistributedDataParallel): nccl on GPU, gloo on CPU.

``torchrun --nproc_per_node N -m algt train ...`` sets ``RANK``, ``WORLD_SIZE``, ``LOCAL_RANK``,
``MASTER_ADDR`` and ``MASTER_PORT``; without them everything runs as a single process (rank 0).
"""

from __future__ import annotations

import os

import torch
import torch.distributed as dist

from algt.device import select_device

__all__ = ["init_distributed", "is_distributed", "rank", "world_size", "is_main_process",
           "barrier", "all_reduce_mean", "all_gather_object", "broadcast_buffers", "cleanup", "usable_cores",
           "default_threads"]


def usable_cores() -> int:
    """Cores this process may run on (its CPU affinity: taskset, cgroups cpusets, ...)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def default_threads() -> int:
    """``train.threads: 0``: the usable cores shared by the processes of this node (torchrun's
    ``LOCAL_WORLD_SIZE``), at least 1. More threads than cores makes OpenMP spin against itself."""
    local = int(os.environ.get("LOCAL_WORLD_SIZE", os.environ.get("WORLD_SIZE", 1)) or 1)
    return max(1, usable_cores() // max(local, 1))


def init_distributed(device: str = "auto") -> torch.device:
    """Join the process group when launched by torchrun; return this process's device
    (:func:`algt.device.select_device` of ``device``: the GPU of its local rank, or the CPU)."""
    chosen = select_device(device, int(os.environ.get("LOCAL_RANK", 0)))
    use_cuda = chosen.type == "cuda"
    if "WORLD_SIZE" in os.environ and int(os.environ["WORLD_SIZE"]) > 1 and not dist.is_initialized():
        if use_cuda:
            torch.cuda.set_device(chosen)
        dist.init_process_group(backend="nccl" if use_cuda else "gloo")
    return chosen


def is_distributed() -> bool:
    return dist.is_available() and dist.is_initialized()


def rank() -> int:
    return dist.get_rank() if is_distributed() else 0


def world_size() -> int:
    return dist.get_world_size() if is_distributed() else 1


def is_main_process() -> bool:
    return rank() == 0


def barrier() -> None:
    if is_distributed():
        dist.barrier()


def all_reduce_mean(values: dict[str, float], device: torch.device) -> dict[str, float]:
    """Mean of scalar values over the ranks (identity in a single process)."""
    if not is_distributed() or not values:
        return values
    keys = sorted(values)
    t = torch.tensor([float(values[k]) for k in keys], dtype=torch.float64, device=device)
    dist.all_reduce(t)
    t /= world_size()
    return dict(zip(keys, t.tolist()))


def all_gather_object(obj) -> list:
    """Every rank's ``obj`` (picklable), in rank order, on every rank (``[obj]`` in a single process).

    A collective: every rank must call it at the same point."""
    if not is_distributed():
        return [obj]
    out = [None] * world_size()
    dist.all_gather_object(out, obj)
    return out


def broadcast_buffers(model: torch.nn.Module) -> None:
    """Copy rank 0's buffers (BatchNorm running statistics) to every rank.

    DDP syncs buffers at the start of each forward, so after the last step they differ by one
    step's statistics; this makes every rank's model identical (before saving or evaluating)."""
    if is_distributed():
        for buffer in model.buffers():
            dist.broadcast(buffer.data, src=0)


def cleanup() -> None:
    if is_distributed():
        dist.destroy_process_group()
