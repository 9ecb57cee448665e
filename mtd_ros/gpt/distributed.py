"""``train-gpt`` under ``torchrun``: one process per rank, gloo on CPU, NCCL on CUDA.

    torchrun --nproc-per-node 2 -m mtd_ros.cli train-gpt --data DIR -o OUT
    torchrun --nnodes 2 --node-rank I --master-addr IP --master-port 29500 -m mtd_ros.cli train-gpt ...

Each step every rank draws the same global batch of windows (one sampling stream,
seeded as a single process's) and trains on its own slice of it: rank ``r`` of ``W``
takes windows ``r::W``. The ranks' losses are weighted by their share of the batch's
labelled steps, so the all-reduced gradient, and the all-reduced loss that is
logged, are the single process's at the same global batch (up to the order of
floating-point sums). Rank 0 alone logs, evaluates and writes checkpoints; on
``--resume`` it reads ``OUT/last/`` and hands the state to the others, so the other
hosts need no copy of OUT.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any

import torch


@dataclass(frozen=True)
class Ranks:
    rank: int = 0
    world: int = 1
    local_rank: int = 0
    local_world: int = 1

    @property
    def main(self) -> bool:
        return self.rank == 0

    @property
    def distributed(self) -> bool:
        return self.world > 1


def from_environment() -> Ranks:
    """The ranks torchrun describes in the environment (one process without it)."""
    env = os.environ
    world = int(env.get("WORLD_SIZE", "1"))
    return Ranks(int(env.get("RANK", "0")), world, int(env.get("LOCAL_RANK", "0")),
                 int(env.get("LOCAL_WORLD_SIZE", str(world))))


def start(device: str) -> tuple[Ranks, str]:
    """Join the process group (under torchrun) and give this rank its device."""
    ranks = from_environment()
    if not ranks.distributed:
        return ranks, device
    import torch.distributed as dist

    cuda = device.startswith("cuda")
    if cuda:
        device = f"cuda:{ranks.local_rank}"
        torch.cuda.set_device(device)
    if not dist.is_initialized():
        dist.init_process_group("nccl" if cuda else "gloo")
    return ranks, device


def stop(ranks: Ranks) -> None:
    if ranks.distributed:
        import torch.distributed as dist

        if dist.is_initialized():
            dist.destroy_process_group()


def default_threads(ranks: Ranks) -> int:
    """Torch threads when ``--threads 0``: ``OMP_NUM_THREADS`` if set, else this host's cores per local rank."""
    if os.environ.get("OMP_NUM_THREADS", "").isdigit() and int(os.environ["OMP_NUM_THREADS"]) > 0:
        return int(os.environ["OMP_NUM_THREADS"])
    return max(1, (os.cpu_count() or 1) // ranks.local_world)


def share(batch: dict[str, Any], ranks: Ranks) -> dict[str, Any]:
    """This rank's slice of the global batch (windows ``rank::world``)."""
    if not ranks.distributed:
        return batch
    return {k: v[ranks.rank::ranks.world] for k, v in batch.items()}


def all_sum(values: list[float], ranks: Ranks) -> list[float]:
    """``values`` summed over the ranks."""
    if not ranks.distributed:
        return values
    import torch.distributed as dist

    t = torch.tensor(values, dtype=torch.float64)
    dist.all_reduce(t)
    return t.tolist()


def from_main(value: Any, ranks: Ranks) -> Any:
    """Rank 0's ``value`` on every rank (a picklable object)."""
    if not ranks.distributed:
        return value
    import torch.distributed as dist

    box = [value if ranks.main else None]
    dist.broadcast_object_list(box, src=0)
    return box[0]
