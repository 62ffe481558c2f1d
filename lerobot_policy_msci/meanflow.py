"""The MeanFlow objective (Geng et al. 2025, "Mean Flows for One-step Generative Modeling"),
as pure functions over a velocity function, in the conventions of ``shortcut.py``:

* ``x_t = (1 − t)·x0 + t·x1``, noise x0 at t = 0, data x1 at t = 1; the conditional velocity
  is ``v = x1 − x0``;
* the network ``u(x, t, d)`` is conditioned on the step size ``d >= 0``; ``d = 0`` is the
  instantaneous velocity, and for ``d > 0`` it is the average velocity over [t, t + d],
  ``u(x_t, t, d) = (1/d)·∫_t^{t+d} v(x_s, s) ds``;
* sampling is ``shortcut.euler_sample``; one step is ``x1 = x0 + u(x0, 0, 1)``.

The paper runs time the other way (data at 0, noise at 1) and writes u(z, r, t) with r < t;
here the step runs forward from t to the end point r = t + d.

Derivation of the target. Hold the end point r fixed and write d = r − t. The definition gives

    (r − t)·u(x_t, t, r − t) = ∫_t^r v(x_s, s) ds.

Differentiate both sides w.r.t. t along the trajectory (dx_t/dt = v(x_t, t), dd/dt = −1):

    −u + (r − t)·du/dt = −v,   du/dt = ∂_x u·v + ∂_t u − ∂_d u,

so the average velocity satisfies

    u = v + d·(∂_x u·v + ∂_t u − ∂_d u).

The right-hand side, with the network in place of u and the gradient stopped, is the
regression target; du/dt is one Jacobian-vector product of u with tangents (v, 1, −1) for
(x, t, d). At d = 0 the target is v, which is plain flow matching. As in the paper, the
conditional velocity x1 − x0 stands in for the marginal v(x_t, t), both in the target and in
the tangent.
"""

from __future__ import annotations

import torch
from torch import Tensor
from torch.nn.attention import SDPBackend, sdpa_kernel

from lerobot_policy_msci.shortcut import VelocityFn, _per_sample, interpolate

# The paper's best setting (its ablation Table 1a): 25 % of the samples with r ≠ t, the
# other 75 % with d = 0, which are plain flow matching.
DEFAULT_INSTANTANEOUS_FRACTION = 0.75
# The paper's logit-normal time distribution lognorm(−0.4, 1.0), with the mean's sign flipped
# because its time runs from data to noise and ours from noise to data.
DEFAULT_LOGIT_MEAN = 0.4
DEFAULT_LOGIT_STD = 1.0
# The time distributions of the paper's ablation (its Table 1d): logit-normal (its choice) and
# uniform, which draws the long steps of one-step sampling far more often (d > 0.8 for 4 % of
# the pairs, against about 0.1 %); uniform is the default (docs/findings.md, 2026-12-22).
TIME_DISTRIBUTIONS = ("logit_normal", "uniform")
DEFAULT_TIME_DISTRIBUTION = "uniform"
# The paper's adaptive weight 1/(‖Δ‖² + c)^p uses c = 1e-3; here ‖Δ‖² is the per-sample
# mean over elements rather than the sum, so that p = 0 is the plain MSE of the rest of the
# package.
ADAPTIVE_WEIGHT_EPS = 1e-3


def sample_meanflow_times(
    batch_size: int,
    instantaneous_fraction: float = DEFAULT_INSTANTANEOUS_FRACTION,
    generator: torch.Generator | None = None,
    device: torch.device | str = "cpu",
    logit_mean: float = DEFAULT_LOGIT_MEAN,
    logit_std: float = DEFAULT_LOGIT_STD,
    time_distribution: str = DEFAULT_TIME_DISTRIBUTION,
) -> tuple[Tensor, Tensor]:
    """Sample the start time t and step size d of a batch, with t ∈ [0, 1) and d ∈ [0, 1 − t].

    Two times are drawn from ``time_distribution`` (one of ``TIME_DISTRIBUTIONS``; the logit-normal
    one has ``logit_mean`` and ``logit_std``), t is the earlier and t + d the later; a fraction
    ``instantaneous_fraction`` of the samples then get d = 0.
    """
    if not 0.0 <= instantaneous_fraction <= 1.0:
        raise ValueError(f"instantaneous_fraction must be in [0, 1], got {instantaneous_fraction}")
    if time_distribution == "logit_normal":
        normal = torch.randn(2, batch_size, generator=generator, dtype=torch.float64)
        times = torch.sigmoid(logit_mean + logit_std * normal)
    elif time_distribution == "uniform":
        times = torch.rand(2, batch_size, generator=generator, dtype=torch.float64)
    else:
        raise ValueError(f"time_distribution must be one of {TIME_DISTRIBUTIONS}, got {time_distribution!r}")
    t, end = times.min(dim=0).values, times.max(dim=0).values
    instantaneous = torch.rand(batch_size, generator=generator, dtype=torch.float64) < instantaneous_fraction
    d = torch.where(instantaneous, 0.0, end - t)
    t = t.float()
    # Rounding to float32 must not push t + d past 1.
    d = torch.minimum(d.float(), 1.0 - t)
    return t.to(device), d.to(device)


def velocity_and_total_derivative(
    velocity_fn: VelocityFn, x_t: Tensor, t: Tensor, d: Tensor, v: Tensor
) -> tuple[Tensor, Tensor]:
    """u(x_t, t, d) and its derivative du/dt along the trajectory with the end point t + d held
    fixed, ∂_x u·v + ∂_t u − ∂_d u, from one forward-mode pass.

    Gradients flow through both outputs; the caller stops them where it needs to.
    """
    tangents = (v, torch.ones_like(t), -torch.ones_like(d))
    # F.scaled_dot_product_attention's fused CPU kernel has no forward-mode derivative
    # (NotImplementedError for _scaled_dot_product_flash_attention_for_cpu); the math kernel
    # computes the same attention from primitives that have one. It is chosen on every
    # device, since the fused CUDA kernels are not known to support forward mode either.
    with sdpa_kernel(SDPBackend.MATH):
        return torch.func.jvp(velocity_fn, (x_t, t, d), tangents)


def _stopped_target(v: Tensor, d: Tensor, du_dt: Tensor) -> Tensor:
    return (v + _per_sample(d, v) * du_dt).detach()


def meanflow_target(velocity_fn: VelocityFn, x_t: Tensor, t: Tensor, d: Tensor, v: Tensor) -> Tensor:
    """The regression target v + d·du/dt for u(x_t, t, d), with no gradient through it."""
    _, du_dt = velocity_and_total_derivative(velocity_fn, x_t, t, d, v)
    return _stopped_target(v, d, du_dt)


def meanflow_loss(
    velocity_fn: VelocityFn, x0: Tensor, x1: Tensor, t: Tensor, d: Tensor, adaptive_weight_power: float = 0.0
) -> Tensor:
    """Mean squared error of u(x_t, t, d) against the stop-gradient MeanFlow target.

    ``adaptive_weight_power`` p > 0 weights each sample's error e by sg(1/(e + c)^p), the
    paper's adaptive loss weighting (it uses p = 1); p = 0 is the plain MSE.
    """
    x_t = interpolate(x0, x1, t)
    v = x1 - x0
    # The primal output of the JVP is the prediction itself, so no second forward pass.
    u, du_dt = velocity_and_total_derivative(velocity_fn, x_t, t, d, v)
    target = _stopped_target(v, d, du_dt)
    per_sample_error = (u - target).pow(2).flatten(1).mean(dim=1)
    if adaptive_weight_power == 0.0:
        return per_sample_error.mean()
    weight = (per_sample_error.detach() + ADAPTIVE_WEIGHT_EPS).pow(-adaptive_weight_power)
    return (weight * per_sample_error).mean()
