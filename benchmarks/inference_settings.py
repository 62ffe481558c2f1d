"""Replanning and smoothing at inference: one trained checkpoint per seed, scored under several settings.

    python benchmarks/inference_settings.py --variant demo --seeds 0 1 2 --step 2800 --work-dir /tmp/msci_work/lc
    python benchmarks/inference_settings.py --smoke      # a minute or two; what the test suite runs

The checkpoints are those of `benchmarks/learning_curve.py` (same --work-dir, trained first with it). Each is
scored by lerobot-eval under every setting on the same evaluation seed (200,000 + training seed, never used
to choose settings), so the settings see the same start states: a paired comparison that needs no training.
The settings are lerobot-eval overrides of the checkpoint's config; "as_trained" is the checkpoint's own and
reuses the learning curve's evaluation. Writes `<out>.md`, `<out>.json` and a PNG bar chart.
"""

from __future__ import annotations

import argparse
import statistics
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace
from pathlib import Path

import learning_curve
from msci_bench.results import bar_chart, command_line, header_lines, write_results
from msci_bench.stats import one_sided_fisher_p
from tqdm import tqdm

OUT = Path(__file__).parent / "results" / "inference_settings" / "kitchen_one_subtask.md"
SETTINGS = {
    "as_trained": ((), "the checkpoint's own settings"),
    "chunk8": (("--policy.n_action_steps=8",), "8 actions of each chunk"),
    "chunk2": (("--policy.n_action_steps=2",), "2 actions of each chunk"),
    "chunk1": (("--policy.n_action_steps=1",), "a new chunk every step, its first action"),
    "ensemble": (
        ("--policy.n_action_steps=1", "--policy.temporal_ensemble_coeff=0.01"),
        "a new chunk every step, ACT's temporal ensembling (coefficient 0.01)",
    ),
    "nfe2": (("--policy.num_inference_steps=2",), "2 Euler steps of size 1/2 instead of msci's one step"),
    "nfe4": (("--policy.num_inference_steps=4",), "4 Euler steps of size 1/4 instead of msci's one step"),
}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--variant", default="demo", choices=sorted(learning_curve.VARIANTS))
    parser.add_argument("--seeds", nargs="+", type=int, default=[0])
    parser.add_argument("--step", type=int, default=2800, help="the checkpoint (training step) to score")
    parser.add_argument("--settings", nargs="+", default=list(SETTINGS), choices=list(SETTINGS))
    parser.add_argument("--eval-episodes", type=int, default=50)
    parser.add_argument(
        "--eval-seed", type=int, default=200_000, help="evaluation seed base; + the training seed"
    )
    parser.add_argument("--threads", type=int, default=1, help="torch threads of each evaluation")
    parser.add_argument("--eval-jobs", type=int, default=2, help="evaluations run at once")
    parser.add_argument("--work-dir", type=Path, default=Path("outputs/learning_curve"))
    parser.add_argument("--out", type=Path, default=OUT)
    parser.add_argument("--smoke", action="store_true")
    args = parser.parse_args(argv)
    if args.smoke:
        learning_curve.main(
            [
                "--smoke",
                "--train-only",
                "--variants",
                args.variant,
                "--seeds",
                *map(str, args.seeds),
                "--work-dir",
                str(args.work_dir),
            ]
        )
        budget, args.step = learning_curve.SMOKE, learning_curve.SMOKE.steps
    else:
        budget = learning_curve.Budget(
            args.step, args.step, 64, 80, args.eval_episodes, min(10, args.eval_episodes), 1
        )
    budget = replace(budget, action_mode=learning_curve.demos_action_mode(args.work_dir))

    jobs = []
    for seed in args.seeds:
        checkpoint = (
            args.work_dir / "train" / args.variant / f"seed{seed}" / "checkpoints" / f"{args.step:06d}"
        )
        if not learning_curve.is_complete_checkpoint(checkpoint):
            raise SystemExit(
                f"{checkpoint} is not a complete checkpoint: train it with benchmarks/learning_curve.py"
            )
        for setting in args.settings:
            label = args.variant if setting == "as_trained" else f"{args.variant}_{setting}"
            out_dir = args.work_dir / "eval" / label / f"seed{seed}" / f"{args.step:06d}"
            jobs.append((setting, seed, checkpoint / "pretrained_model", out_dir))

    def evaluate_job(job):
        setting, seed, policy, out_dir = job
        return learning_curve.evaluate(
            policy, out_dir, args.eval_seed + seed, budget, args.threads, SETTINGS[setting][0]
        )

    with ThreadPoolExecutor(args.eval_jobs) as pool:
        results = list(tqdm(pool.map(evaluate_job, jobs), total=len(jobs), desc="lerobot-eval"))
    by_setting: dict[str, dict[int, dict]] = {}
    for (setting, seed, _, _), result in zip(jobs, results, strict=True):
        by_setting.setdefault(setting, {})[seed] = result

    command = command_line(__file__, argv)
    lines = header_lines(
        "Inference settings: one-subtask Kitchen, p1 of the same checkpoints",
        args.smoke,
        command,
        [
            f"checkpoints: `{args.variant}` of benchmarks/learning_curve.py (lerobot-train arguments against make "
            f"demo's: `{learning_curve.VARIANTS[args.variant].arguments}`), step {args.step}, "
            f"training seeds {args.seeds}",
            f"evaluation: {budget.eval_episodes} episodes of {budget.episode_length} steps per checkpoint and setting, "
            f"lerobot-eval --seed {args.eval_seed} + training seed, actions {budget.action_mode} (the demos' mode)",
        ],
    )
    base = by_setting.get("as_trained")
    lines += [
        "| setting | lerobot-eval arguments | p1 per seed | p1 mean | successes | one-sided p vs as_trained |",
        "|---|---|---|---|---|---|",
    ]
    means, errors, raw = {}, {}, {}
    for setting, per_seed in by_setting.items():
        p1 = [per_seed[seed]["p1"] for seed in args.seeds]
        successes = sum(per_seed[seed]["successes"] for seed in args.seeds)
        episodes = sum(per_seed[seed]["episodes"] for seed in args.seeds)
        p_value = "—"
        if base is not None and setting != "as_trained":
            base_successes = sum(base[seed]["successes"] for seed in args.seeds)
            base_episodes = sum(base[seed]["episodes"] for seed in args.seeds)
            better = successes >= base_successes * episodes / base_episodes
            p = (
                one_sided_fisher_p(successes, episodes, base_successes, base_episodes)
                if better
                else one_sided_fisher_p(base_successes, base_episodes, successes, episodes)
            )
            p_value = f"{p:.3f} ({'higher' if better else 'lower'})"
        args_text = " ".join(SETTINGS[setting][0]) or "(none)"
        lines.append(
            f"| {setting} | `{args_text}` | {' / '.join(f'{v:.2f}' for v in p1)} | "
            f"{statistics.fmean(p1):.2f} | {successes}/{episodes} | {p_value} |"
        )
        std = statistics.pstdev(p1) if len(p1) > 1 else 0.0
        means[setting], errors[setting] = statistics.fmean(p1), (std, std)
        raw[setting] = {
            "args": list(SETTINGS[setting][0]),
            "description": SETTINGS[setting][1],
            "per_seed": {str(seed): per_seed[seed] for seed in args.seeds},
        }
    lines += ["", *[f"- {name}: {SETTINGS[name][1]}" for name in by_setting]]
    png = args.out.with_suffix(".png")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    bar_chart(
        means,
        errors,
        "p1 (mean over seeds, ± std)",
        "One-subtask Kitchen: inference settings",
        png,
        ylim=(0, 1),
    )
    lines += ["", f"Plot: `{png.name}`."]
    write_results(
        args.out, lines, {"variant": args.variant, "step": args.step, "seeds": args.seeds, "settings": raw}
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
