"""Where this process runs: its rank in a ``torchrun`` job (:class:`DistInfo`,
:func:`dist_info`, :func:`init_distributed`: gloo on CPU, nccl on CUDA) and its device
(:func:`resolve_device`). Used by training, evaluation and provenance."""
from __future__ import annotations

from dataclasses import dataclass
import os

import torch
import torch.distributed as dist


@dataclass
class DistInfo:
    """This process's place in a (possibly single-process) run."""

    rank: int = 0
    world: int = 1
    local_rank: int = 0

    @property
    def enabled(self) -> bool:
        return self.world > 1

    @property
    def main(self) -> bool:
        return self.rank == 0


def dist_info() -> DistInfo:
    """Read torchrun's environment (``RANK``, ``WORLD_SIZE``, ``LOCAL_RANK``)."""
    if dist.is_available() and dist.is_initialized():
        return DistInfo(dist.get_rank(), dist.get_world_size(),
                        int(os.environ.get('LOCAL_RANK', dist.get_rank())))
    return DistInfo(int(os.environ.get('RANK', 0)), int(os.environ.get('WORLD_SIZE', 1)),
                    int(os.environ.get('LOCAL_RANK', 0)))


def init_distributed(device: str) -> DistInfo:
    """Join the torchrun process group (gloo on CPU, nccl on CUDA) if there is one."""
    info = dist_info()
    if info.world > 1 and not dist.is_initialized():
        backend = 'nccl' if str(device).startswith('cuda') else 'gloo'
        dist.init_process_group(backend=backend)
        info = dist_info()
    return info


def resolve_device(device: str | None, info: DistInfo | None = None) -> torch.device:
    """``'auto'``/``None``: CUDA when available (one GPU per local rank), else CPU."""
    info = info or dist_info()
    if device in (None, 'auto'):
        device = 'cuda' if torch.cuda.is_available() else 'cpu'
    if device == 'cuda' and info.enabled:
        device = f'cuda:{info.local_rank % max(1, torch.cuda.device_count())}'
    dev = torch.device(device)
    if dev.type == 'cuda':
        if not torch.cuda.is_available():
            raise ValueError('--device cuda requested but no CUDA device is available')
        torch.cuda.set_device(dev)
    return dev
