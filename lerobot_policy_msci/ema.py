"""An exponential moving average of a network's weights, for evaluation and rollout.

The decay follows Diffusion Policy's EMA (diffusers' ``EMAModel`` with warm-up, which LeRobot's
trainer-level EMA also wraps): after n earlier updates the next one uses

    decay = min(1 − n^(−power), max_decay),   and 0 (a copy) for n <= 1,

so the average starts as a copy of the weights and its horizon grows with training (power 0.75:
a memory of about 180 steps after 1,000 updates, 400 after 3,000), up to 1 / (1 − max_decay).
"""

from __future__ import annotations

import copy

import torch
from torch import nn


def ema_decay(updates_done: int, power: float, max_decay: float) -> float:
    """The decay of the update that follows ``updates_done`` earlier ones."""
    if updates_done <= 1:
        return 0.0
    return min(1.0 - updates_done**-power, max_decay)


class WeightAverage(nn.Module):
    """A frozen copy of ``network`` whose parameters follow the online ones' moving average.

    Buffers (msci's codebook) are copied, not averaged. The update counter is a buffer, so
    a checkpoint resumes the schedule where it stopped.
    """

    def __init__(self, network: nn.Module, power: float, max_decay: float):
        super().__init__()
        self.power = power
        self.max_decay = max_decay
        self.average = copy.deepcopy(network).requires_grad_(False)
        self.register_buffer("updates_done", torch.tensor(0, dtype=torch.int64))

    @torch.no_grad()
    def update(self, network: nn.Module) -> float:
        """Move the average toward ``network``'s current weights; returns the decay used."""
        decay = ema_decay(int(self.updates_done), self.power, self.max_decay)
        for average, online in zip(self.average.parameters(), network.parameters(), strict=True):
            if online.requires_grad:
                average.lerp_(online, 1.0 - decay)
            else:
                average.copy_(online)
        for average, online in zip(self.average.buffers(), network.buffers(), strict=True):
            average.copy_(online)
        self.updates_done += 1
        return decay
