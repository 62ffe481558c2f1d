"""Shortcut flow matching with multi-step consistency targets (the Method section and
Algorithm 1 of the MSCI paper), as pure functions over a velocity function.

Conventions, as in the paper's equations (Algorithm 1 swaps x0 and x1 in one line; the
equations are followed here):

* ``x_t = (1 − t)·x0 + t·x1``, noise x0 at t = 0, data x1 at t = 1;
* a velocity function ``v(x_t, t, d)`` is conditioned on the step size ``d``; ``d = 0`` is the
  instantaneous velocity that flow matching regresses;
* sampling with N steps integrates ``x ← x + v(x, t, 1/N)/N``.

The multi-step consistency target of step count k: starting at x_t, take k Euler steps of
size d with the model itself, v_i = v(x̂_{t+i·d}, t + i·d, d); then for j = 2..k the model at
step size j·d is regressed onto the mean of the first j velocities. For k = 2 this is exactly
the Shortcut model's self-consistency target ½(v(x_t, t, d) + v(x̂_{t+d}, t + d, d)).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import torch
from torch import Tensor

# The consistency step-count schedules of the paper's ablation (Table "tabstep"), plus "2", the
# Shortcut model's two-step target. A schedule of several counts is split into equal phases over
# training; "random" draws one of its counts at every step.
CONSISTENCY_SCHEDULES: dict[str, tuple[int, ...]] = {
    "2": (2,),
    "8": (8,),
    "4": (4,),
    "8-2": (8, 2),
    "4-2": (4, 2),
    "random": (8, 4, 2),
    "4-8-2": (4, 8, 2),
}
RANDOM_SCHEDULE = "random"

# v(x, t, d) with x of shape (B, ...) and t, d of shape (B,).
VelocityFn = Callable[[Tensor, Tensor, Tensor], Tensor]


def _per_sample(scalar: Tensor, like: Tensor) -> Tensor:
    """Reshape a (B,) tensor so that it broadcasts against ``like`` of shape (B, ...)."""
    return scalar.reshape(-1, *([1] * (like.dim() - 1))).to(like.dtype)


def consistency_step_count(
    schedule: str, step: int, schedule_steps: int, generator: torch.Generator | None = None
) -> int:
    """The step count k of the consistency targets at training step ``step``."""
    counts = CONSISTENCY_SCHEDULES[schedule]
    if schedule == RANDOM_SCHEDULE:
        return counts[int(torch.randint(len(counts), (), generator=generator))]
    phase = min(step * len(counts) // schedule_steps, len(counts) - 1)
    return counts[phase]


def interpolate(x0: Tensor, x1: Tensor, t: Tensor) -> Tensor:
    """The linear path x_t = (1 − t)·x0 + t·x1."""
    tt = _per_sample(t, x1)
    return (1.0 - tt) * x0 + tt * x1


def flow_matching_sample(
    x1: Tensor, generator: torch.Generator | None = None
) -> tuple[Tensor, Tensor, Tensor]:
    """A flow-matching training sample for data ``x1``: Gaussian noise x0 and t ~ U[0, 1) (drawn on the
    CPU ``generator``, then moved to x1's device), giving (x_t, t, the velocity target x1 − x0)."""
    x0 = torch.randn(x1.shape, generator=generator).to(x1.device, x1.dtype)
    t = torch.rand(x1.shape[0], generator=generator).to(x1.device)
    return interpolate(x0, x1, t), t, x1 - x0


def sample_consistency_times(
    batch_size: int,
    step_count: int,
    num_step_levels: int,
    generator: torch.Generator | None = None,
    device: torch.device | str = "cpu",
) -> tuple[Tensor, Tensor]:
    """Sample the small step d and start time t for the consistency part of a batch.

    d = 2^-i, with i uniform over the levels whose k steps fit in [0, 1]
    (``ceil(log2 k) <= i <= num_step_levels``), and t = n·d on the grid of d with
    ``t + k·d <= 1``, as the Shortcut model samples them.
    """
    min_level = math.ceil(math.log2(step_count))
    if min_level > num_step_levels:
        raise ValueError(
            f"step_count={step_count} needs num_step_levels >= {min_level} (so that k·d <= 1), "
            f"got num_step_levels={num_step_levels}"
        )
    levels = torch.randint(min_level, num_step_levels + 1, (batch_size,), generator=generator)
    d = torch.pow(2.0, -levels.double())
    n_start_positions = torch.round(1.0 / d).long() - step_count + 1  # n = 0 .. 1/d − k
    n = (torch.rand(batch_size, generator=generator, dtype=torch.float64) * n_start_positions).floor()
    t = n * d
    return t.float().to(device), d.float().to(device)


def teacher_step_size(d: Tensor, num_step_levels: int) -> Tensor:
    """The step size the consistency teacher is conditioned on.

    No student is ever trained at the finest level d = 2^-num_step_levels (students get j·d, j >= 2),
    so a teacher asked for it would answer with an untrained velocity, and every coarser level
    bootstraps from it. There the teacher is asked for the flow-matching velocity (d = 0) instead,
    which grounds the chain of targets in the data, as the Shortcut model's reference code does (its
    finest level is the flow-matching level). The Euler steps themselves still have size d.
    """
    return torch.where(d <= 2.0**-num_step_levels, torch.zeros_like(d), d)


@torch.no_grad()
def multi_step_targets(velocity_fn: VelocityFn, x_t: Tensor, t: Tensor, d: Tensor, step_count: int) -> Tensor:
    """Consistency targets for step sizes j·d, j = 2..k, along one Euler trajectory.

    Returns a tensor of shape (k − 1, B, ...) whose row j − 2 is (1/j)·Σ_{i<j} v_i. No
    gradient flows through the targets.
    """
    if step_count < 2:
        raise ValueError(f"step_count must be >= 2 for a consistency target, got {step_count}")
    dd = _per_sample(d, x_t)
    x, time = x_t, t
    velocity_sum = torch.zeros_like(x_t)
    targets = []
    for i in range(step_count):
        v = velocity_fn(x, time, d)
        velocity_sum = velocity_sum + v
        if i >= 1:
            targets.append(velocity_sum / (i + 1))
        x = x + v * dd
        time = time + d
    return torch.stack(targets)


def euler_sample(velocity_fn: VelocityFn, x0: Tensor, num_steps: int) -> Tensor:
    """Integrate from noise x0 at t = 0 to t = 1 in ``num_steps`` steps, each conditioned on
    its own step size d = 1/N (N = 1 is the one-step, 1-NFE sampler)."""
    if num_steps < 1:
        raise ValueError(f"num_steps must be >= 1, got {num_steps}")
    batch = x0.shape[0]
    step = 1.0 / num_steps
    d = torch.full((batch,), step, device=x0.device, dtype=torch.float32)
    x = x0
    for i in range(num_steps):
        t = torch.full((batch,), i * step, device=x0.device, dtype=torch.float32)
        x = x + step * velocity_fn(x, t, d)
    return x
