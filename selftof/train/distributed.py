"""Scale-out through PyTorch's own engine: torchrun sets the environment, DDP does the rest."""

from __future__ import annotations

import os
from dataclasses import dataclass

import torch
from torch import nn

from selftof.models import MaskedBatchNorm2d

__all__ = [
    "DistInfo",
    "convert_sync_batchnorm",
    "init_distributed",
    "pick_device",
    "shutdown_distributed",
]


@dataclass(frozen=True)
class DistInfo:
    """Where this process stands in a (possibly single-process) run."""

    rank: int
    local_rank: int
    world_size: int
    device: torch.device

    @property
    def is_main(self) -> bool:
        """Return True on the process that writes checkpoints and logs."""
        return self.rank == 0

    @property
    def distributed(self) -> bool:
        """Return True when more than one process trains together."""
        return self.world_size > 1


def pick_device(requested: str | None, local_rank: int = 0) -> torch.device:
    """Return the device to train on: the requested one, else this rank's GPU, else the CPU."""
    if requested and requested != "auto":
        device = torch.device(requested)
        if device.type == "cuda" and device.index is None:
            device = torch.device("cuda", local_rank)
        return device
    if torch.cuda.is_available():
        return torch.device("cuda", local_rank)
    return torch.device("cpu")


def init_distributed(requested_device: str | None = None) -> DistInfo:
    """Join the process group torchrun describes in the environment, or run alone.

    Uses NCCL on GPUs and gloo on CPUs. Single-process runs need no environment at all.
    """
    world_size = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    local_rank = int(os.environ.get("LOCAL_RANK", "0"))
    device = pick_device(requested_device, local_rank)
    if world_size > 1 and not torch.distributed.is_initialized():
        backend = "nccl" if device.type == "cuda" else "gloo"
        if device.type == "cuda":
            torch.cuda.set_device(device)
        torch.distributed.init_process_group(backend=backend)
    return DistInfo(rank=rank, local_rank=local_rank, world_size=world_size, device=device)


def shutdown_distributed() -> None:
    """Leave the process group if this process joined one."""
    if torch.distributed.is_available() and torch.distributed.is_initialized():
        torch.distributed.destroy_process_group()


def convert_sync_batchnorm(module: nn.Module) -> nn.Module:
    """Turn plain BatchNorm2d into SyncBatchNorm; leave the ToF encoder's masked BatchNorm alone
    (its statistics must come from valid zones only, which SyncBatchNorm does not know)."""
    for name, child in module.named_children():
        if isinstance(child, MaskedBatchNorm2d):
            continue
        if type(child) is nn.BatchNorm2d:
            sync = nn.SyncBatchNorm(
                child.num_features,
                child.eps,
                child.momentum,
                child.affine,
                child.track_running_stats,
            )
            if child.affine:
                with torch.no_grad():
                    sync.weight.copy_(child.weight)
                    sync.bias.copy_(child.bias)
            if child.track_running_stats:
                assert child.running_mean is not None and child.running_var is not None
                sync.running_mean = child.running_mean
                sync.running_var = child.running_var
                sync.num_batches_tracked = child.num_batches_tracked
            setattr(module, name, sync)
        else:
            convert_sync_batchnorm(child)
    return module
