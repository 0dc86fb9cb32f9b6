"""Data-parallel training across torchrun processes: the process group, gradient averaging, the
per-rank RNG states a checkpoint holds. Single-process runs go through the same calls (world 1)."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Any

import torch
import torch.distributed as dist


@dataclass(frozen=True)
class Dist:
    """This process's place in the job."""

    rank: int = 0
    world: int = 1
    device: torch.device = field(default_factory=lambda: torch.device("cpu"))

    @property
    def main(self) -> bool:
        """Rank 0 writes the run directory."""
        return self.rank == 0


def setup_distributed(device: str) -> Dist:
    """Join the torchrun process group when WORLD_SIZE > 1 (nccl on CUDA, gloo on CPU)."""
    use_cuda = device == "cuda" or (device == "auto" and torch.cuda.is_available())
    if device == "cuda" and not torch.cuda.is_available():
        raise ValueError("--device cuda requested but CUDA is not available")
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    local = int(os.environ.get("LOCAL_RANK", "0"))
    dev = torch.device(f"cuda:{local}" if use_cuda else "cpu")
    if use_cuda:
        torch.cuda.set_device(dev)
    if world > 1 and not dist.is_initialized():
        dist.init_process_group("nccl" if use_cuda else "gloo")
    return Dist(rank, world, dev)


def teardown_distributed(d: Dist, finished: bool) -> None:
    """Leave the process group before the interpreter exits.

    Gloo's worker threads outliving Python's finalisation abort the process (SIGABRT after a run that
    succeeded); a finished run first waits for every rank so none tears gloo down under another.
    """
    if d.world > 1 and dist.is_initialized():
        if finished:
            dist.barrier()
        dist.destroy_process_group()


def allreduce_gradients(params: list[torch.nn.Parameter], world: int) -> None:
    """Average gradients over ranks in one flat buffer.

    Used instead of the DDP wrapper because the MAT step runs several backward passes per forward,
    which DDP's reducer does not support; the result is the same data-parallel average.
    """
    if world == 1:
        return
    grads = [p.grad for p in params if p.grad is not None]
    flat = torch.cat([g.reshape(-1) for g in grads])
    dist.all_reduce(flat)
    flat /= world
    offset = 0
    for g in grads:
        g.copy_(flat[offset: offset + g.numel()].view_as(g))
        offset += g.numel()


def broadcast_parameters(model: torch.nn.Module, world: int) -> None:
    """Rank 0's initial weights everywhere (they are seeded alike; this makes it certain)."""
    if world > 1:
        for t in list(model.parameters()) + list(model.buffers()):
            dist.broadcast(t.data, 0)


def mean_over_ranks(values: dict[str, float], d: Dist) -> dict[str, float]:
    """Average logged scalars over ranks."""
    if d.world == 1:
        return values
    t = torch.tensor(list(values.values()), dtype=torch.float64, device=d.device)
    dist.all_reduce(t)
    return dict(zip(values, (t / d.world).tolist()))


def rng_state(d: Dist) -> list[torch.Tensor]:
    """Every rank's torch RNG state (CPU, and CUDA where used), gathered on all ranks."""
    mine = torch.get_rng_state()
    if d.device.type == "cuda":
        mine = torch.cat([mine, torch.cuda.get_rng_state(d.device)])
    if d.world == 1:
        return [mine]
    gathered: list[Any] = [None] * d.world
    dist.all_gather_object(gathered, mine)
    return gathered


def set_rng_state(states: list[torch.Tensor], d: Dist) -> None:
    """Restore this rank's RNG state from a checkpoint."""
    state = states[d.rank]
    cpu_len = torch.get_rng_state().numel()
    torch.set_rng_state(state[:cpu_len])
    if d.device.type == "cuda" and state.numel() > cpu_len:
        torch.cuda.set_rng_state(state[cpu_len:], d.device)
