"""Replanning and smoothing at inference: one trained checkpoint per seed, scored under several settings.

    python benchmarks/inference_settings.py --variant demo --seeds 0 1 2 --step 2800 --work-dir /tmp/msci_work/lc
    python benchmarks/inference_settings.py --smoke      # a minute or two; what the test suite runs

The checkpoints are those of `benchmarks/learning_curve.py` (same --work-dir, trained first with it), on the task
its demos were recorded for (one-subtask Kitchen, the four-subtask chain or PushT). Each is scored by lerobot-eval
under every setting on the same evaluation seed (--eval-seed + training seed), so the settings see the same start
states: a paired comparison that needs no training. The settings are lerobot-eval overrides of the checkpoint's
config; "as_trained" is the checkpoint's own and reuses the learning curve's evaluation on that seed. Writes
`<out>.md`, `<out>.json` and a PNG bar chart.
"""

from __future__ import annotations

import argparse
import json
import statistics
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace
from pathlib import Path

import learning_curve
from msci_bench.results import bar_chart, command_line, header_lines, write_results
from msci_bench.stats import one_sided_fisher_p, one_sided_sign_p
from msci_bench.tasks import (
    KITCHEN_SUBTASKS,
    MEAN_METRICS,
    TASKS,
    episode_successes,
    pusht_max_coverage,
    task_metrics,
)
from tqdm import tqdm

RESULTS = Path(__file__).parent / "results" / "inference_settings"
SETTINGS = {
    "as_trained": ((), "the checkpoint's own settings"),
    "chunk8": (("--policy.n_action_steps=8",), "8 actions of each chunk"),
    "chunk4": (("--policy.n_action_steps=4",), "4 actions of each chunk"),
    "chunk2": (("--policy.n_action_steps=2",), "2 actions of each chunk"),
    "chunk1": (("--policy.n_action_steps=1",), "a new chunk every step, its first action"),
    "ensemble": (
        ("--policy.n_action_steps=1", "--policy.temporal_ensemble_coeff=0.01"),
        "a new chunk every step, ACT's temporal ensembling (coefficient 0.01)",
    ),
    "nfe2": (("--policy.num_inference_steps=2",), "2 Euler steps of size 1/2 instead of msci's one step"),
    "nfe4": (("--policy.num_inference_steps=4",), "4 Euler steps of size 1/4 instead of msci's one step"),
}


def evaluation_budget(work: Path, smoke: bool, eval_episodes: int) -> learning_curve.Budget:
    """The learning curve's evaluation budget for the task and action mode the work dir's demos were recorded
    with, so that "as_trained" reuses its scores."""
    demos = learning_curve.recorded_demo_settings(work)
    if demos is None:
        raise SystemExit(
            f"{work} holds no demos (demos.json): train its checkpoints with benchmarks/learning_curve.py"
        )
    base = (
        learning_curve.SMOKE
        if smoke
        else learning_curve.Budget(0, 0, 0, 0, eval_episodes, min(10, eval_episodes), 0)
    )
    budget = replace(
        base,
        action_mode=demos["action_mode"],
        task=learning_curve.curve_task(demos["task"], demos["num_subtasks"]),
        **({"observation_size": demos["observation_size"]} if "observation_size" in demos else {}),
    )
    return budget if smoke else replace(budget, episode_length=TASKS[budget.task].episode_length)


def one_sided_p(metric: str, setting: list[dict], as_trained: list[dict]) -> str:
    """Whether a setting scores higher or lower than as_trained beyond luck: Fisher's exact test on the episodes
    that succeed (the env's success is the headline: all of Kitchen's subtasks), or for a mean over episodes a sign
    test over the episodes paired by start state."""
    if metric in MEAN_METRICS:
        pairs = [
            (a, b)
            for s, t in zip(setting, as_trained, strict=True)
            for a, b in zip(pusht_max_coverage(s), pusht_max_coverage(t), strict=True)
        ]
        wins, losses = sum(a > b for a, b in pairs), sum(a < b for a, b in pairs)
        better = wins >= losses
        p = one_sided_sign_p(wins, losses) if better else one_sided_sign_p(losses, wins)
        return f"{p:.2g} ({'higher' if better else 'lower'}; {wins} / {losses} episodes)"
    outcomes, base_outcomes = (
        [success for info in infos for success in episode_successes(info)] for infos in (setting, as_trained)
    )
    successes, episodes = sum(outcomes), len(outcomes)
    base_successes, base_episodes = sum(base_outcomes), len(base_outcomes)
    better = successes >= base_successes * episodes / base_episodes
    p = (
        one_sided_fisher_p(successes, episodes, base_successes, base_episodes)
        if better
        else one_sided_fisher_p(base_successes, base_episodes, successes, episodes)
    )
    return f"{p:.2g} ({'higher' if better else 'lower'})"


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
        "--eval-seed",
        type=int,
        default=learning_curve.DEFAULT_EVAL_SEED,
        help="evaluation seed base; + the training seed",
    )
    parser.add_argument("--threads", type=int, default=1, help="torch threads of each evaluation")
    parser.add_argument("--eval-jobs", type=int, default=2, help="evaluations run at once")
    parser.add_argument("--work-dir", type=Path, default=Path("outputs/learning_curve"))
    parser.add_argument(
        "--out", type=Path, help="results file (default: results/inference_settings/<task>.md)"
    )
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
        args.step = learning_curve.SMOKE.steps
    budget = evaluation_budget(args.work_dir, args.smoke, args.eval_episodes)
    task, metric = budget.task, budget.metric
    out = args.out or RESULTS / f"{task}.md"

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
            out_dir = (
                args.work_dir
                / learning_curve.eval_folder(args.eval_seed)
                / label
                / f"seed{seed}"
                / f"{args.step:06d}"
            )
            jobs.append((setting, seed, checkpoint / "pretrained_model", out_dir))

    def evaluate_job(job):
        setting, seed, policy, out_dir = job
        learning_curve.evaluate(
            policy, out_dir, args.eval_seed + seed, budget, args.threads, SETTINGS[setting][0]
        )
        return json.loads((out_dir / "eval_info.json").read_text())

    with ThreadPoolExecutor(args.eval_jobs) as pool:
        eval_infos = list(tqdm(pool.map(evaluate_job, jobs), total=len(jobs), desc="lerobot-eval"))
    by_setting: dict[str, dict[int, dict]] = {}
    for (setting, seed, _, _), eval_info in zip(jobs, eval_infos, strict=True):
        by_setting.setdefault(setting, {})[seed] = eval_info

    command = command_line(__file__, argv)
    title = TASKS[task].title
    _, base_name = learning_curve.base_settings(task)
    lines = header_lines(
        f"Inference settings: {title}, {metric} of the same checkpoints",
        args.smoke,
        command,
        [
            f"checkpoints: `{args.variant}` of benchmarks/learning_curve.py (lerobot-train arguments against the "
            f"base settings ({base_name}): `{learning_curve.VARIANTS[args.variant].arguments}`), step {args.step}, "
            f"training seeds {args.seeds}",
            f"evaluation: {budget.eval_episodes} episodes of {budget.episode_length} steps per checkpoint and setting, "
            f"lerobot-eval --seed {args.eval_seed} + training seed"
            + (
                f", actions {budget.action_mode} (the demos' mode)" if budget.task in KITCHEN_SUBTASKS else ""
            ),
            "one-sided p against as_trained: "
            + (
                "a sign test over the episodes, paired by start state (wins / losses)"
                if metric in MEAN_METRICS
                else f"Fisher's exact test on the episodes that reach {metric}"
            ),
        ],
    )
    base = by_setting.get("as_trained")
    lines += [
        f"| setting | lerobot-eval arguments | {metric} per seed | {metric} mean | all metrics (mean over seeds) "
        "| one-sided p vs as_trained |",
        "|---|---|---|---|---|---|",
    ]
    means, errors, raw = {}, {}, {}
    for setting, per_seed in by_setting.items():
        metrics = [task_metrics(task, per_seed[seed]) for seed in args.seeds]
        headline = [m[metric] for m in metrics]
        all_means = {name: statistics.fmean(m[name] for m in metrics) for name in metrics[0]}
        p_value = "—"
        if base is not None and setting != "as_trained":
            infos = [per_seed[seed] for seed in args.seeds]
            p_value = one_sided_p(metric, infos, [base[seed] for seed in args.seeds])
        args_text = " ".join(SETTINGS[setting][0]) or "(none)"
        lines.append(
            f"| {setting} | `{args_text}` | {' / '.join(f'{v:.3f}' for v in headline)} | "
            f"{statistics.fmean(headline):.3f} | {', '.join(f'{k} {v:.3f}' for k, v in all_means.items())} "
            f"| {p_value} |"
        )
        std = statistics.pstdev(headline) if len(headline) > 1 else 0.0
        means[setting], errors[setting] = statistics.fmean(headline), (std, std)
        raw[setting] = {
            "args": list(SETTINGS[setting][0]),
            "description": SETTINGS[setting][1],
            "per_seed": {
                str(seed): {"episodes": len(episode_successes(per_seed[seed])), **m}
                for seed, m in zip(args.seeds, metrics, strict=True)
            },
        }
    lines += ["", *[f"- {name}: {SETTINGS[name][1]}" for name in by_setting]]
    png = out.with_suffix(".png")
    out.parent.mkdir(parents=True, exist_ok=True)
    bar_chart(
        means,
        errors,
        f"{metric} (mean over seeds, ± std)",
        f"{title[0].upper()}{title[1:]}: inference settings",
        png,
        ylim=(0, 1),
    )
    lines += ["", f"Plot: `{png.name}`."]
    write_results(
        out,
        lines,
        {"task": task, "variant": args.variant, "step": args.step, "seeds": args.seeds, "settings": raw},
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
