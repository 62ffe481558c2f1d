"""What an AGA training step costs next to a plain flow-matching step, for both ways of handing the
AGA direction to LeRobot's backward (`--policy.aga_gradient_mode`).

Each configuration trains the same msci network on the same random batches, the way lerobot-train
does (forward, backward, clip, AdamW step), and times whole steps after a warm-up.

    python benchmarks/aga_step_cost.py            # the full measurement, writes benchmarks/results/aga_step_cost/
    python benchmarks/aga_step_cost.py --smoke    # seconds; what the test suite runs

The target we hold ourselves to: an AGA step costs at most 2.5x a plain flow-matching step.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import torch
from msci_bench.results import bar_chart, command_line, header_lines, write_results
from msci_bench.stats import percentile
from msci_bench.tiny_policy import DEFAULT_NETWORK, TINY_NETWORK, msci_policy
from tqdm import tqdm

from lerobot_policy_msci import MsciPolicy

RESULTS = Path(__file__).parent / "results"
TARGET_RATIO = 2.5

# Name -> MsciConfig overrides. All three build the same consistency targets; they differ only in
# how the two losses' gradients are combined.
METHODS = {
    "sum of losses (no AGA)": {"use_aga": False},
    "AGA, surrogate backward": {"use_aga": True, "aga_gradient_mode": "surrogate"},
    "AGA, reweighted-loss backward": {"use_aga": True, "aga_gradient_mode": "reweighted_loss"},
}


def make_policy(network: dict, image: bool, overrides: dict) -> MsciPolicy:
    inputs = {"observation.state": (9,), **({"observation.images.cam": (3, 96, 96)} if image else {})}
    return msci_policy(inputs, 9, network, aga_n_start=0, consistency_schedule="4", **overrides).train()


def make_batch(policy: MsciPolicy, batch_size: int, generator: torch.Generator) -> dict:
    cfg = policy.config
    batch = {
        "observation.state": torch.randn(batch_size, cfg.n_obs_steps, 9, generator=generator),
        "action": torch.randn(batch_size, cfg.horizon, 9, generator=generator),
    }
    if "observation.images.cam" in cfg.input_features:
        batch["observation.images.cam"] = torch.rand(
            batch_size, cfg.n_obs_steps, 3, 96, 96, generator=generator
        )
    return batch


def time_steps(policy: MsciPolicy, batch_size: int, warmup: int, steps: int) -> list[float]:
    optimizer = torch.optim.AdamW(policy.get_optim_params(), lr=1e-4)
    generator = torch.Generator().manual_seed(0)
    times = []
    for i in range(warmup + steps):
        batch = make_batch(policy, batch_size, generator)
        start = time.perf_counter()
        loss, _ = policy.forward(batch)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(policy.parameters(), 10.0)
        optimizer.step()
        optimizer.zero_grad()
        if i >= warmup:
            times.append(time.perf_counter() - start)
    return times


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--smoke", action="store_true", help="a tiny run that finishes in seconds")
    parser.add_argument("--steps", type=int, default=30)
    parser.add_argument("--warmup", type=int, default=5)
    parser.add_argument("--batch-size", type=int, default=64)
    parser.add_argument("--image", action="store_true", help="add a 96x96 camera (ResNet-18 encoder)")
    parser.add_argument(
        "--out", type=Path, default=None, help="results file (markdown); JSON and PNG beside it"
    )
    args = parser.parse_args(argv)

    network = DEFAULT_NETWORK
    if args.smoke:
        args.steps, args.warmup, args.batch_size = 2, 1, 8
        network = TINY_NETWORK
    name = "aga_step_cost" + ("_image" if args.image else "") + ("_smoke" if args.smoke else "")
    out = args.out or RESULTS / "aga_step_cost" / f"{name}.md"

    torch.manual_seed(0)
    raw = {}
    for method, overrides in tqdm(METHODS.items(), desc="methods"):
        policy = make_policy(network, args.image, overrides)
        raw[method] = time_steps(policy, args.batch_size, args.warmup, args.steps)
    n_params = sum(p.numel() for p in policy.parameters())

    baseline = statistics.median(raw["sum of losses (no AGA)"])
    rows = []
    for method, times in raw.items():
        median = statistics.median(times)
        p95 = percentile(times, 0.95)
        rows.append((method, median * 1000, p95 * 1000, median / baseline))
    worst_aga = max(r[3] for r in rows if r[0].startswith("AGA"))
    verdict = "met" if worst_aga <= TARGET_RATIO else "MISSED"

    command = command_line(__file__, argv)
    lines = header_lines(
        "AGA training-step cost",
        args.smoke,
        command,
        [
            f"budget: {args.warmup} warm-up + {args.steps} timed steps per method, batch {args.batch_size}, "
            f"{'state + 96x96 camera' if args.image else 'state only'}, consistency k = 4, {n_params:,} parameters",
        ],
    ) + [
        "| method | median step (ms) | p95 step (ms) | x sum of losses |",
        "|---|---|---|---|",
        *[f"| {m} | {med:.1f} | {p95:.1f} | {ratio:.2f} |" for m, med, p95, ratio in rows],
        "",
        f"Target: an AGA step costs at most {TARGET_RATIO}x a plain step. Worst AGA ratio {worst_aga:.2f}: {verdict}.",
        "",
        "The baseline already includes the k Euler steps that build the consistency targets; the AGA rows add",
        "the two per-loss gradient passes. Raw step times are in the JSON file beside this one.",
    ]
    write_results(out, lines, {"command": command, "raw_step_seconds": raw})
    bar_chart(
        {m: med for m, med, _, _ in rows},
        None,
        "median training step (ms)",
        f"msci training step, batch {args.batch_size}, CPU",
        out.with_suffix(".png"),
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
