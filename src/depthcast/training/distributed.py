"""Process-group set-up for ``torchrun``, rank helpers, device choice and reductions.

The same entry point runs as one plain process (no process group at all) or under ``torchrun``
with any number of processes on one or several machines: ``torchrun`` exports ``RANK``,
``WORLD_SIZE``, ``LOCAL_RANK`` and the rendezvous address, and :func:`setup` reads them.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any

import torch
import torch.distributed as dist

from depthcast.config import ConfigError


@dataclass(frozen=True)
class DistInfo:
    """Where this process sits in the job. ``owns_group``: :func:`setup` created the group."""

    rank: int = 0
    local_rank: int = 0
    world_size: int = 1
    device: torch.device = torch.device("cpu")
    owns_group: bool = False

    @property
    def is_main(self) -> bool:
        # Only rank 0 writes files, so that N processes never race on one path.
        return self.rank == 0

    @property
    def distributed(self) -> bool:
        return _initialized()


def launched_by_torchrun() -> bool:
    return "RANK" in os.environ and "WORLD_SIZE" in os.environ


def choose_device(preference: str, local_rank: int = 0) -> torch.device:
    """``'auto'`` → this process's GPU if there is one, else CPU; ``'cuda'`` without a GPU is an error."""
    if preference not in ("auto", "cpu", "cuda"):
        raise ConfigError(f"device: must be 'auto', 'cpu' or 'cuda', got {preference!r}")
    if preference == "cpu" or (preference == "auto" and not torch.cuda.is_available()):
        return torch.device("cpu")
    if not torch.cuda.is_available():
        raise ConfigError("device: 'cuda' requested but no CUDA device is available")
    return torch.device("cuda", local_rank % torch.cuda.device_count())


def setup(device: str = "auto") -> DistInfo:
    """Join the ``torchrun`` process group (gloo on CPU, nccl on GPU), or describe a lone process.

    An already initialised group (created by the caller) is reused and left for the caller to close.
    """
    if not launched_by_torchrun():
        return DistInfo(device=choose_device(device))
    rank = int(os.environ["RANK"])
    world_size = int(os.environ["WORLD_SIZE"])
    local_rank = int(os.environ.get("LOCAL_RANK", "0"))
    dev = choose_device(device, local_rank)
    owns = False
    if not dist.is_initialized():
        if dev.type == "cuda":
            torch.cuda.set_device(dev)  # before nccl init, so each process talks through its own GPU
        dist.init_process_group(backend="nccl" if dev.type == "cuda" else "gloo")
        owns = True
    return DistInfo(rank=rank, local_rank=local_rank, world_size=world_size, device=dev, owns_group=owns)


def teardown(info: DistInfo) -> None:
    if info.owns_group and dist.is_initialized():
        dist.destroy_process_group()


def local_batch_size(global_batch: int, world_size: int) -> int:
    """Per-process share of the global batch; the global batch is the hyper-parameter that matters."""
    if global_batch % world_size:
        raise ConfigError(
            f"batch_size: global batch {global_batch} is not divisible by the {world_size} "
            f"training processes; choose a multiple of {world_size}"
        )
    return global_batch // world_size


def _initialized() -> bool:
    return dist.is_available() and dist.is_initialized()


def barrier() -> None:
    if _initialized():
        dist.barrier()


def all_reduce_mean(t: torch.Tensor) -> torch.Tensor:
    """Mean over processes (a copy); a NaN on any rank makes the result NaN on every rank."""
    t = t.detach().clone()
    if _initialized():
        dist.all_reduce(t, op=dist.ReduceOp.SUM)
        t /= dist.get_world_size()
    return t


def all_gather_object(obj: Any) -> list[Any]:
    """Every rank's ``obj`` (pickled over the process group: trusted, in-job traffic only)."""
    if not _initialized():
        return [obj]
    out: list[Any] = [None] * dist.get_world_size()
    dist.all_gather_object(out, obj)
    return out


def broadcast_object(obj: Any, src: int = 0) -> Any:
    """Rank ``src``'s ``obj`` on every rank (so only rank 0 needs to see the run directory)."""
    if not _initialized():
        return obj
    box = [obj]
    dist.broadcast_object_list(box, src=src)
    return box[0]
