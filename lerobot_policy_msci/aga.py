"""Adaptive Gradient Allocation (AGA), Algorithm 2 of the MSCI paper.

AGA combines the gradients of two losses, g1 = ∇L_FM (flow matching) and g2 = ∇L_MC
(multi-step consistency), into one update direction g = α1·g1 + α2·g2.

* For the first ``n_start`` steps it uses PCGrad: each gradient drops its component that
  conflicts with the other, and the two projected gradients are averaged.
* After that, α1 comes from the closed form of Appendix A, which makes the composite
  gradient satisfy c·(g·u1) = g·u2, with c adapted from the two losses' descent rates
  (equations new_c and update_c). Where the constraint of equation delta_c fails, the
  weights fall back to 0.5 / 0.5.

Everything the rule needs from the gradients is three scalars, |g1|², |g2|² and g1·g2, so
the scalar functions here take those. That keeps them cheap, testable without a model, and
easy to all-reduce across processes. Note that both PCGrad's averaged projection and the
closed form are linear combinations w1·g1 + w2·g2, so any training loop that calls
``backward`` on one loss can reproduce the AGA step exactly (see ``AdaptiveGradientAllocation``).

The module is plain torch and knows nothing of LeRobot.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import torch
from torch import Tensor, nn

from .distributed import average_across_processes

# The paper restricts c to [0.01, 1] so that the flow-matching loss, on which the consistency
# loss depends, always dominates the composite direction (Appendix B).
C_MIN = 0.01
C_MAX = 1.0
# Bound on γ(v2/v1 − 1) in the exponent. A loss that rises from near zero (L_MC starts at exactly 0
# with a zero-initialised output layer) gives huge rates; past this bound c saturates at its clamp
# anyway, so the bound changes no result and keeps exp() finite.
MAX_EXPONENT = 20.0

GRADIENT_MODES = ("surrogate", "reweighted_loss")


def pcgrad_weights(g1_sq: float, g2_sq: float, g1_dot_g2: float) -> tuple[float, float]:
    """Weights (w1, w2) such that w1·g1 + w2·g2 = ½(PCGrad(g1) + PCGrad(g2)).

    PCGrad projects g1 onto the normal plane of g2 (and vice versa) only when they conflict
    (g1·g2 < 0): g1' = g1 − (g1·g2 / |g2|²)·g2. The average of the two projected gradients is
    therefore still a linear combination of g1 and g2.
    """
    if g1_dot_g2 >= 0.0 or g1_sq <= 0.0 or g2_sq <= 0.0:
        return 0.5, 0.5
    w1 = 0.5 * (1.0 - g1_dot_g2 / g1_sq)
    w2 = 0.5 * (1.0 - g1_dot_g2 / g2_sq)
    return w1, w2


def c_satisfies_constraint(c: float, norm_fm: float, norm_mc: float, cos_delta: float) -> bool:
    """Equation delta_c of the paper: the values of c for which α1 ∈ (0, 1).

    A = |g1|, B = |g2| and δ = cos(g1, g2). Written case by case as in the paper; for c in
    (0, 1] every case reduces to δ < c, which the tests check.
    """
    a, b, d = norm_fm, norm_mc, cos_delta
    if d <= 0.0:
        return c > 0.0
    if a < b * d:
        return d < c < (a * d - b) / (a - b * d)
    if a == b * d:
        return c > max(d, a / b)
    return c > max(d, (a * d - b) / (a - b * d))


def aga_alpha(c: float, norm_fm: float, norm_mc: float, cos_delta: float) -> float:
    """Closed form of Appendix A: α1 = B(1 − cδ) / (A(c − δ) + B(1 − cδ))."""
    a, b, d = norm_fm, norm_mc, cos_delta
    numerator = b * (1.0 - c * d)
    return numerator / (a * (c - d) + numerator)


def rescale_to_mean_gradient(
    w1: float, w2: float, g1_sq: float, g2_sq: float, g1_dot_g2: float
) -> tuple[float, float]:
    """Scale (w1, w2) so that |w1·g1 + w2·g2| = |½(g1 + g2)|, keeping the direction.

    The closed form makes α1 ≈ B/(A + B) when |g_FM| = A ≫ |g_MC| = B, so the update shrinks to about
    2B. Adam's second-moment estimate, built on the PCGrad phase's larger gradients, then takes about
    1/(1 − β2) steps to catch up, and training all but stops meanwhile. Matching the scale of the plain
    average (the PCGrad phase's scale) leaves the paper's direction and removes that stall.
    """
    composite_sq = w1 * w1 * g1_sq + w2 * w2 * g2_sq + 2.0 * w1 * w2 * g1_dot_g2
    mean_sq = 0.25 * (g1_sq + g2_sq + 2.0 * g1_dot_g2)
    if composite_sq <= 0.0 or mean_sq <= 0.0:
        return w1, w2
    scale = math.sqrt(mean_sq / composite_sq)
    return w1 * scale, w2 * scale


def update_c(
    c: float,
    loss_fm: float,
    loss_mc: float,
    last_loss_fm: float,
    last_loss_mc: float,
    gamma: float,
    beta: float,
) -> float:
    """Equations new_c and update_c: c grows when L_MC descends more slowly than L_FM.

    v_i = L_i / L_i_last; c_new = c·exp(γ(v2/v1 − 1)); c ← βc + (1 − β)c_new, clamped to the
    paper's interval [0.01, 1].
    """
    rate_fm = loss_fm / last_loss_fm
    rate_mc = loss_mc / last_loss_mc
    exponent = min(max(gamma * (rate_mc / rate_fm - 1.0), -MAX_EXPONENT), MAX_EXPONENT)
    c_new = c * math.exp(exponent)
    return min(max(beta * c + (1.0 - beta) * c_new, C_MIN), C_MAX)


@dataclass
class AgaDecision:
    """The outcome of one AGA step.

    ``weight_fm`` and ``weight_mc`` multiply the raw gradients g1 and g2. They equal α1 and α2, or a
    multiple of them with ``keep_gradient_scale``, except during PCGrad, where Algorithm 2 applies
    α1 = α2 = 0.5 to the projected gradients; the raw-gradient coefficients are then large when one
    gradient is nearly zero, so ``alpha`` keeps the paper's 0.5 / 0.5 for logging.
    """

    weight_fm: float
    weight_mc: float
    branch: str  # "pcgrad", "closed_form", "fallback" or "skipped"
    cos: float
    norm_fm: float
    norm_mc: float

    @property
    def alpha(self) -> tuple[float, float]:
        if self.branch == "pcgrad":
            return 0.5, 0.5
        # The weights may have been rescaled (keep_gradient_scale); α1 + α2 = 1 in the paper.
        total = self.weight_fm + self.weight_mc
        return self.weight_fm / total, self.weight_mc / total


class AdaptiveGradientAllocation(nn.Module):
    """Stateful AGA. Its state (c, last losses, step counter) lives in buffers, so it is saved
    with the model's state dict and survives a resumed run.

    Usage in any torch loop::

        loss, stats = aga(loss_fm, loss_mc, params)
        loss.backward()   # the parameters' .grad is now α1·g1 + α2·g2
        optimizer.step()
    """

    def __init__(
        self,
        c_init: float = 1.0,
        gamma: float = 0.5,
        beta: float = 0.9,
        n_start: int = 500,
        gradient_mode: str = "surrogate",
        keep_gradient_scale: bool = False,
    ):
        super().__init__()
        if gradient_mode not in GRADIENT_MODES:
            raise ValueError(f"gradient_mode must be one of {GRADIENT_MODES}, got {gradient_mode!r}")
        self.gamma = gamma
        self.beta = beta
        self.n_start = n_start
        self.gradient_mode = gradient_mode
        self.keep_gradient_scale = keep_gradient_scale
        self.register_buffer("c", torch.tensor(float(c_init), dtype=torch.float64))
        # 0 marks "no previous loss yet": losses are non-negative and a zero loss is never stored.
        self.register_buffer("last_loss_fm", torch.tensor(0.0, dtype=torch.float64))
        self.register_buffer("last_loss_mc", torch.tensor(0.0, dtype=torch.float64))
        self.register_buffer("step", torch.tensor(0, dtype=torch.int64))

    def decide(
        self, loss_fm: float, loss_mc: float, g1_sq: float, g2_sq: float, g1_dot_g2: float
    ) -> AgaDecision:
        """Advance the state by one step and return the weights for this step.

        Non-finite inputs leave the state untouched and return 0.5 / 0.5 ("skipped").
        """
        norm_fm, norm_mc = math.sqrt(max(g1_sq, 0.0)), math.sqrt(max(g2_sq, 0.0))
        inputs = (loss_fm, loss_mc, g1_sq, g2_sq, g1_dot_g2)
        if not all(math.isfinite(x) for x in inputs):
            return AgaDecision(0.5, 0.5, "skipped", float("nan"), norm_fm, norm_mc)
        cos = g1_dot_g2 / (norm_fm * norm_mc) if norm_fm > 0 and norm_mc > 0 else 0.0
        cos = min(max(cos, -1.0), 1.0)

        step = int(self.step)
        last_fm, last_mc = float(self.last_loss_fm), float(self.last_loss_mc)
        if step < self.n_start:
            w1, w2 = pcgrad_weights(g1_sq, g2_sq, g1_dot_g2)
            branch = "pcgrad"
        else:
            if last_fm > 0 and last_mc > 0 and loss_fm > 0 and loss_mc > 0:
                self.c.fill_(
                    update_c(float(self.c), loss_fm, loss_mc, last_fm, last_mc, self.gamma, self.beta)
                )
            c = float(self.c)
            if norm_fm > 0 and norm_mc > 0 and c_satisfies_constraint(c, norm_fm, norm_mc, cos):
                w1 = aga_alpha(c, norm_fm, norm_mc, cos)
                w2 = 1.0 - w1
                if self.keep_gradient_scale:
                    w1, w2 = rescale_to_mean_gradient(w1, w2, g1_sq, g2_sq, g1_dot_g2)
                branch = "closed_form"
            else:
                w1, w2 = 0.5, 0.5
                branch = "fallback"

        if loss_fm > 0:
            self.last_loss_fm.fill_(loss_fm)
        if loss_mc > 0:
            self.last_loss_mc.fill_(loss_mc)
        self.step += 1
        return AgaDecision(w1, w2, branch, cos, norm_fm, norm_mc)

    def forward(
        self, loss_fm: Tensor, loss_mc: Tensor, params: Sequence[nn.Parameter]
    ) -> tuple[Tensor, dict]:
        """Return a loss whose backward gives α1·g1 + α2·g2 and whose value is L_FM + L_MC, and the AGA
        metrics as floats.

        Without gradients (an eval pass under ``torch.no_grad``) nothing is computed and the
        state is not advanced: the plain sum is returned.
        """
        if not torch.is_grad_enabled() or not (loss_fm.requires_grad and loss_mc.requires_grad):
            return loss_fm + loss_mc, {}
        params = [p for p in params if p.requires_grad]
        keep_graph = self.gradient_mode == "reweighted_loss"
        g1 = _grads(loss_fm, params, retain_graph=True)
        g2 = _grads(loss_mc, params, retain_graph=keep_graph)
        # Under data parallelism each process sees part of the batch; AGA must act on the gradients of
        # the whole batch, as DDP's averaged backward does, or α would differ between processes.
        g1, g2, losses = average_across_processes(g1, g2, torch.stack([loss_fm.detach(), loss_mc.detach()]))
        g1_sq, g2_sq, g1_dot_g2 = gradient_products(g1, g2)
        decision = self.decide(losses[0].item(), losses[1].item(), g1_sq, g2_sq, g1_dot_g2)

        # The loss's value is L_FM + L_MC in both modes, so that the logged loss curve means the same
        # thing whatever the weights; only its gradient carries the AGA direction.
        loss_sum = (loss_fm + loss_mc).detach()
        if keep_graph:
            # lerobot-train's backward runs a third pass through the graph.
            weighted = decision.weight_fm * loss_fm + decision.weight_mc * loss_mc
        else:
            # Σ p·g has gradient g w.r.t. p, so this backward costs almost nothing.
            combined = [decision.weight_fm * a + decision.weight_mc * b for a, b in zip(g1, g2, strict=True)]
            weighted = sum((p * g).sum() for p, g in zip(params, combined, strict=True))
        loss = weighted - weighted.detach() + loss_sum
        stats = {
            "alpha1": decision.alpha[0],
            "alpha2": decision.alpha[1],
            "aga_c": float(self.c),
            "grad_cos": decision.cos,
            "grad_norm_fm": decision.norm_fm,
            "grad_norm_mc": decision.norm_mc,
            "aga_pcgrad": float(decision.branch == "pcgrad"),
            "aga_fallback": float(decision.branch in ("fallback", "skipped")),
        }
        return loss, stats


def _grads(loss: Tensor, params: Sequence[nn.Parameter], retain_graph: bool) -> list[Tensor]:
    grads = torch.autograd.grad(loss, params, retain_graph=retain_graph, allow_unused=True)
    return [torch.zeros_like(p) if g is None else g.detach() for p, g in zip(params, grads, strict=True)]


def gradient_products(g1: Iterable[Tensor], g2: Iterable[Tensor]) -> tuple[float, float, float]:
    """|g1|², |g2|² and g1·g2 over lists of per-parameter gradients, accumulated in float64."""
    pairs = [(a.double(), b.double()) for a, b in zip(g1, g2, strict=True)]
    if not pairs:
        return 0.0, 0.0, 0.0
    # One stacked reduction and a single device-to-host copy, not one per parameter.
    products = torch.stack(
        [torch.stack([(a * a).sum(), (b * b).sum(), (a * b).sum()]) for a, b in pairs]
    ).sum(0)
    g1_sq, g2_sq, dot = products.tolist()
    return g1_sq, g2_sq, dot
