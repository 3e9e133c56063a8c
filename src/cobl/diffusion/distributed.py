"""Multi-process training under ``torchrun``: the process group and the few collectives the
trainer (:mod:`cobl.diffusion.train`) needs.

``torchrun`` starts one process per device and sets ``RANK``, ``WORLD_SIZE``, ``LOCAL_RANK``,
``LOCAL_WORLD_SIZE``, ``MASTER_ADDR`` and ``MASTER_PORT``. With ``WORLD_SIZE > 1``,
:func:`session` joins the process group (NCCL when training on CUDA, each process on
``cuda:LOCAL_RANK``; gloo on the CPU) and the trainer wraps its network in
:class:`~torch.nn.parallel.DistributedDataParallel`. Without those variables (a plain
``cobl train``) :func:`session` yields a single-process :class:`Distributed` whose collectives
are plain calls, so one process runs exactly as it did before distributed training existed.

How N processes equal one: every process draws the whole global batch's randomness (window
indices, rotations, diffusion steps, noise) from the same seeded generator and keeps its slice
:meth:`Distributed.part` of it; DDP averages the gradients of the N equal slices, which is the
gradient of the global batch. Rank 0 alone validates, writes checkpoints and shows progress; the
others wait for it (:meth:`Distributed.on_main` is also the barrier), and an error on rank 0
(a refused ``--out``, a failed save) is raised on every rank instead of leaving them waiting.
"""

from __future__ import annotations

import contextlib
import os
import pickle
from dataclasses import dataclass, field
from typing import Any, Callable, Iterator, TypeVar

import torch
import torch.distributed as dist

from cobl.errors import ConfigError

T = TypeVar("T")
ENV = ("RANK", "WORLD_SIZE", "LOCAL_RANK", "LOCAL_WORLD_SIZE")


@dataclass(frozen=True)
class Distributed:
    """This process's place in a training job (one process: rank 0 of 1)."""

    rank: int = 0
    world_size: int = 1
    local_rank: int = 0  # rank among the processes on this machine
    local_world_size: int = 1  # processes on this machine
    device: torch.device = field(default_factory=lambda: torch.device("cpu"))

    @property
    def enabled(self) -> bool:
        return self.world_size > 1

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    def part(self, n: int) -> slice:
        """This rank's slice of a global batch of ``n`` (``n`` divides by the world size)."""
        if n % self.world_size:
            raise ConfigError(f"train.batch_size: must be divisible by the {self.world_size} training processes, got {n}")
        size = n // self.world_size
        return slice(self.rank * size, (self.rank + 1) * size)

    def threads(self, per_machine: int) -> int:
        """Torch CPU threads for this process when the machine has ``per_machine`` in all
        (0: torch's default, which torchrun sets to 1 per process)."""
        return max(1, per_machine // self.local_world_size) if per_machine else 0

    def wrap(self, model: torch.nn.Module) -> torch.nn.Module:
        """``model`` in DistributedDataParallel when there are several processes, else itself."""
        if not self.enabled:
            return model
        ids = [self.device.index] if self.device.type == "cuda" else None
        return torch.nn.parallel.DistributedDataParallel(model, device_ids=ids)

    # ------------------------------------------------------------ collectives
    def _object_device(self) -> torch.device | None:
        return self.device if self.device.type == "cuda" else None

    def broadcast(self, value: T) -> T:
        """Rank 0's ``value`` on every rank."""
        if not self.enabled:
            return value
        box = [value]
        dist.broadcast_object_list(box, src=0, device=self._object_device())
        return box[0]

    def mean(self, values: dict[str, float]) -> dict[str, float]:
        """The mean over ranks of each value (every rank passes the same keys)."""
        if not self.enabled:
            return values
        keys = sorted(values)
        tensor = torch.tensor([values[k] for k in keys], dtype=torch.float64, device=self.device)
        dist.all_reduce(tensor)
        return {k: float(v) / self.world_size for k, v in zip(keys, tensor.tolist())}

    def on_main(self, fn: Callable[[], T]) -> T:
        """``fn()`` run on rank 0, its result broadcast to every rank; the others wait (a
        barrier). An exception on rank 0 is raised on every rank."""
        if not self.enabled:
            return fn()
        result, error = None, None
        if self.is_main:
            try:
                result = fn()
            except Exception as caught:  # noqa: BLE001 - re-raised on every rank below
                error = caught
        result, shared = self.broadcast((result, _portable(error)))
        if error is not None:
            raise error
        if shared is not None:
            raise shared
        return result

    def on_all(self, fn: Callable[[], T]) -> T:
        """``fn()`` on every rank; if it fails on any, every rank raises (its own error, else the
        lowest failing rank's) instead of waiting for the failed one."""
        if not self.enabled:
            return fn()
        result, error = None, None
        try:
            result = fn()
        except Exception as caught:  # noqa: BLE001 - re-raised on every rank below
            error = caught
        errors: list[Any] = [None] * self.world_size
        dist.all_gather_object(errors, _portable(error))
        if error is not None:
            raise error
        first = next((e for e in errors if e is not None), None)
        if first is not None:
            raise first
        return result


def _portable(error: Exception | None) -> Exception | None:
    """``error`` if it survives pickling (cobl's errors do), else a RuntimeError with its text."""
    if error is None:
        return None
    try:
        pickle.loads(pickle.dumps(error))
        return error
    except Exception:  # noqa: BLE001 - any pickling failure
        return RuntimeError(f"{type(error).__name__} on rank 0: {error}")


def _env_int(name: str, default: int) -> int:
    value = os.environ.get(name)
    if value is None:
        return default
    try:
        return int(value)
    except ValueError:
        raise ConfigError(f"environment variable {name}={value!r}: expected an integer (set by torchrun)") from None


def world_from_env() -> tuple[int, int, int, int]:
    """``(rank, world_size, local_rank, local_world_size)`` from torchrun's variables."""
    world = _env_int("WORLD_SIZE", 1)
    rank = _env_int("RANK", 0)
    local_rank = _env_int("LOCAL_RANK", rank)
    local_world = _env_int("LOCAL_WORLD_SIZE", world)
    if world < 1 or not 0 <= rank < world or not 0 <= local_rank < local_world:
        raise ConfigError(f"inconsistent torchrun environment: RANK={rank}, WORLD_SIZE={world}, "
                          f"LOCAL_RANK={local_rank}, LOCAL_WORLD_SIZE={local_world}")
    return rank, world, local_rank, local_world


def is_main_process() -> bool:
    """Whether this process is rank 0 (or not started by torchrun): the one that prints."""
    return _env_int("RANK", 0) == 0


@contextlib.contextmanager
def session(device: torch.device) -> Iterator[Distributed]:
    """This process's :class:`Distributed` for training on ``device``.

    With ``WORLD_SIZE > 1`` it joins the process group (unless the caller already did; then that
    group is used and left open), NCCL for CUDA (``cuda`` without an index becomes
    ``cuda:LOCAL_RANK``) or gloo for the CPU, and leaves it again on exit.
    """
    rank, world, local_rank, local_world = world_from_env()
    if world == 1:
        yield Distributed(device=device)
        return
    if device.type == "cuda" and device.index is None:
        device = torch.device("cuda", local_rank)
    owns = not dist.is_initialized()
    if owns:
        dist.init_process_group("nccl" if device.type == "cuda" else "gloo", rank=rank, world_size=world)
    elif (dist.get_rank(), dist.get_world_size()) != (rank, world):
        raise ConfigError(f"the open process group is rank {dist.get_rank()} of {dist.get_world_size()}, "
                          f"but the environment says {rank} of {world}")
    previous = torch.cuda.current_device() if device.type == "cuda" else None
    try:
        if device.type == "cuda":
            torch.cuda.set_device(device)  # the device NCCL's object collectives use
        yield Distributed(rank, world, local_rank, local_world, device)
    finally:
        if previous is not None:
            torch.cuda.set_device(previous)
        if owns:
            dist.destroy_process_group()
