"""The processes of a training run under ``torchrun`` (DDP): which one this is, and rank 0's values for all.

A single-process run never touches :mod:`torch.distributed`; these helpers let the loop be written once
for both.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import torch

__all__ = ["DistInfo", "broadcast", "init_dist"]


@dataclass
class DistInfo:
    """This process's rank and the number of processes (1 without ``torchrun``); rank 0 is the main one."""

    rank: int = 0
    world: int = 1

    @property
    def main(self) -> bool:
        return self.rank == 0


def init_dist(device: torch.device) -> DistInfo:
    """Join the process group when ``WORLD_SIZE`` > 1 (NCCL on CUDA, else Gloo): this process's place."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return DistInfo()
    import torch.distributed as dist

    if not dist.is_initialized():
        dist.init_process_group("nccl" if device.type == "cuda" else "gloo")
    return DistInfo(dist.get_rank(), dist.get_world_size())


def broadcast(values: list[float], dist: DistInfo) -> list[float]:
    """Rank 0's values on every process."""
    if dist.world <= 1:
        return values
    import torch.distributed as tdist

    t = torch.tensor(values, dtype=torch.float64)
    tdist.broadcast(t, src=0)
    return [float(v) for v in t.tolist()]
