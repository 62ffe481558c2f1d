"""Shortcut targets and sampler (Method section and Algorithm 1)."""

import math

import pytest
import torch
from torch import nn

from lerobot_policy_msci.codebook import GaussianCodebook
from lerobot_policy_msci.shortcut import (
    CONSISTENCY_SCHEDULES,
    consistency_step_count,
    euler_sample,
    flow_matching_sample,
    interpolate,
    multi_step_targets,
    sample_consistency_times,
    teacher_step_size,
)


def test_interpolation_puts_noise_at_zero_and_data_at_one():
    x0, x1 = torch.randn(4, 3, 2), torch.randn(4, 3, 2)
    torch.testing.assert_close(interpolate(x0, x1, torch.zeros(4)), x0)
    torch.testing.assert_close(interpolate(x0, x1, torch.ones(4)), x1)
    torch.testing.assert_close(interpolate(x0, x1, torch.full((4,), 0.25)), 0.75 * x0 + 0.25 * x1)


@pytest.mark.parametrize("k", [2, 3, 4, 8])
def test_targets_equal_exact_average_velocity_for_a_linear_ode(k):
    """dx/dt = λx has flow x·exp(λs). With v(x, t, d) its exact average velocity over [t, t+d], the
    multi-step target for j·d must be the exact average velocity over [t, t + j·d]."""
    lam = 0.7

    def shortcut_velocity(x, t, d):
        dd = d.reshape(-1, 1, 1)
        return x * torch.expm1(lam * dd) / dd

    torch.manual_seed(0)
    t, d = sample_consistency_times(64, k, num_step_levels=6)
    x = torch.randn(64, 5, 2, dtype=torch.float64)
    targets = multi_step_targets(shortcut_velocity, x, t.double(), d.double(), k)
    assert targets.shape == (k - 1, 64, 5, 2)
    for j in range(2, k + 1):
        span = (j * d.double()).reshape(-1, 1, 1)
        exact = x * torch.expm1(lam * span) / span
        torch.testing.assert_close(targets[j - 2], exact, rtol=1e-10, atol=1e-10)


def test_targets_equal_exact_average_velocity_for_a_time_dependent_field():
    """dx/dt = a·t: the average velocity over [t, t+s] is a(2t + s)/2."""
    a = torch.tensor([1.5, -2.0], dtype=torch.float64)

    def shortcut_velocity(x, t, d):
        return (a * (2 * t + d).reshape(-1, 1, 1) / 2).expand_as(x)

    t, d = sample_consistency_times(32, 4, num_step_levels=5)
    x = torch.randn(32, 3, 2, dtype=torch.float64)
    targets = multi_step_targets(shortcut_velocity, x, t.double(), d.double(), 4)
    for j in range(2, 5):
        exact = (a * (2 * t.double() + j * d.double()).reshape(-1, 1, 1) / 2).expand_as(x)
        torch.testing.assert_close(targets[j - 2], exact)


def test_k2_is_the_shortcut_target():
    torch.manual_seed(1)
    net = nn.Sequential(nn.Linear(4, 16), nn.Tanh(), nn.Linear(16, 2))

    def velocity(x, t, d):
        tt = t.reshape(-1, 1, 1).expand(*x.shape[:2], 1)
        dd = d.reshape(-1, 1, 1).expand(*x.shape[:2], 1)
        return net(torch.cat([x, tt, dd], dim=-1))

    x = torch.randn(8, 6, 2)
    t, d = sample_consistency_times(8, 2, num_step_levels=7)
    v1 = velocity(x, t, d)
    v2 = velocity(x + d.reshape(-1, 1, 1) * v1, t + d, d)
    shortcut = (v1 + v2) / 2
    ours = multi_step_targets(velocity, x, t, d, 2)
    assert ours.shape == (1, 8, 6, 2)
    torch.testing.assert_close(ours[0], shortcut)
    assert not ours.requires_grad


@pytest.mark.parametrize("k", [2, 4, 8])
def test_consistency_times_fit_in_unit_interval_on_the_grid(k):
    t, d = sample_consistency_times(4000, k, num_step_levels=7, generator=torch.Generator().manual_seed(0))
    levels = -torch.log2(d)
    assert torch.allclose(levels, levels.round())
    assert levels.min() >= math.ceil(math.log2(k)) and levels.max() <= 7
    assert (t + k * d <= 1 + 1e-6).all() and (t >= 0).all()
    assert torch.allclose(t / d, (t / d).round(), atol=1e-4)
    # The largest step size k·d = 1 is reachable, which is what one-step sampling uses.
    assert ((k * d - 1).abs() < 1e-6).any()


def test_consistency_times_reject_too_few_levels():
    with pytest.raises(ValueError, match="num_step_levels"):
        sample_consistency_times(4, 8, num_step_levels=2)


def test_euler_sample_conditions_on_its_step_size():
    seen = []

    def velocity(x, t, d):
        seen.append((t.clone(), d.clone()))
        return torch.ones_like(x)

    out = euler_sample(velocity, torch.zeros(3, 4, 2), num_steps=4)
    torch.testing.assert_close(out, torch.ones(3, 4, 2))
    assert [float(t[0]) for t, _ in seen] == [0.0, 0.25, 0.5, 0.75]
    assert all(float(d[0]) == 0.25 for _, d in seen)
    seen.clear()
    euler_sample(velocity, torch.zeros(2, 4, 2), num_steps=1)
    assert len(seen) == 1 and float(seen[0][1][0]) == 1.0


def test_schedules():
    assert set(CONSISTENCY_SCHEDULES) == {"2", "8", "4", "8-2", "4-2", "random", "4-8-2"}
    assert [consistency_step_count("4-8-2", s, 300) for s in (0, 99, 100, 199, 200, 299, 10_000)] == [
        4,
        4,
        8,
        8,
        2,
        2,
        2,
    ]
    assert [consistency_step_count("8-2", s, 100) for s in (0, 49, 50)] == [8, 8, 2]
    assert consistency_step_count("4", 123456, 10) == 4
    gen = torch.Generator().manual_seed(0)
    drawn = {consistency_step_count("random", 0, 10, generator=gen) for _ in range(100)}
    assert drawn == {8, 4, 2}


def test_codebook_is_seeded_and_draws_its_entries():
    a, b = GaussianCodebook(16, (4, 2), seed=3), GaussianCodebook(16, (4, 2), seed=3)
    torch.testing.assert_close(a.entries, b.entries)
    assert not torch.equal(a.entries, GaussianCodebook(16, (4, 2), seed=4).entries)
    sample = a.sample(50)
    assert sample.shape == (50, 4, 2)
    matches = (sample[:, None] == a.entries[None]).flatten(2).all(-1).any(-1)
    assert matches.all()
    assert "entries" in a.state_dict()


def test_codebook_size_zero_is_plain_gaussian():
    book = GaussianCodebook(0, (4, 2), seed=0)
    x = book.sample(2000)
    assert x.shape == (2000, 4, 2)
    assert abs(x.mean().item()) < 0.05 and abs(x.std().item() - 1) < 0.05


def test_flow_matching_sample_lies_on_the_path_and_targets_its_velocity():
    x1 = torch.randn(5, 3, 2)
    x_t, t, target = flow_matching_sample(x1, torch.Generator().manual_seed(0))
    x0 = x1 - target
    assert t.shape == (5,) and torch.all((t >= 0) & (t < 1))
    assert torch.allclose(x_t, (1 - t[:, None, None]) * x0 + t[:, None, None] * x1, atol=1e-6)
    again = flow_matching_sample(x1, torch.Generator().manual_seed(0))
    assert all(torch.equal(a, b) for a, b in zip((x_t, t, target), again, strict=True))


def test_teacher_step_size_is_flow_matching_only_at_the_finest_level():
    d = torch.tensor([1 / 128, 1 / 64, 1 / 8, 1.0])
    assert teacher_step_size(d, num_step_levels=7).tolist() == [0.0, 1 / 64, 1 / 8, 1.0]
    assert teacher_step_size(d, num_step_levels=6).tolist() == [0.0, 0.0, 1 / 8, 1.0]
