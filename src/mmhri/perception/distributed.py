"""Where training runs: one process, or one of several under `torchrun` (PyTorch DDP).

`torchrun --nproc-per-node N -m mmhri.cli train ...` starts N processes with RANK, WORLD_SIZE and
LOCAL_RANK set; each joins one process group (NCCL on GPUs, gloo on CPUs), takes the device of
its local rank, and trains on its share of every batch. Gradients are averaged across processes
by DDP, and the batch norms' statistics are taken over the whole batch (PyTorch's SyncBatchNorm
on GPUs; on the CPU, where it does not run, `GlobalBatchNorm2d`), so N processes take the steps
one process takes on the whole batch, up to losses that average over a subset of each share (the
action loss over its active frames) and the order of float sums.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import TypeVar

import torch
import torch.distributed as dist
import torch.distributed.nn.functional as dist_autograd
from torch import nn

from mmhri.errors import MmhriError

DEVICES = ("auto", "cpu", "cuda")
ModuleT = TypeVar("ModuleT", bound=nn.Module)


@dataclass(frozen=True)
class Placement:
    rank: int
    world_size: int
    local_rank: int
    device: torch.device
    owns_group: bool = False  # this process joined the group here (and leaves it when done)

    @property
    def is_main(self) -> bool:
        """The process that writes checkpoints and shows progress."""
        return self.rank == 0

    @property
    def distributed(self) -> bool:
        return self.world_size > 1

    @property
    def cuda(self) -> bool:
        return self.device.type == "cuda"

    def barrier(self) -> None:
        if self.distributed:
            dist.barrier()

    def share(self, n_items: int) -> slice:
        """This process's share of a batch of `n_items` (every process gets the same count)."""
        per = n_items // self.world_size
        return slice(self.rank * per, (self.rank + 1) * per)


def wants_cuda(device: str) -> bool:
    """Whether `device` (one of `DEVICES`) trains on CUDA: 'cuda', or 'auto' where CUDA is visible."""
    return device == "cuda" or (device == "auto" and torch.cuda.is_available())


def place(device: str = "auto") -> Placement:
    """Join the process group `torchrun` describes (if any) and choose this process's device:
    'auto' is CUDA (the local rank's GPU) when there is one, else the CPU."""
    if device not in DEVICES:
        raise MmhriError(f"device must be one of {', '.join(DEVICES)}, got {device!r}")
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank, local = int(os.environ.get("RANK", "0")), int(os.environ.get("LOCAL_RANK", "0"))
    use_cuda = wants_cuda(device)
    if use_cuda and not torch.cuda.is_available():
        raise MmhriError("--device cuda: no CUDA device is visible to PyTorch")
    dev = torch.device("cuda", local % torch.cuda.device_count()) if use_cuda else torch.device("cpu")
    if use_cuda:
        torch.cuda.set_device(dev)
    owns = world > 1 and not dist.is_initialized()
    if owns:
        dist.init_process_group("nccl" if use_cuda else "gloo")
    return Placement(rank, world, local, dev, owns)


def leave(placement: Placement) -> None:
    if placement.owns_group and dist.is_initialized():
        dist.destroy_process_group()


class GlobalBatchNorm2d(nn.BatchNorm2d):
    """BatchNorm2d whose training statistics are over the batches of all processes (gloo on the
    CPU): per-channel sums and sums of squares are all-reduced with autograd, so the gradients are
    those of one process on the whole batch. Same parameters and buffers as BatchNorm2d."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not (self.training and dist.is_initialized() and dist.get_world_size() > 1):
            return super().forward(x)
        c = x.shape[1]
        local = torch.cat([x.sum((0, 2, 3)), (x * x).sum((0, 2, 3)), x.new_tensor([x.numel() / c])])
        total = dist_autograd.all_reduce(local)
        n = total[-1]
        mean = total[:c] / n
        var = (total[c : 2 * c] / n - mean * mean).clamp(min=0)
        if self.track_running_stats and self.running_mean is not None and self.running_var is not None:
            with torch.no_grad():
                m = self.momentum if self.momentum is not None else 0.1
                self.running_mean.lerp_(mean.detach(), m)
                self.running_var.lerp_(var.detach() * n / (n - 1).clamp(min=1), m)
                if self.num_batches_tracked is not None:
                    self.num_batches_tracked.add_(1)
        y = (x - mean[None, :, None, None]) * torch.rsqrt(var + self.eps)[None, :, None, None]
        if self.affine:
            y = y * self.weight[None, :, None, None] + self.bias[None, :, None, None]
        return y


def synchronise_batch_norms(model: ModuleT, cuda: bool) -> ModuleT:
    """Batch norms with statistics over all processes' batches: PyTorch's SyncBatchNorm on CUDA,
    `GlobalBatchNorm2d` on the CPU (the same parameter and buffer tensors, shared, not copied)."""
    if cuda:
        nn.SyncBatchNorm.convert_sync_batchnorm(model)  # replaces the children in place
        return model
    for parent in list(model.modules()):
        for name, child in list(parent.named_children()):
            if type(child) is nn.BatchNorm2d:
                sync = GlobalBatchNorm2d(child.num_features, child.eps, child.momentum, child.affine)
                sync.weight, sync.bias = child.weight, child.bias
                sync.running_mean, sync.running_var = child.running_mean, child.running_var
                sync.num_batches_tracked = child.num_batches_tracked
                setattr(parent, name, sync)
    return model
