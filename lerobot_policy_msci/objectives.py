"""The training objectives over the shared velocity network v(x_t, t, d | o), each owning its losses and
the velocity its Euler sampler asks for (as LeRobot's ``multi_task_dit`` has one class per objective).

``training_objective`` picks one: "msci" (the paper's method), "flow_matching" and "meanflow" (baselines).
An objective sees the network through ``ActionFlowNets``: the student ``velocity``, the consistency
``teacher`` and the Gaussian ``codebook`` prior.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar, Protocol

import torch
import torch.nn.functional as F  # noqa: N812
from torch import Tensor, nn

from .codebook import GaussianCodebook
from .meanflow import meanflow_loss, sample_meanflow_times
from .shortcut import (
    VelocityFn,
    consistency_step_count,
    flow_matching_sample,
    interpolate,
    multi_step_targets,
    sample_consistency_times,
    teacher_step_size,
)


class ActionFlowNets(Protocol):
    velocity: nn.Module  # (x, t, d, cond) -> velocity
    teacher: nn.Module  # the consistency targets' network: ``velocity`` or its moving average
    codebook: GaussianCodebook


def consistency_batch_size(batch_size: int, fraction: float) -> int:
    """How many samples of a batch get the consistency loss: ``fraction`` of it, at least one."""
    return max(1, round(batch_size * fraction))


def masked_mse(pred: Tensor, target: Tensor, valid: Tensor | None) -> Tensor:
    """Mean squared error over the entries where ``valid`` (broadcast to the error) is 1."""
    error = F.mse_loss(pred, target.to(pred.dtype), reduction="none")
    if valid is None:
        return error.mean()
    valid = valid.expand_as(error)
    return (error * valid).sum() / valid.sum().clamp_min(1.0)


class TrainingObjective:
    """One way of training the velocity network, and the velocity its sampler integrates."""

    # The smallest batch ``losses`` accepts; the policy repeats a shorter one (an epoch's last batch).
    min_batch_size: ClassVar[int] = 1

    def losses(
        self,
        nets: ActionFlowNets,
        cond: Tensor,
        actions: Tensor,
        valid: Tensor | None,
        generator: torch.Generator | None,
        training_step: int,
    ) -> tuple[dict[str, Tensor], dict[str, float]]:
        """The named losses for (B, horizon, action_dim) ``actions`` under conditioning ``cond``, and extra
        values to log. ``valid`` (B, horizon, 1) masks padded actions; all noise comes from ``generator``."""
        raise NotImplementedError

    def total_loss(self, losses: dict[str, Tensor], batch_size: int) -> Tensor:
        """The single loss to minimize when the losses are not combined by AGA."""
        return sum(losses.values())

    def sampling_velocity(self, nets: ActionFlowNets, cond: Tensor) -> VelocityFn:
        return lambda x, t, d: nets.velocity(x, t, d, cond)


class FlowMatching(TrainingObjective):
    """Plain (rectified) flow matching at d = 0, the baseline without shortcuts."""

    def losses(self, nets, cond, actions, valid, generator, training_step):
        xt, t, target = flow_matching_sample(actions, generator)
        pred = nets.velocity(xt, t, torch.zeros_like(t), cond)
        return {"loss_fm": masked_mse(pred, target, valid)}, {}

    def sampling_velocity(self, nets, cond):
        # Trained at d = 0 only: every Euler step asks for the instantaneous velocity.
        return lambda x, t, d: nets.velocity(x, t, torch.zeros_like(d), cond)


@dataclass(frozen=True)
class MeanFlow(TrainingObjective):
    """MeanFlow (Geng et al., 2025): the average velocity over [t, t + d] from the MeanFlow identity."""

    adaptive_weight_power: float
    time_distribution: str

    def losses(self, nets, cond, actions, valid, generator, training_step):
        # Codebook noise, as at inference: the one-step map is learned from the prior it is sampled from.
        x0 = nets.codebook.sample(actions.shape[0], generator).to(actions.dtype)
        t, d = sample_meanflow_times(
            actions.shape[0],
            generator=generator,
            device=actions.device,
            time_distribution=self.time_distribution,
        )
        loss = meanflow_loss(
            lambda x, tt, dd: nets.velocity(x, tt, dd, cond), x0, actions, t, d, self.adaptive_weight_power
        )
        return {"loss_meanflow": loss}, {}


@dataclass(frozen=True)
class MultiStepConsistency(TrainingObjective):
    """The paper's objective (Algorithm 1): L_FM at d = 0 on Gaussian noise for the batch's first part, and
    L_MC on codebook noise for the rest, whose targets for step sizes j·d, j = 2..k, average k Euler steps
    of the teacher along one trajectory."""

    consistency_fraction: float
    consistency_schedule: str
    consistency_schedule_steps: int
    num_step_levels: int
    ground_finest_teacher_step: bool
    consistency_loss_reduction: str  # "sum" over j, as the paper writes L_MC, or "mean"
    weight_losses_by_batch_share: bool

    min_batch_size: ClassVar[int] = 2  # one sample for each loss

    def losses(self, nets, cond, actions, valid, generator, training_step):
        # Drawn first, so that the "random" schedule's draw precedes the noise's.
        step_count = consistency_step_count(
            self.consistency_schedule, training_step, self.consistency_schedule_steps, generator
        )
        batch_size = actions.shape[0]
        n_consistency = consistency_batch_size(batch_size, self.consistency_fraction)
        n_flow = batch_size - n_consistency
        if n_flow < 1:
            raise ValueError(
                f"msci training needs a batch of at least 2 samples (one for each loss), got {batch_size}"
            )

        xt_flow, t_flow, target_flow = flow_matching_sample(actions[n_consistency:], generator)

        x1_mc = actions[:n_consistency]
        x0_mc = nets.codebook.sample(n_consistency, generator).to(x1_mc.dtype)
        t_mc, d_mc = sample_consistency_times(
            n_consistency, step_count, self.num_step_levels, generator, actions.device
        )
        xt_mc = interpolate(x0_mc, x1_mc, t_mc)
        cond_mc = cond[:n_consistency]
        cond_teacher = cond_mc.detach()
        # The Euler steps have size d_mc; the step size the teacher is conditioned on is fixed per sample.
        d_teacher = teacher_step_size(d_mc, self.num_step_levels) if self.ground_finest_teacher_step else d_mc
        targets = multi_step_targets(
            lambda x, t, d: nets.teacher(x, t, d_teacher, cond_teacher), xt_mc, t_mc, d_mc, step_count
        )

        # One student pass over the flow samples and every (sample, j) pair.
        n_levels = step_count - 1
        multiples = torch.arange(2, step_count + 1, device=actions.device, dtype=d_mc.dtype)
        pred = nets.velocity(
            torch.cat([xt_flow, xt_mc.repeat(n_levels, 1, 1)]),
            torch.cat([t_flow, t_mc.repeat(n_levels)]),
            torch.cat([torch.zeros_like(t_flow), (multiples[:, None] * d_mc[None]).flatten()]),
            torch.cat([cond[n_consistency:], cond_mc.repeat(n_levels, 1)]),
        )
        pred_flow, pred_mc = pred[:n_flow], pred[n_flow:].reshape(n_levels, n_consistency, *actions.shape[1:])

        loss_fm = masked_mse(pred_flow, target_flow, None if valid is None else valid[n_consistency:])
        loss_mc = sum(
            masked_mse(pred_mc[j], targets[j], None if valid is None else valid[:n_consistency])
            for j in range(n_levels)
        )
        if self.consistency_loss_reduction == "mean":
            loss_mc = loss_mc / n_levels
        return {"loss_fm": loss_fm, "loss_mc": loss_mc}, {"consistency_steps": float(step_count)}

    def total_loss(self, losses, batch_size):
        if not self.weight_losses_by_batch_share:
            return super().total_loss(losses, batch_size)
        # The Shortcut reference code's single MSE over the batch.
        share = consistency_batch_size(batch_size, self.consistency_fraction) / batch_size
        return (1.0 - share) * losses["loss_fm"] + share * losses["loss_mc"]


# The objectives by their ``training_objective`` name, each built from an ``MsciConfig``'s settings.
OBJECTIVE_BUILDERS = {
    "msci": lambda config: MultiStepConsistency(
        config.consistency_fraction,
        config.consistency_schedule,
        config.consistency_schedule_steps,
        config.num_step_levels,
        config.ground_finest_teacher_step,
        config.consistency_loss_reduction,
        config.weight_losses_by_batch_share,
    ),
    "flow_matching": lambda config: FlowMatching(),
    "meanflow": lambda config: MeanFlow(
        config.meanflow_adaptive_weight_power, config.meanflow_time_distribution
    ),
}


def make_objective(config) -> TrainingObjective:
    """The objective named by ``config.training_objective`` (validated by the config), with its settings."""
    return OBJECTIVE_BUILDERS[config.training_objective](config)
