"""MeanFlow target, loss and time sampling (meanflow.py)."""

import pytest
import torch
from torch import nn

from lerobot_policy_msci.meanflow import (
    meanflow_loss,
    meanflow_target,
    sample_meanflow_times,
    velocity_and_total_derivative,
)
from lerobot_policy_msci.shortcut import euler_sample, interpolate
from lerobot_policy_msci.udit1d import UDiT1d

# torch.func.jvp's first use registers PyTorch's own decompositions with torch.jit.script.
pytestmark = pytest.mark.filterwarnings("ignore:`torch.jit.script` is deprecated:DeprecationWarning")


class ToyVelocity(nn.Module):
    """u(x, t, d) for x of shape (B, dim): an MLP on [x, t, d]."""

    def __init__(self, dim: int, width: int = 32):
        super().__init__()
        self.net = nn.Sequential(
            nn.Linear(dim + 2, width), nn.SiLU(), nn.Linear(width, width), nn.SiLU(), nn.Linear(width, dim)
        )

    def forward(self, x, t, d):
        return self.net(torch.cat([x, t[:, None].to(x.dtype), d[:, None].to(x.dtype)], dim=-1))


def _average_times(batch: int, seed: int = 0):
    """(t, d) in float64 with every d > 0, where the analytic average velocities are defined."""
    t, d = sample_meanflow_times(batch, 0.0, torch.Generator().manual_seed(seed))
    return t.double(), d.double().clamp_min(1e-3)


def _linear_ode_average_velocity(lam):
    """dx/dt = λx: the flow is x·exp(λs), so the average velocity over [t, t+d] is x·(e^{λd} − 1)/d."""

    def average_velocity(x, t, d):
        dd = d.reshape(-1, 1, 1)
        return x * torch.expm1(lam * dd) / dd

    return average_velocity, lambda x, t: lam * x


def _time_dependent_average_velocity(a):
    """dx/dt = a·t: the average velocity over [t, t+d] is a·(2t + d)/2, independent of x."""

    def average_velocity(x, t, d):
        return (a * (2 * t + d).reshape(-1, 1, 1) / 2).expand_as(x)

    return average_velocity, lambda x, t: (a * t.reshape(-1, 1, 1)).expand_as(x)


@pytest.mark.parametrize(
    "field",
    [
        _linear_ode_average_velocity(0.7),
        _linear_ode_average_velocity(-1.3),
        _time_dependent_average_velocity(torch.tensor([1.5, -2.0], dtype=torch.float64)),
    ],
    ids=["linear-0.7", "linear--1.3", "time-dependent"],
)
def test_target_is_a_fixed_point_for_the_exact_average_velocity(field):
    """With u the exact average velocity and v the exact instantaneous velocity, the target is u:
    the linear field checks the ∂_x u·v term and ∂_d u's sign, the time-dependent one ∂_t u's."""
    average_velocity, instantaneous_velocity = field
    t, d = _average_times(64)
    x = torch.randn(64, 5, 2, dtype=torch.float64)
    target = meanflow_target(average_velocity, x, t, d, instantaneous_velocity(x, t))
    torch.testing.assert_close(target, average_velocity(x, t, d), rtol=1e-10, atol=1e-10)


def test_total_derivative_matches_finite_differences():
    """du/dt moves x along v, t forward and d back (the end point t + d fixed)."""
    torch.manual_seed(0)
    fn = ToyVelocity(3).double()
    t, d = _average_times(16)
    x, v = torch.randn(16, 3, dtype=torch.float64), torch.randn(16, 3, dtype=torch.float64)
    u, du_dt = velocity_and_total_derivative(fn, x, t, d, v)
    h = 1e-5
    forward, backward = fn(x + h * v, t + h, d - h), fn(x - h * v, t - h, d + h)
    torch.testing.assert_close(u, fn(x, t, d))
    torch.testing.assert_close(du_dt, (forward - backward) / (2 * h), rtol=1e-6, atol=1e-8)


def test_target_is_the_velocity_at_zero_step_size():
    torch.manual_seed(0)
    fn = ToyVelocity(3).double()
    t, d = _average_times(8)
    d[::2] = 0.0
    x, v = torch.randn(8, 3, dtype=torch.float64), torch.randn(8, 3, dtype=torch.float64)
    target = meanflow_target(fn, x, t, d, v)
    torch.testing.assert_close(target[::2], v[::2], rtol=0, atol=0)
    assert not torch.allclose(target[1::2], v[1::2])


@pytest.mark.parametrize("fraction", [0.0, 0.25, 0.75, 1.0])
def test_sampled_times_lie_in_range_with_the_requested_instantaneous_fraction(fraction):
    t, d = sample_meanflow_times(20000, fraction, torch.Generator().manual_seed(0))
    assert t.shape == d.shape == (20000,) and t.dtype == d.dtype == torch.float32
    assert (t >= 0).all() and (t < 1).all()
    assert (d >= 0).all() and (d <= 1 - t).all()
    assert abs((d == 0).float().mean().item() - fraction) < 0.02
    if fraction < 1.0:
        # The step sizes cover most of [0, 1], not just small steps.
        assert d.max() > 0.7


def test_sampled_times_reject_a_fraction_outside_the_unit_interval():
    with pytest.raises(ValueError, match="instantaneous_fraction"):
        sample_meanflow_times(4, 1.5)


def test_uniform_times_draw_the_one_step_query_far_more_often_than_logit_normal():
    """Two uniform times are at least 0.8 apart with probability 0.2² = 4 %; two logit-normal
    ones about 0.1 % of the time. Both keep t ∈ [0, 1) and t + d ≤ 1."""
    n = 200_000
    long_step_fraction = {}
    for distribution in ("logit_normal", "uniform"):
        t, d = sample_meanflow_times(n, 0.0, torch.Generator().manual_seed(0), time_distribution=distribution)
        assert (t >= 0).all() and (t < 1).all() and (d >= 0).all() and (d <= 1 - t).all()
        long_step_fraction[distribution] = (d > 0.8).float().mean().item()
    assert abs(long_step_fraction["uniform"] - 0.04) < 0.003
    assert long_step_fraction["logit_normal"] < 0.003


def test_sampled_times_reject_an_unknown_time_distribution():
    with pytest.raises(ValueError, match="time_distribution must be one of .* got 'beta'"):
        sample_meanflow_times(4, time_distribution="beta")


def _tiny_udit():
    torch.manual_seed(0)
    net = UDiT1d(action_dim=3, cond_dim=5, hidden_dim=32, num_heads=4, num_encoder_layers=1)
    # Off the zero initialisation, so that u and du/dt depend on every parameter.
    for p in net.parameters():
        nn.init.normal_(p, std=0.1)
    return net


def test_jvp_runs_through_udit1d():
    net = _tiny_udit()
    cond = torch.randn(4, 5)
    x, v = torch.randn(4, 6, 3), torch.randn(4, 6, 3)
    t, d = sample_meanflow_times(4, 0.0, torch.Generator().manual_seed(0))
    u, du_dt = velocity_and_total_derivative(lambda x, t, d: net(x, t, d, cond), x, t, d, v)
    assert u.shape == du_dt.shape == x.shape
    assert torch.isfinite(u).all() and torch.isfinite(du_dt).all()
    assert du_dt.abs().sum() > 0


def test_loss_gradient_reaches_udit1d_but_not_through_the_target():
    """The loss's gradient must be that of an MSE against a constant target."""
    net = _tiny_udit()
    cond = torch.randn(4, 5)

    def fn(x, t, d):
        return net(x, t, d, cond)

    x0, x1 = torch.randn(4, 6, 3), torch.randn(4, 6, 3)
    t, d = sample_meanflow_times(4, 0.0, torch.Generator().manual_seed(0))
    meanflow_loss(fn, x0, x1, t, d).backward()
    grads = [p.grad.clone() for p in net.parameters()]
    assert all(torch.isfinite(g).all() for g in grads)
    assert all(g.abs().sum() > 0 for g in grads)

    net.zero_grad()
    x_t = interpolate(x0, x1, t)
    target = meanflow_target(fn, x_t, t, d, x1 - x0)
    assert not target.requires_grad
    (fn(x_t, t, d) - target).pow(2).mean().backward()
    for g, p in zip(grads, net.parameters(), strict=True):
        torch.testing.assert_close(g, p.grad)


def test_adaptive_weight_power_zero_is_plain_mse_and_positive_power_downweights_large_errors():
    torch.manual_seed(0)
    fn = ToyVelocity(2)
    x0, x1 = torch.randn(32, 2), 3 * torch.randn(32, 2)
    t, d = sample_meanflow_times(32, 0.5, torch.Generator().manual_seed(0))
    plain = meanflow_loss(fn, x0, x1, t, d)
    x_t = interpolate(x0, x1, t)
    target = meanflow_target(fn, x_t, t, d, x1 - x0)
    torch.testing.assert_close(plain, (fn(x_t, t, d) - target).pow(2).mean())
    # With p = 1 each sample's weighted error e/(e + c) is below 1.
    assert meanflow_loss(fn, x0, x1, t, d, adaptive_weight_power=1.0) < 1.0 < plain


def test_one_step_sampling_of_a_meanflow_trained_model_reaches_both_data_modes():
    """Data at ±1 in 1-D: the ideal one-step map sends noise x0 to sign(x0). Flow matching
    alone, which sees only d = 0, lands far from the modes in one step (median error 0.4–1.0
    in trials), the MeanFlow model within about 0.15."""
    torch.manual_seed(0)
    fn = ToyVelocity(1, width=64)
    steps, batch = 800, 512
    optimizer = torch.optim.Adam(fn.parameters(), lr=3e-3)
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(optimizer, steps)
    generator = torch.Generator().manual_seed(0)
    for _ in range(steps):
        x1 = torch.where(torch.rand(batch, 1, generator=generator) < 0.5, -1.0, 1.0)
        x0 = torch.randn(batch, 1, generator=generator)
        t, d = sample_meanflow_times(batch, generator=generator)
        loss = meanflow_loss(fn, x0, x1, t, d)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        schedule.step()
    with torch.no_grad():
        samples = euler_sample(fn, torch.randn(2000, 1, generator=generator), num_steps=1)
    distance_to_mode = (samples.abs() - 1).abs()
    assert distance_to_mode.median() < 0.25
    assert 0.35 < (samples > 0).float().mean() < 0.65
