"""Multi-process training: DistributedDataParallel only when launched by torchrun.

torchrun sets RANK and WORLD_SIZE; then the process group is gloo on CPU, nccl on GPU. A
plain `python -m` run never touches the process group (the reference implementation
initialises it unconditionally and crashes on one GPU).
"""
from __future__ import annotations

import os

import torch


def setup_distributed(device_pref: str = "auto") -> tuple[int, int, int, torch.device]:
    """(rank, world_size, local_rank, device). Initialises a process group only under torchrun."""
    use_cuda = torch.cuda.is_available() and device_pref != "cpu"
    if device_pref == "cuda" and not torch.cuda.is_available():
        raise ValueError("--device cuda but no CUDA device is visible; use --device cpu")
    distributed = int(os.environ.get("RANK", -1)) != -1 and int(os.environ.get("WORLD_SIZE", 1)) > 1
    if not distributed:
        return 0, 1, 0, torch.device("cuda" if use_cuda else "cpu")
    import torch.distributed as dist

    rank, world = int(os.environ["RANK"]), int(os.environ["WORLD_SIZE"])
    local_rank = int(os.environ.get("LOCAL_RANK", 0))
    if use_cuda:
        torch.cuda.set_device(local_rank)
        device = torch.device("cuda", local_rank)
    else:
        device = torch.device("cpu")
        # share the machine's cores instead of every process grabbing all of them
        torch.set_num_threads(max(1, (os.cpu_count() or 1) // int(os.environ.get("LOCAL_WORLD_SIZE", world))))
    dist.init_process_group(backend="nccl" if use_cuda else "gloo")
    return rank, world, local_rank, device


def is_distributed() -> bool:
    import torch.distributed as dist

    return dist.is_available() and dist.is_initialized()


def all_agree(ok: bool, world: int, device: torch.device) -> bool:
    """True when `ok` holds on every rank (a min over ranks; just `ok` without torchrun). Every rank
    calls it at the same point, so a start that fails on one rank (rank 0 alone claims the run
    folder) stops all of them instead of leaving the others waiting in DDP's first collective."""
    if world == 1 or not is_distributed():
        return ok
    import torch.distributed as dist

    flag = torch.tensor([int(ok)], device=device)
    dist.all_reduce(flag, op=dist.ReduceOp.MIN)
    return bool(flag.item())
