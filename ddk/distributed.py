"""PyTorch distributed data parallel for the training loop, nothing home-made.

Launched with `torchrun --nproc_per_node N ddk train ...` (or any launcher that
sets RANK / WORLD_SIZE / MASTER_ADDR / MASTER_PORT), training runs as one
process per rank: the model is wrapped in `DistributedDataParallel`, every rank
draws the same seeded full batch and trains on its own slice of it, and DDP
averages the gradients. A world of N ranks therefore takes exactly the steps a
single process takes on the full batch (up to float summation order), so
results do not depend on how many processes ran them. Rank 0 alone writes.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import torch
import torch.distributed as dist
from torch.nn.parallel import DistributedDataParallel


@dataclass(frozen=True)
class World:
    rank: int = 0
    size: int = 1

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    @property
    def active(self) -> bool:
        return self.size > 1

    def shard(self, batch_size: int) -> slice:
        """This rank's rows of a full batch of `batch_size` rows."""
        if batch_size % self.size:
            raise ValueError(f"batch_size {batch_size} is not divisible by the world size {self.size}")
        per = batch_size // self.size
        return slice(self.rank * per, (self.rank + 1) * per)

    def mean(self, value: float) -> float:
        """The mean of a scalar over ranks (the full batch's loss for the curve; same on every rank)."""
        if not self.active:
            return value
        on = "cuda" if dist.get_backend() == "nccl" else "cpu"
        t = torch.tensor([value], dtype=torch.float64, device=on)
        dist.all_reduce(t)
        return float(t) / self.size


def world_from_env(device: torch.device) -> World:
    """Join the process group that the launcher describes in the environment (a world of 1 otherwise)."""
    size = int(os.environ.get("WORLD_SIZE", "1"))
    if size <= 1:
        return World()
    if not dist.is_initialized():
        dist.init_process_group(backend="nccl" if device.type == "cuda" else "gloo")
    return World(rank=dist.get_rank(), size=dist.get_world_size())


def local_device(device: torch.device) -> torch.device:
    """On a multi-GPU node each rank takes the GPU of its LOCAL_RANK."""
    if device.type == "cuda" and "LOCAL_RANK" in os.environ:
        return torch.device("cuda", int(os.environ["LOCAL_RANK"]))
    return device


def wrap(module: torch.nn.Module, world: World, device: torch.device) -> torch.nn.Module:
    if not world.active:
        return module
    ids = [device.index] if device.type == "cuda" else None
    return DistributedDataParallel(module, device_ids=ids)


def leave(world: World) -> None:
    if world.active and dist.is_initialized():
        dist.destroy_process_group()
