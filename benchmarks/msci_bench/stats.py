"""Statistics of benchmark runs, and the project's claims (targets) judged from a side-by-side run's numbers."""

from __future__ import annotations

import math
import statistics
from collections.abc import Sequence

import numpy as np

from msci_bench.overrides import policy_config
from msci_bench.suites import MSCI_SIZE, Method
from msci_bench.tasks import MEAN_METRICS

# The one-sided p below which a difference in a success rate is read as more than episode-to-episode luck.
SIGNIFICANCE = 0.05


def one_sided_fisher_p(successes_a: int, episodes_a: int, successes_b: int, episodes_b: int) -> float:
    """Fisher's exact test, one-sided: if a and b had the same success rate, the chance that a would get
    ``successes_a`` or more of the two's pooled successes (the hypergeometric upper tail). Small p: a's rate
    is higher than b's beyond what episode-to-episode luck explains."""
    for name, successes, episodes in (("a", successes_a, episodes_a), ("b", successes_b, episodes_b)):
        if not 0 <= successes <= episodes:
            raise ValueError(f"successes_{name} must be in [0, episodes_{name}={episodes}], got {successes}")
    pooled = successes_a + successes_b
    tail = range(successes_a, min(episodes_a, pooled) + 1)
    return sum(math.comb(episodes_a, k) * math.comb(episodes_b, pooled - k) for k in tail) / math.comb(
        episodes_a + episodes_b, pooled
    )


def one_sided_sign_p(wins: int, losses: int) -> float:
    """The paired sign test, one-sided: if a and b were alike, the chance that a would come out ahead in ``wins``
    or more of the ``wins + losses`` pairs that differ (ties dropped). Small p: a is better beyond luck. For a
    mean over episodes (PushT's coverage) scored on the same start states."""
    if wins < 0 or losses < 0:
        raise ValueError(f"wins and losses must be counts (>= 0), got {wins} and {losses}")
    pairs = wins + losses
    return sum(math.comb(pairs, k) for k in range(wins, pairs + 1)) / 2**pairs


def theil_sen_slope(x: Sequence[float], y: Sequence[float]) -> float | None:
    """The Theil-Sen slope of y on x: the median of the slopes between all pairs of points whose x differ
    (robust to outliers: a flung box lands metres away); None when no two x differ."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    i, j = np.triu_indices(len(x), k=1)
    apart = x[i] != x[j]
    if not apart.any():
        return None
    return float(np.median((y[j] - y[i])[apart] / (x[j] - x[i])[apart]))


def percentile(values: list[float], q: float) -> float:
    """The smallest value with at least a share ``q`` of the values at or below it."""
    ordered = sorted(values)
    return ordered[max(0, math.ceil(q * len(ordered)) - 1)]


def mean_p95(values: list[float]) -> dict:
    """The mean, the 95th percentile and the count (NaN statistics for no values)."""
    if not values:
        return {"mean": float("nan"), "p95": float("nan"), "n": 0}
    return {"mean": statistics.fmean(values), "p95": percentile(values, 0.95), "n": len(values)}


def mean_std(values: list[float]) -> tuple[float, float]:
    """The mean and the sample standard deviation (0 for a single value)."""
    return statistics.fmean(values), (statistics.stdev(values) if len(values) > 1 else 0.0)


def fmt(values: list[float]) -> str:
    mean, std = mean_std(values)
    return f"{mean:.3f} ± {std:.3f}" if len(values) > 1 else f"{mean:.3f}"


def trains_with_aga(train_args: tuple[str, ...]) -> bool:
    """Whether `lerobot-train` with these msci arguments trains with AGA."""
    return policy_config((*MSCI_SIZE, *train_args)).use_aga


def target_lines(
    methods: dict[str, Method],
    trained: dict,
    evaluated: dict,
    latencies: dict,
    seeds: list[int],
    metric_names: list[str],
    extra_train_args: tuple[str, ...] = (),
) -> list[str]:
    """The project's targets (issue 4), each reported as met or missed from this run's numbers, for every msci
    objective in the suite (the methods named msci*: `make demo`'s objective stands in for msci in the
    baselines suite). Success targets are checked on every metric of the task; one where both sides are 0
    everywhere shows nothing; each success rate's line gives its episodes pooled over the seeds and the
    one-sided Fisher p of the difference. "Touch helps" claims a gain, so it is met only beyond noise (p <
    SIGNIFICANCE). The AGA step cost is checked only for methods that train with AGA, with the invocation's
    ``extra_train_args`` (`--train-arg`, which come last) applied."""

    def has(name: str, label: str) -> bool:
        return name in methods and any(v.label == label for v in methods[name].variants)

    def scores(name: str, label: str) -> dict[str, float]:
        return {m: statistics.fmean(evaluated[(name, label, s)][m] for s in seeds) for m in metric_names}

    def counts(name: str, label: str, metric: str) -> tuple[int, int]:
        """The metric's successes and episodes, pooled over the seeds."""
        runs = [evaluated[(name, label, s)] for s in seeds]
        return round(sum(r[metric] * r["n_episodes"] for r in runs)), sum(r["n_episodes"] for r in runs)

    def compare(
        text: str, a: tuple[str, str], b: tuple[str, str], margin: float, superiority: bool = False
    ) -> tuple[str, str]:
        """a's scores against b's on every metric. A non-inferiority claim (a >= b - margin) is judged on the
        means; a superiority claim (a > b) is met only where every success rate is higher with one-sided
        Fisher p < SIGNIFICANCE on the pooled episodes, and missed only where b's is higher by that test."""
        a_scores, b_scores = scores(*a), scores(*b)
        p_higher, p_lower, values = {}, {}, []
        for m in metric_names:
            value = f"{m} {a_scores[m]:.3f} vs {b_scores[m]:.3f}"
            if m not in MEAN_METRICS:
                (a_hits, a_n), (b_hits, b_n) = counts(*a, m), counts(*b, m)
                p_higher[m] = one_sided_fisher_p(a_hits, a_n, b_hits, b_n)
                p_lower[m] = one_sided_fisher_p(b_hits, b_n, a_hits, a_n)
                value += f" ({a_hits}/{a_n} vs {b_hits}/{b_n} episodes, one-sided Fisher p {p_higher[m]:.2g})"
            values.append(value)
        line = f"{text}: {', '.join(values)}"
        if not any(a_scores.values()) and not any(b_scores.values()):
            return "not shown (both 0 on every metric)", line
        if not superiority:
            return (
                "met" if all(a_scores[m] >= b_scores[m] - margin for m in metric_names) else "**missed**"
            ), line
        if p_higher and all(p < SIGNIFICANCE for p in p_higher.values()):
            return "met", line
        if any(p < SIGNIFICANCE for p in p_lower.values()):
            return "**missed**", line
        return f"not shown (within noise: p >= {SIGNIFICANCE} on a success rate)", line

    def median_chunk(name: str, label: str) -> float:
        return statistics.median(latencies[(name, label)]["chunk_ms"])

    def mean_update_s(name: str) -> float:
        return statistics.fmean(trained[(name, s)]["update_s"] for s in seeds)

    checks = []
    for msci in (name for name in methods if name.startswith("msci") and has(name, "1 NFE")):
        if has("shortcut", "1 NFE"):
            checks.append(
                compare(f"{msci} 1 NFE >= Shortcut 1 NFE", (msci, "1 NFE"), ("shortcut", "1 NFE"), 0.0)
            )
        if has("diffusion", "DDPM 100"):
            checks.append(
                compare(
                    f"{msci} 1 NFE within 2 points of diffusion DDPM 100",
                    (msci, "1 NFE"),
                    ("diffusion", "DDPM 100"),
                    0.02,
                )
            )
            ratio = median_chunk("diffusion", "DDPM 100") / median_chunk(msci, "1 NFE")
            checks.append(
                (
                    "met" if ratio >= 30 else "**missed**",
                    f"{msci} chunk latency >= 30x lower than diffusion DDPM 100: {ratio:.0f}x",
                )
            )
        if "flow_matching" in methods and trains_with_aga((*methods[msci].train_args, *extra_train_args)):
            ratio = mean_update_s(msci) / mean_update_s("flow_matching")
            checks.append(
                (
                    "met" if ratio <= 2.5 else "**missed**",
                    f"{msci}: an AGA training step <= 2.5x a plain flow-matching step: {ratio:.2f}x",
                )
            )
    if has("vision_tactile", "1 NFE") and has("vision_only", "1 NFE"):
        checks.append(
            compare(
                "touch helps: vision + tactile > vision only",
                ("vision_tactile", "1 NFE"),
                ("vision_only", "1 NFE"),
                0.0,
                superiority=True,
            )
        )
    if not checks:
        return []
    return ["## Targets", "", *[f"- {verdict}: {text}" for verdict, text in checks], ""]
