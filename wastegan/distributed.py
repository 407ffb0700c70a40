"""Data-parallel training over several processes with ``torch.distributed`` (launched by ``torchrun``).

    ctx = init_from_env(device)   # reads RANK / WORLD_SIZE / LOCAL_RANK; single process when absent
    ...                            # training code asks ctx.is_main, ctx.average_gradients(...), ...
    ctx.close()

One process per device: nccl between GPUs, gloo between CPU processes (what the tests use). Without
``WORLD_SIZE`` > 1 every helper is a no-op, so single-process runs execute exactly the code they ran
before. Only rank 0 writes files (``is_main``); per-rank states that a checkpoint needs are collected
with ``gather``.

1 node x N GPUs:

    torchrun --standalone --nproc_per_node N -m wastegan_cli gan train --device cuda ...
    torchrun --standalone --nproc_per_node N -m wastegan_cli seg train --device cuda ...
"""

from __future__ import annotations

import dataclasses
import datetime
import os
from typing import Any

import numpy as np
import torch


def _env_int(name: str, default: int) -> int:
    value = os.environ.get(name)
    if value in (None, ""):
        return default
    try:
        return int(value)
    except ValueError:
        raise ValueError(f"environment variable {name}={value!r} is not an integer") from None


def rank_seed(seed: int, rank: int) -> int:
    """A seed for rank ``rank``'s own random stream of run ``seed`` (unrelated to the shared one)."""
    words = np.random.SeedSequence([int(seed), int(rank), 0x5EED]).generate_state(2, dtype=np.uint32)
    return int((int(words[0]) << 32 | int(words[1])) & 0x7FFF_FFFF_FFFF_FFFF)


def to_cpu(obj: Any) -> Any:
    """``obj`` with every tensor moved to the CPU (before pickling it to another rank)."""
    if isinstance(obj, torch.Tensor):
        return obj.detach().cpu()
    if isinstance(obj, dict):
        return {k: to_cpu(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return type(obj)(to_cpu(v) for v in obj)
    return obj


@dataclasses.dataclass
class DistContext:
    """Rank and world size of this process (rank 0 of 1 when not distributed)."""

    rank: int = 0
    world_size: int = 1
    local_rank: int = 0
    backend: str | None = None
    owns_group: bool = False  # this context initialised the process group (and destroys it in close)

    @property
    def enabled(self) -> bool:
        return self.world_size > 1

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    def describe(self) -> dict[str, Any]:
        return {"world_size": self.world_size, "backend": self.backend}

    # --- collectives (no-ops in a single process) ---------------------------------------------------

    def barrier(self) -> None:
        if self.enabled:
            torch.distributed.barrier()

    def broadcast_module(self, module: torch.nn.Module) -> None:
        """Make every rank's parameters and buffers rank 0's."""
        if not self.enabled:
            return
        with torch.no_grad():
            for t in list(module.parameters()) + list(module.buffers()):
                torch.distributed.broadcast(t.data, 0)

    def average_gradients(self, *modules: torch.nn.Module) -> None:
        """All-reduce the gradients of ``modules`` to their mean over the ranks (one flat buffer).

        Every rank runs the same graph, so the same parameters have gradients on every rank."""
        if not self.enabled:
            return
        grads = [p.grad for m in modules for p in m.parameters() if p.grad is not None]
        if not grads:
            return
        flat = torch.cat([g.reshape(-1) for g in grads])
        torch.distributed.all_reduce(flat)
        flat /= self.world_size
        offset = 0
        for g in grads:
            n = g.numel()
            g.copy_(flat[offset:offset + n].view_as(g))
            offset += n

    def mean_floats(self, values: dict[str, float], device: torch.device | str = "cpu") -> dict[str, float]:
        """The mean of each value over the ranks (the same keys on every rank); ``device`` is where the
        collective runs (the training device: nccl reduces CUDA tensors only)."""
        if not self.enabled or not values:
            return values
        keys = list(values)  # the same order on every rank: the same code built the dict
        t = torch.tensor([float(values[k]) for k in keys], dtype=torch.float64, device=device)
        torch.distributed.all_reduce(t)
        t /= self.world_size
        return dict(zip(keys, t.cpu().tolist()))

    def gather(self, obj: Any) -> list[Any]:
        """Every rank's ``obj`` (tensors moved to the CPU), in rank order, on every rank."""
        if not self.enabled:
            return [obj]
        out: list[Any] = [None] * self.world_size
        torch.distributed.all_gather_object(out, to_cpu(obj))
        return out

    def close(self) -> None:
        if self.owns_group and torch.distributed.is_initialized():
            torch.distributed.destroy_process_group()
            self.owns_group = False


SINGLE = DistContext()


def current() -> DistContext:
    """The context of an already initialised default process group, else a single process."""
    if torch.distributed.is_available() and torch.distributed.is_initialized():
        return DistContext(torch.distributed.get_rank(), torch.distributed.get_world_size(),
                           _env_int("LOCAL_RANK", 0), torch.distributed.get_backend())
    return DistContext()


def init_from_env(device: torch.device, timeout_s: float = 1800.0) -> DistContext:
    """Join the process group torchrun describes (RANK, WORLD_SIZE, LOCAL_RANK, MASTER_ADDR/PORT):
    nccl on CUDA, gloo on the CPU. Without WORLD_SIZE > 1 it is a single process (nothing initialised)."""
    world = _env_int("WORLD_SIZE", 1)
    if world <= 1:
        return DistContext()
    if torch.distributed.is_initialized():
        return current()
    rank, local = _env_int("RANK", 0), _env_int("LOCAL_RANK", 0)
    backend = "nccl" if device.type == "cuda" else "gloo"
    if device.type == "cuda":
        torch.cuda.set_device(device)
    kwargs: dict[str, Any] = {"backend": backend, "timeout": datetime.timedelta(seconds=timeout_s)}
    if device.type == "cuda":
        kwargs["device_id"] = device
    torch.distributed.init_process_group(**kwargs)
    return DistContext(rank, world, local, backend, owns_group=True)


class ShardedBatchSampler(torch.utils.data.Sampler[list[int]]):
    """Batches of a global sampler of ``global_batch`` indices, of which this rank takes every
    ``world_size``-th from position ``rank`` (the same global order on every rank)."""

    def __init__(self, sampler, global_batch: int, drop_last: bool, rank: int, world_size: int):
        self.sampler, self.global_batch, self.drop_last = sampler, global_batch, drop_last
        self.rank, self.world_size = rank, world_size
        self._batches = torch.utils.data.BatchSampler(sampler, global_batch, drop_last)

    def __iter__(self):
        for batch in self._batches:
            yield batch[self.rank::self.world_size]

    def __len__(self) -> int:
        return len(self._batches)
