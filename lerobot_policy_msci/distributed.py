"""The few torch.distributed operations msci needs; each is the identity without a process group, so
single-process training never touches torch.distributed."""

from __future__ import annotations

import torch
import torch.distributed as dist
from torch import Tensor


def process_group_size() -> int:
    """Processes in the running ``torch.distributed`` group; 1 without one."""
    return dist.get_world_size() if dist.is_available() and dist.is_initialized() else 1


def process_rank() -> int:
    """This process's rank; 0 without a process group."""
    return dist.get_rank() if process_group_size() > 1 else 0


def average_across_processes(
    g1: list[Tensor], g2: list[Tensor], losses: Tensor
) -> tuple[list[Tensor], list[Tensor], Tensor]:
    """Average both gradients and the losses over the processes of ``torch.distributed`` (one all-reduce
    of a flat buffer); the identity when no process group is running."""
    if process_group_size() == 1:
        return g1, g2, losses
    tensors = [*g1, *g2, losses]
    flat = torch.cat([t.reshape(-1).float() for t in tensors])
    dist.all_reduce(flat, op=dist.ReduceOp.SUM)
    flat /= dist.get_world_size()
    out, offset = [], 0
    for t in tensors:
        out.append(flat[offset : offset + t.numel()].view_as(t).to(t.dtype))
        offset += t.numel()
    n = len(g1)
    return out[:n], out[n : 2 * n], out[-1]


def on_any_process(flag: bool, device: torch.device) -> bool:
    """``flag`` OR-ed over the processes of ``torch.distributed`` (itself without a process group)."""
    if process_group_size() == 1:
        return flag
    value = torch.tensor(float(flag), device=device)
    dist.all_reduce(value, op=dist.ReduceOp.MAX)
    return bool(value.item())
