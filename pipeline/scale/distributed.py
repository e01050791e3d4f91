"""Data-parallel training under torchrun: the process group, the batch split, the relaunch.

Every rank draws the same global batch from the same (seed, step) RNG and takes its own slice of
it; DistributedDataParallel averages the gradients, so a step equals the one-process step on the
whole batch up to the order of floating-point sums (and dropout, whose masks fall on other
samples). Rank 0 alone writes checkpoints, logs and metrics. On GPUs the group is NCCL with one
device per rank; on CPUs it is gloo.
Shape legend: B global batch, b = B / world per rank.
"""

from __future__ import annotations

import os
import subprocess
import sys
from dataclasses import dataclass
from typing import Any

import torch
import torch.distributed as tdist

from pipeline.errors import BackendError, InputError
from pipeline.scale import LAUNCHERS

__all__ = ["LAUNCHERS", "Dist", "init_from_env", "relaunch", "shard", "under_torchrun"]


@dataclass(frozen=True)
class Dist:
    """This process's place in the group (rank 0 of 1 outside torchrun)."""

    rank: int = 0
    world: int = 1
    device: str = "cpu"

    @property
    def main(self) -> bool:
        """Whether this rank writes outputs."""
        return self.rank == 0

    @property
    def active(self) -> bool:
        """Whether there is more than one rank."""
        return self.world > 1

    def barrier(self) -> None:
        """Wait for every rank (a no-op alone)."""
        if self.active:
            tdist.barrier()

    def mean_logs(self, logs: dict[str, float]) -> dict[str, float]:
        """Every float of `logs` averaged over ranks (itself alone)."""
        if not self.active:
            return logs
        keys = list(logs)  # every rank logs the same keys in the same order
        values = torch.tensor([float(logs[k]) for k in keys], dtype=torch.float64)
        values = values.to(self.device)
        tdist.all_reduce(values)
        return {k: float(v) / self.world for k, v in zip(keys, values.tolist(), strict=True)}

    def mean(self, value: torch.Tensor) -> torch.Tensor:
        """The mean of a scalar over ranks (itself alone)."""
        if not self.active:
            return value
        total = value.detach().clone()
        tdist.all_reduce(total)
        return total / self.world


def under_torchrun() -> bool:
    """Whether torchrun started this process."""
    return "LOCAL_RANK" in os.environ and "WORLD_SIZE" in os.environ


def init_from_env() -> Dist:
    """Join the process group torchrun describes in the environment; `Dist()` outside it."""
    if not under_torchrun():
        return Dist()
    world, rank = int(os.environ["WORLD_SIZE"]), int(os.environ["RANK"])
    local = int(os.environ["LOCAL_RANK"])
    if world == 1:
        return Dist()
    if torch.cuda.is_available():
        torch.cuda.set_device(local)
        backend, device = "nccl", f"cuda:{local}"
    else:
        backend, device = "gloo", "cpu"
    if not tdist.is_initialized():
        tdist.init_process_group(backend)
    return Dist(rank, world, device)


def shard(batch: dict[str, Any], dist: Dist) -> dict[str, Any]:
    """This rank's contiguous slice of every (B, ...) tensor of `batch`, moved to its device."""
    if not dist.active:
        return batch
    out = {}
    for key, value in batch.items():
        if isinstance(value, torch.Tensor):
            per = len(value) // dist.world
            value = value[dist.rank * per : (dist.rank + 1) * per].to(dist.device)
        out[key] = value
    return out


def shard_rows(batch: torch.Tensor, dist: Dist) -> torch.Tensor:
    """This rank's contiguous slice of a (B, ...) tensor, on its device."""
    if not dist.active:
        return batch
    per = len(batch) // dist.world
    return batch[dist.rank * per : (dist.rank + 1) * per].to(dist.device)


def check_world(nproc: int, batch_size: int) -> None:
    """nproc within this machine's devices (GPUs, else cores) and dividing the batch."""
    devices = torch.cuda.device_count() or os.cpu_count() or 1
    unit = "GPUs" if torch.cuda.device_count() else "CPU cores"
    if nproc < 1 or nproc > devices:
        raise InputError(f"nproc must be in 1..{devices} (this machine's {unit}), got {nproc}")
    if batch_size % nproc:
        raise InputError(f"batch_size {batch_size} must be divisible by nproc {nproc}, so that "
                         "every rank takes the same share of each batch")  # fmt: skip


def relaunch(nproc: int, argv: list[str]) -> int:
    """Run this command again under `torchrun --standalone --nproc-per-node nproc`; its exit code.

    `argv` is the command after the interpreter (script or `-m module` and its arguments)."""
    command = [sys.executable, "-m", "torch.distributed.run", "--standalone",
               f"--nproc-per-node={nproc}", *argv]  # fmt: skip
    try:
        return subprocess.run(command, check=False).returncode
    except OSError as error:
        raise BackendError(f"could not start torchrun: {error}") from None


def ddp(model: torch.nn.Module, dist: Dist, find_unused: bool = False) -> torch.nn.Module:
    """`model` on this rank's device, wrapped in DistributedDataParallel when there are ranks
    (`find_unused`: for models some of whose parameters a phase leaves out of the loss)."""
    if not dist.active:
        return model
    model.to(dist.device)
    ids = [torch.device(dist.device).index] if dist.device.startswith("cuda") else None
    return torch.nn.parallel.DistributedDataParallel(
        model, device_ids=ids, find_unused_parameters=find_unused
    )


class LossOf(torch.nn.Module):
    """`model.loss(batch)` as a forward pass, so DistributedDataParallel can wrap it."""

    def __init__(self, model: torch.nn.Module) -> None:
        super().__init__()
        self.model = model

    def forward(self, batch: torch.Tensor) -> Any:
        return self.model.loss(batch)
