"""AGA math (Algorithm 2, Appendices A and B) and its torch module."""

import math

import pytest
import torch
from torch import nn

from lerobot_policy_msci.aga import (
    C_MAX,
    C_MIN,
    AdaptiveGradientAllocation,
    aga_alpha,
    c_satisfies_constraint,
    gradient_products,
    pcgrad_weights,
    rescale_to_mean_gradient,
    update_c,
)


def _random_pair(gen, dim=50):
    g1 = (
        torch.randn(dim, generator=gen, dtype=torch.float64)
        * torch.rand((), generator=gen, dtype=torch.float64)
        * 5
    )
    g2 = (
        torch.randn(dim, generator=gen, dtype=torch.float64)
        * torch.rand((), generator=gen, dtype=torch.float64)
        * 5
    )
    # Mix in a shared component so that both positive and negative cosines are common.
    shared = torch.randn(dim, generator=gen, dtype=torch.float64)
    s = float(torch.randn((), generator=gen))
    return g1 + s * shared, g2 + shared


def test_alpha_satisfies_projection_rule_where_constraint_holds():
    gen = torch.Generator().manual_seed(0)
    held = failed = 0
    for _ in range(2000):
        g1, g2 = _random_pair(gen)
        c = float(torch.empty(()).uniform_(C_MIN, C_MAX, generator=gen))
        a, b = g1.norm().item(), g2.norm().item()
        delta = (g1 @ g2).item() / (a * b)
        if c_satisfies_constraint(c, a, b, delta):
            held += 1
            alpha1 = aga_alpha(c, a, b, delta)
            assert 0.0 < alpha1 < 1.0
            g = alpha1 * g1 + (1 - alpha1) * g2
            u1, u2 = g1 / a, g2 / b
            assert c * (g @ u1).item() == pytest.approx((g @ u2).item(), rel=1e-9, abs=1e-9)
        else:
            failed += 1
    assert held > 100 and failed > 100, (held, failed)


def test_constraint_is_exactly_alpha_in_open_unit_interval():
    """Equation delta_c, case by case, agrees with 0 < α1 < 1 (and reduces to δ < c)."""
    gen = torch.Generator().manual_seed(1)
    for _ in range(5000):
        c = float(torch.empty(()).uniform_(C_MIN, C_MAX, generator=gen))
        a = float(torch.empty(()).uniform_(1e-3, 10, generator=gen))
        b = float(torch.empty(()).uniform_(1e-3, 10, generator=gen))
        delta = float(torch.empty(()).uniform_(-0.999, 0.999, generator=gen))
        alpha1 = aga_alpha(c, a, b, delta)
        in_range = 0.0 < alpha1 < 1.0
        assert c_satisfies_constraint(c, a, b, delta) == in_range == (delta < c)


def test_constraint_case_a_equals_b_delta():
    # A = Bδ with δ > 0: the paper's middle case, c > max(δ, A/B).
    assert c_satisfies_constraint(0.9, 0.5, 1.0, 0.5)
    assert not c_satisfies_constraint(0.4, 0.5, 1.0, 0.5)


def test_pcgrad_removes_conflicting_component():
    g1 = torch.tensor([1.0, 0.0], dtype=torch.float64)
    g2 = torch.tensor([-1.0, 1.0], dtype=torch.float64)
    g1_sq, g2_sq, dot = (g1 @ g1).item(), (g2 @ g2).item(), (g1 @ g2).item()
    w1, w2 = pcgrad_weights(g1_sq, g2_sq, dot)
    g1_proj = g1 - dot / g2_sq * g2
    g2_proj = g2 - dot / g1_sq * g1
    assert g1_proj @ g2 == pytest.approx(0.0, abs=1e-12)
    assert g2_proj @ g1 == pytest.approx(0.0, abs=1e-12)
    torch.testing.assert_close(w1 * g1 + w2 * g2, 0.5 * (g1_proj + g2_proj))


def test_pcgrad_leaves_agreeing_gradients_alone():
    assert pcgrad_weights(1.0, 2.0, 0.5) == (0.5, 0.5)


def test_update_c_follows_descent_rates_and_stays_in_range():
    # L_MC descends more slowly than L_FM (v2 > v1): c grows, towards the consistency direction.
    assert update_c(0.5, 0.9, 0.99, 1.0, 1.0, gamma=1.0, beta=0.5) > 0.5
    assert update_c(0.5, 0.99, 0.9, 1.0, 1.0, gamma=1.0, beta=0.5) < 0.5
    assert update_c(1.0, 0.1, 10.0, 1.0, 1.0, gamma=5.0, beta=0.0) == C_MAX
    assert update_c(0.02, 10.0, 0.1, 1.0, 1.0, gamma=5.0, beta=0.0) == C_MIN
    # c_new = c·exp(γ(v2/v1 − 1)), then the moving average.
    expected = 0.9 * 0.5 + 0.1 * 0.5 * math.exp(0.3 * ((0.8 / 1.0) / (0.5 / 1.0) - 1))
    assert update_c(0.5, 0.5, 0.8, 1.0, 1.0, gamma=0.3, beta=0.9) == pytest.approx(expected)


def test_update_c_survives_extreme_descent_rates():
    # L_MC rising from 1e-16 to 1e-3 while L_FM falls: c saturates instead of overflowing.
    assert update_c(0.5, 0.9, 1e-3, 1.0, 1e-16, gamma=0.5, beta=0.9) == C_MAX
    assert update_c(0.5, 0.9, 1e-16, 1.0, 1e-3, gamma=0.5, beta=0.9) == pytest.approx(
        0.9 * 0.5 + 0.1 * 0.5 * math.exp(-0.5)
    )
    assert update_c(0.5, 1e-30, 1.0, 1.0, 1.0, gamma=0.5, beta=0.0) == C_MAX


def test_decide_branches_and_state():
    aga = AdaptiveGradientAllocation(c_init=1.0, gamma=0.5, beta=0.9, n_start=2)
    first = aga.decide(1.0, 0.5, 4.0, 1.0, -1.0)
    assert first.branch == "pcgrad"
    assert (first.weight_fm, first.weight_mc) == pcgrad_weights(4.0, 1.0, -1.0)
    aga.decide(0.9, 0.45, 4.0, 1.0, 1.0)
    third = aga.decide(0.8, 0.44, 4.0, 1.0, 1.0)
    assert third.branch == "closed_form"
    assert int(aga.step) == 3
    assert float(aga.last_loss_fm) == 0.8 and float(aga.last_loss_mc) == 0.44
    # L_MC fell more slowly than L_FM, so c rose from its 1.0 start... and was clamped to 1.
    assert float(aga.c) == C_MAX


def test_fallback_when_constraint_fails():
    aga = AdaptiveGradientAllocation(c_init=0.1, n_start=0)
    # cos = 0.9 > c = 0.1 violates δ < c.
    decision = aga.decide(1.0, 1.0, 1.0, 1.0, 0.9)
    assert decision.branch == "fallback" and (decision.weight_fm, decision.weight_mc) == (0.5, 0.5)


@pytest.mark.parametrize(
    "bad",
    [
        (float("nan"), 1.0, 1.0, 1.0, 0.0),
        (1.0, 1.0, float("inf"), 1.0, 0.0),
        (1.0, float("nan"), 1.0, 1.0, 0.0),
    ],
)
def test_non_finite_inputs_do_not_touch_state(bad):
    aga = AdaptiveGradientAllocation(c_init=0.7, n_start=0)
    aga.decide(1.0, 1.0, 1.0, 1.0, 0.0)
    before = {k: v.clone() for k, v in aga.state_dict().items()}
    decision = aga.decide(*bad)
    assert decision.branch == "skipped" and (decision.weight_fm, decision.weight_mc) == (0.5, 0.5)
    for k, v in aga.state_dict().items():
        assert torch.equal(v, before[k]), k


def test_zero_gradient_norms_give_finite_weights():
    aga = AdaptiveGradientAllocation(n_start=0)
    for args in [(1.0, 0.0, 1.0, 0.0, 0.0), (1.0, 1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0, 0.0)]:
        d = aga.decide(*args)
        assert math.isfinite(d.weight_fm) and math.isfinite(d.weight_mc) and math.isfinite(d.cos)
        assert math.isfinite(float(aga.c))
    aga_pc = AdaptiveGradientAllocation(n_start=10)
    d = aga_pc.decide(1.0, 0.0, 1.0, 0.0, 0.0)
    assert (d.weight_fm, d.weight_mc) == (0.5, 0.5)


def _two_losses():
    torch.manual_seed(0)
    net = nn.Sequential(nn.Linear(3, 8), nn.Tanh(), nn.Linear(8, 2))
    x = torch.randn(16, 3)
    out = net(x)
    return net, (out[:, 0] ** 2).mean(), ((out[:, 1] - 1) ** 2).mean()


@pytest.mark.parametrize("mode", ["surrogate", "reweighted_loss"])
@pytest.mark.parametrize("n_start", [0, 100])
def test_backward_reproduces_the_aga_direction(mode, n_start):
    net, l1, l2 = _two_losses()
    params = list(net.parameters())
    g1 = torch.autograd.grad(l1, params, retain_graph=True)
    g2 = torch.autograd.grad(l2, params, retain_graph=True)
    aga = AdaptiveGradientAllocation(c_init=0.9, n_start=n_start, gradient_mode=mode)
    loss, stats = aga(l1, l2, params)
    loss.backward()
    if n_start > 0:
        # PCGrad: α1 = α2 = 0.5 on the projected gradients.
        assert (stats["alpha1"], stats["alpha2"]) == (0.5, 0.5) and stats["aga_pcgrad"] == 1.0
        w1, w2 = pcgrad_weights(*gradient_products(g1, g2))
    else:
        w1, w2 = stats["alpha1"], stats["alpha2"]
    for p, a, b in zip(params, g1, g2, strict=True):
        torch.testing.assert_close(p.grad, w1 * a + w2 * b, atol=1e-6, rtol=1e-5)
    # The logged value is L_FM + L_MC in both modes.
    assert loss.item() == pytest.approx(l1.item() + l2.item(), rel=1e-5)
    assert set(stats) >= {"alpha1", "alpha2", "aga_c", "grad_cos", "grad_norm_fm", "grad_norm_mc"}
    assert all(isinstance(v, float) for v in stats.values())


def test_no_grad_skips_gradient_work_and_keeps_state():
    net, l1, l2 = _two_losses()
    aga = AdaptiveGradientAllocation()
    with torch.no_grad():
        loss, stats = aga(l1.detach(), l2.detach(), list(net.parameters()))
    assert stats == {} and int(aga.step) == 0
    assert loss.item() == pytest.approx(l1.item() + l2.item())


def test_gradient_products_match_flat_vectors():
    gen = torch.Generator().manual_seed(3)
    g1 = [torch.randn(3, 4, generator=gen), torch.randn(5, generator=gen)]
    g2 = [torch.randn(3, 4, generator=gen), torch.randn(5, generator=gen)]
    f1, f2 = torch.cat([g.flatten() for g in g1]).double(), torch.cat([g.flatten() for g in g2]).double()
    got = gradient_products(g1, g2)
    assert got == pytest.approx(((f1 @ f1).item(), (f2 @ f2).item(), (f1 @ f2).item()))


def test_state_is_in_the_state_dict():
    keys = set(AdaptiveGradientAllocation().state_dict())
    assert keys == {"c", "last_loss_fm", "last_loss_mc", "step"}


def test_rejects_unknown_gradient_mode():
    with pytest.raises(ValueError, match="gradient_mode"):
        AdaptiveGradientAllocation(gradient_mode="bogus")


def test_keep_gradient_scale_matches_the_mean_gradient_norm_and_keeps_the_direction():
    g1_sq, g2_sq, dot = 100.0, 0.01, 0.2  # |g_FM| = 10 >> |g_MC| = 0.1, cos = 0.2
    plain = AdaptiveGradientAllocation(c_init=1.0, n_start=0).decide(1.0, 1.0, g1_sq, g2_sq, dot)
    kept = AdaptiveGradientAllocation(c_init=1.0, n_start=0, keep_gradient_scale=True).decide(
        1.0, 1.0, g1_sq, g2_sq, dot
    )
    assert plain.branch == kept.branch == "closed_form"

    def norm_sq(w1, w2):
        return w1 * w1 * g1_sq + w2 * w2 * g2_sq + 2 * w1 * w2 * dot

    # As written, the update shrinks to the scale of the small gradient; rescaled, it has the mean's norm.
    assert math.sqrt(norm_sq(plain.weight_fm, plain.weight_mc)) < 0.3
    assert norm_sq(kept.weight_fm, kept.weight_mc) == pytest.approx(norm_sq(0.5, 0.5))
    assert kept.weight_fm / kept.weight_mc == pytest.approx(plain.weight_fm / plain.weight_mc)
    assert kept.alpha == pytest.approx(plain.alpha)
    assert rescale_to_mean_gradient(0.3, 0.7, 0.0, 0.0, 0.0) == (0.3, 0.7)
