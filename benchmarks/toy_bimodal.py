"""One-step quality on a toy bimodal task: msci against its own ablations.

Every action chunk is +0.8 or −0.8 (a coin flip, independent of the observation), so a policy that
averages the two modes fails. A sample counts as a hit when every action of the chunk is within 0.2
of a mode. The distribution metric is the Wasserstein-1 distance between the samples' chunk means and
the target's two modes at their weights: 0 when both modes are kept, 1/2 each; 0.8 for a policy that
keeps only one mode or lands between them. Plain flow matching sampled in one step lands between the
modes; the shortcut models should not. This isolates the generative part of the method from any
environment. The loss of the last tenth of training against the tenth before shows whether it plateaued.

    python benchmarks/toy_bimodal.py             # 5 seeds x 3000 steps, writes benchmarks/results/toy_bimodal/
    python benchmarks/toy_bimodal.py --smoke     # seconds; what the test suite runs

Each finished (method, seed) run is kept as JSON in --work-dir, so an interrupted run resumes where it stopped. A
kept run is reused only if its policy settings, defaults included, are what the method resolves to now.
"""

from __future__ import annotations

import argparse
import json
import re
import statistics
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import draccus
import torch
from msci_bench.results import command_line, header_lines, line_chart, write_results
from msci_bench.runs import NOT_COMPARED
from msci_bench.stats import mean_std
from msci_bench.tiny_policy import PAPER_TRAINING, msci_config
from tqdm import tqdm

from lerobot_policy_msci import MsciConfig, MsciPolicy

RESULTS = Path(__file__).parent / "results"
MODE = 0.8
TOLERANCE = 0.2
NFES = (1, 2, 10)

# Name -> MsciConfig overrides: the paper's method and its ablations (L_MC summed over j, as the paper writes it).
METHODS = {
    "msci (AGA, k 4-8-2)": PAPER_TRAINING,
    "msci without AGA (k 4-8-2)": {**PAPER_TRAINING, "use_aga": False},
    "shortcut (k 2, no AGA)": {"use_aga": False, "consistency_schedule": "2"},
    "flow matching": {"use_aga": False, "training_objective": "flow_matching"},
}


def make_config(steps: int, overrides: dict) -> MsciConfig:
    return msci_config(
        {"observation.state": (2,)},
        1,
        n_obs_steps=1,
        horizon=4,
        n_action_steps=4,
        drop_n_last_frames=0,
        codebook_size=256,
        aga_n_start=min(500, steps // 4),
        consistency_schedule_steps=steps,
        **overrides,
    )


def toy_batch(batch_size: int) -> dict:
    sign = torch.randint(0, 2, (batch_size, 1, 1)).float() * 2 - 1
    actions = (MODE * sign).expand(batch_size, 4, 1) + 0.02 * torch.randn(batch_size, 4, 1)
    return {"observation.state": torch.randn(batch_size, 1, 2), "action": actions}


def two_mode_w1(chunk_means: torch.Tensor) -> float:
    """Wasserstein-1 distance between the 1-D sample ``chunk_means`` and the target: -MODE and +MODE with
    weight 1/2 each (its quantile function is -MODE below 1/2, +MODE above)."""
    n = chunk_means.numel()
    levels = (torch.arange(n, dtype=torch.float64) + 0.5) / n
    target = torch.where(levels < 0.5, -MODE, MODE)
    return (chunk_means.flatten().double().sort().values - target).abs().mean().item()


def policy_settings(steps: int, overrides: dict) -> dict:
    """The method's policy config as JSON, defaults included (what decides whether a kept run is reused)."""
    encoded = draccus.encode(make_config(steps, overrides))
    # Through JSON, as a kept run's settings come back (tuples as lists).
    return json.loads(json.dumps({key: value for key, value in encoded.items() if key not in NOT_COMPARED}))


def train_and_score(overrides: dict, seed: int, steps: int, batch_size: int, n_samples: int) -> dict:
    torch.manual_seed(seed)
    policy = MsciPolicy(make_config(steps, overrides)).train()
    optimizer = torch.optim.AdamW(policy.get_optim_params(), lr=1e-3)
    losses = []
    start = time.perf_counter()
    for _ in range(steps):
        loss, info = policy.forward(toy_batch(batch_size))
        losses.append(info["loss_fm"])
        loss.backward()
        torch.nn.utils.clip_grad_norm_(policy.parameters(), 10.0)
        optimizer.step()
        optimizer.zero_grad()
    train_s = time.perf_counter() - start
    policy.eval()
    scores = {}
    for nfe in NFES:
        policy.config.num_inference_steps = nfe
        actions = policy.predict_action_chunk({"observation.state": torch.randn(n_samples, 1, 2)})
        hit = ((actions.abs() - MODE).abs() < TOLERANCE).all(dim=(1, 2)).float().mean().item()
        chunk_means = actions.mean(dim=(1, 2))
        positive = (chunk_means > 0).float().mean().item()
        scores[nfe] = {"hit_rate": hit, "positive_fraction": positive, "w1": two_mode_w1(chunk_means)}
    tenth = max(1, steps // 10)
    return {
        "train_s": train_s,
        "scores": scores,
        "loss_fm_last_tenth": statistics.fmean(losses[-tenth:]),
        "loss_fm_tenth_before": statistics.fmean(losses[-2 * tenth : -tenth] or losses),
    }


def run_path(work: Path, method: str, seed: int, steps: int, batch_size: int, n_samples: int) -> Path:
    slug = re.sub(r"[^a-z0-9]+", "_", method.lower()).strip("_")
    return work / f"{slug}_steps{steps}_batch{batch_size}_samples{n_samples}_seed{seed}.json"


def cached_run(work: Path, method: str, seed: int, steps: int, batch_size: int, n_samples: int) -> dict:
    """``train_and_score`` once per (method, seed, budget): a finished run is read back from ``work``. One torch
    thread, so that --jobs processes share the cores without oversubscribing them."""
    path = run_path(work, method, seed, steps, batch_size, n_samples)
    settings = policy_settings(steps, METHODS[method])
    if not path.exists() or json.loads(path.read_text()).get("settings") != settings:
        torch.set_num_threads(1)
        run = {"settings": settings, **train_and_score(METHODS[method], seed, steps, batch_size, n_samples)}
        partial = path.with_suffix(".partial")
        partial.write_text(json.dumps(run))
        partial.replace(path)  # atomic: a run cut off while written is never read back
    run = json.loads(path.read_text())
    del run["settings"]  # the results file names the methods' overrides, not every field
    run["scores"] = {int(nfe): score for nfe, score in run["scores"].items()}  # JSON keys are strings
    return run


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--smoke", action="store_true", help="a tiny run that finishes in seconds")
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--batch-size", type=int, default=64)
    parser.add_argument("--samples", type=int, default=500)
    parser.add_argument("--jobs", type=int, default=1, help="runs at a time, one process and one thread each")
    parser.add_argument(
        "--work-dir", type=Path, default=Path("outputs/toy_bimodal"), help="finished runs, for resuming"
    )
    parser.add_argument(
        "--out", type=Path, default=None, help="results file (markdown); JSON and PNG beside it"
    )
    args = parser.parse_args(argv)
    if args.smoke:
        args.steps, args.seeds, args.batch_size, args.samples = 4, 1, 8, 16
    out = args.out or RESULTS / "toy_bimodal" / ("toy_bimodal" + ("_smoke" if args.smoke else "") + ".md")

    work = args.work_dir / ("smoke" if args.smoke else "full")
    work.mkdir(parents=True, exist_ok=True)
    jobs = [(m, s) for m in METHODS for s in range(args.seeds)]
    with ProcessPoolExecutor(args.jobs) as pool:
        futures = [
            pool.submit(cached_run, work, m, s, args.steps, args.batch_size, args.samples) for m, s in jobs
        ]
        runs = [f.result() for f in tqdm(futures, desc="train + score")]
    raw = {}
    for (method, _), run in zip(jobs, runs, strict=True):
        raw.setdefault(method, []).append(run)

    def over_seeds(runs: list[dict], value) -> tuple[float, float]:
        return mean_std([value(r) for r in runs])

    w1 = {
        m: {n: over_seeds(runs, lambda r, n=n: r["scores"][n]["w1"]) for n in NFES} for m, runs in raw.items()
    }
    hit = {
        m: {n: over_seeds(runs, lambda r, n=n: r["scores"][n]["hit_rate"]) for n in NFES}
        for m, runs in raw.items()
    }
    command = command_line(__file__, argv)
    header = (
        "| method | "
        + " | ".join(f"W1 to both modes, {n} NFE" for n in NFES)
        + " | "
        + " | ".join(f"hit rate, {n} NFE" for n in NFES)
        + " | loss_fm, last tenth (tenth before) | train s / seed |"
    )
    lines = header_lines(
        "Toy bimodal chunks: one-step quality",
        args.smoke,
        command,
        [
            f"budget: {args.steps} AdamW steps (lr 1e-3, batch {args.batch_size}) per seed, {args.seeds} seeds, "
            f"{args.samples} samples scored per NFE; a tiny UDiT1d (hidden 32), state-only observation",
            f"task: every chunk is all +{MODE} or all -{MODE}; a hit is a chunk within {TOLERANCE} of a mode; W1 is "
            f"the Wasserstein-1 distance of the chunk means to ±{MODE} at 1/2 each (0 best; {MODE}: one mode, or "
            "between them)",
        ],
    ) + [
        header,
        "|---|" + "---|" * (2 * len(NFES) + 2),
        *[
            f"| {m} | "
            + " | ".join(f"{w1[m][n][0]:.3f} ± {w1[m][n][1]:.3f}" for n in NFES)
            + " | "
            + " | ".join(f"{hit[m][n][0]:.3f} ± {hit[m][n][1]:.3f}" for n in NFES)
            + f" | {statistics.fmean(r['loss_fm_last_tenth'] for r in runs):.4f}"
            f" ({statistics.fmean(r['loss_fm_tenth_before'] for r in runs):.4f})"
            + f" | {statistics.fmean(r['train_s'] for r in runs):.0f} |"
            for m, runs in raw.items()
        ],
        "",
        "Mean ± std over seeds. Per-seed numbers, including the fraction of positive chunks (0.5 = both modes",
        "kept), are in the JSON file beside this one; the plot (W1 against NFE) is the PNG beside it.",
    ]
    write_results(out, lines, {"command": command, "runs": raw})
    line_chart(
        {m: (NFES, [by[n][0] for n in NFES], [by[n][1] for n in NFES]) for m, by in w1.items()},
        "NFE (sampling steps)",
        f"W1 of chunk means to ±{MODE} at 1/2 each (0 best)",
        "Toy bimodal chunks: one-step quality",
        out.with_suffix(".png"),
        log_x=True,
        ylim=(0, 1),
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
