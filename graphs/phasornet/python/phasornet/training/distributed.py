"""phasor-train under torchrun (DistributedDataParallel), with steps equal to one process's on
the same global batch, up to float rounding:

- every rank draws the whole global batch with the same random streams and trains on its own
  slice, so the data, the augmentation and every RNG state are the same on all ranks (any rank's
  checkpoint is the run's);
- the outputs are gathered across ranks, with gradients (torch.distributed.nn.functional.all_gather),
  and every rank computes the paper's loss on the global batch. Its pooled terms (pixel means, the
  top 7% of errors, the edge sums) are then those of one process. Each rank's gradient is
  world_size times its share, and DDP's averaging makes it dL/dtheta;
- ODConv's BatchNorm normalises over the global batch (GatheredBatchNorm), as one process would.
  torch's SyncBatchNorm does the same but refuses CPU tensors, and this also runs on gloo.
"""

from __future__ import annotations

import os

import torch
import torch.nn as nn


def world() -> tuple[int, int, int]:
    """(rank, world size, local rank) from torchrun's environment; (0, 1, 0) without it."""
    size = int(os.environ.get("WORLD_SIZE", "1"))
    if size <= 1:
        return 0, 1, 0
    return int(os.environ["RANK"]), size, int(os.environ.get("LOCAL_RANK", os.environ["RANK"]))


def start(device: str) -> None:
    import atexit

    import torch.distributed as dist

    dist.init_process_group("nccl" if device.startswith("cuda") else "gloo")
    atexit.register(dist.destroy_process_group)


def gather(t: torch.Tensor) -> torch.Tensor:
    """Every rank's t, concatenated along the batch in rank order, differentiably."""
    from torch.distributed.nn.functional import all_gather

    return torch.cat(all_gather(t))


def local(t: torch.Tensor, rank: int, size: int) -> torch.Tensor:
    n = t.shape[0] // size
    return t[rank * n : (rank + 1) * n]


class GatheredBatchNorm(nn.BatchNorm2d):
    """BatchNorm2d over the global batch: in training, the rows of every rank are gathered,
    normalised (and the running statistics updated) as one batch, and this rank keeps its own."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        import torch.distributed as dist

        if not self.training:
            return super().forward(x)
        out = super().forward(gather(x))
        return local(out, dist.get_rank(), dist.get_world_size())


def gather_batch_norms(model: nn.Module) -> None:
    """Makes every BatchNorm2d of the model a GatheredBatchNorm, in place: the class changes,
    the parameters, buffers and state_dict names stay."""
    for m in model.modules():
        if type(m) is nn.BatchNorm2d:
            m.__class__ = GatheredBatchNorm
