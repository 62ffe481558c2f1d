"""side_by_side.py's report: the success and latency table with the project's targets, the training cost and
the methods, as markdown with the raw numbers as JSON beside it, and PNG plots."""

from __future__ import annotations

import statistics
from pathlib import Path

from msci_bench.results import bar_chart, header_lines, line_chart, write_results
from msci_bench.runs import Budget, episode_length, record_args
from msci_bench.stats import fmt, mean_std, percentile, target_lines
from msci_bench.suites import DIFFUSION_SIZE, MSCI_SIZE, Method
from msci_bench.tasks import TASKS


def write_report(
    out: Path,
    command: str,
    args,
    methods: dict[str, Method],
    budget: Budget,
    trained: dict,
    evaluated: dict,
    latencies: dict,
    elapsed: float,
) -> None:
    """side_by_side.py's results (``args``: its parsed arguments): the success and latency table with the
    targets, the training cost and the methods in ``out``, the raw numbers beside it, and the plots: the
    headline metric against NFE and per variant, and the latency per variant."""
    task = TASKS[args.task]
    metric_names = list(next(iter(evaluated.values())).keys() - {"eval_s", "n_episodes", "command"})
    metric_names.sort()
    seeds = args.seeds
    plot_names = {
        kind: f"{out.with_suffix('').name}_{kind}.png" for kind in ("success_vs_nfe", "success", "latency")
    }

    rows = []
    for name, method in methods.items():
        for variant in method.variants:
            lat = latencies[(name, variant.label)]
            cells = [fmt([evaluated[(name, variant.label, s)][m] for s in seeds]) for m in metric_names]
            rows.append(
                f"| {name} | {variant.label} | "
                + " | ".join(cells)
                + f" | {statistics.median(lat['chunk_ms']):.1f} | {percentile(lat['chunk_ms'], 0.95):.1f}"
                f" | {lat['amortised_ms']:.2f} |"
            )
    train_rows = []
    for name in methods:
        runs = [trained[(name, s)] for s in seeds]
        params = latencies[(name, methods[name].variants[0].label)]["parameters"]
        train_rows.append(
            f"| {name} | {params:,} | {statistics.fmean(r['update_s'] for r in runs) * 1000:.0f}"
            f" | {statistics.fmean(r['samples_per_s'] for r in runs):.0f}"
            f" | {statistics.fmean(r['train_s'] for r in runs) / 60:.1f}"
            f" | {max(r['peak_rss_mib'] for r in runs):,} |"
        )
    targets = target_lines(
        methods, trained, evaluated, latencies, seeds, metric_names, budget.extra_train_args
    )
    changed_runs = [
        f"- {name} seed {seed}: " + "; ".join(result["differences"])
        for (name, seed), result in trained.items()
        if result["differences"]
    ]
    changed_section = (
        [
            "## Reused runs whose settings differ from this invocation's",
            "",
            "Trained by an earlier invocation and reused with `--reuse-changed`; their numbers are of "
            "the settings they ran with:",
            "",
            *changed_runs,
            "",
        ]
        if changed_runs
        else []
    )
    lines = header_lines(
        f"Side by side on {args.task} ({args.suite})",
        args.smoke,
        command,
        [
            f"budget: {budget.steps} training steps at batch {budget.batch_size} (lr {budget.lr}, warm-up {budget.warmup})"
            + (
                f", extra training arguments `{' '.join(budget.extra_train_args)}`"
                if budget.extra_train_args
                else ""
            )
            + ","
            f" seeds {seeds}, {budget.eval_episodes} evaluation episodes of {episode_length(args.task, budget)} steps per"
            " seed and"
            f" variant, {budget.latency_chunks} timed chunks per variant; trainings and evaluations {args.jobs} at a"
            f" time with 1 thread each, on {budget.device} ({budget.num_workers} data-loader workers per training)",
            f"demos: `msci-record-demos {' '.join(record_args(args.task, budget))} --episodes {budget.demo_episodes}`"
            " (successes kept)",
            f"wall time of this invocation: {elapsed / 60:.1f} min; finished runs of earlier invocations in the work dir"
            f" are reused. Recorded process time: training {sum(r['train_s'] for r in trained.values()) / 60:.0f} min,"
            f" evaluation {sum(r['eval_s'] for r in evaluated.values()) / 60:.0f} min (jobs ran {args.jobs} at a time)",
            f"msci-family size: `{' '.join(MSCI_SIZE)}`; diffusion size: `{' '.join(DIFFUSION_SIZE)}`",
        ],
    ) + [
        "## Success and latency",
        "",
        "Mean ± std over the training seeds. Latency: `select_action` on the seed-0 checkpoint, batch 1, one",
        "thread, random observations of the policy's input shapes; a new chunk every `n_action_steps` calls.",
        "",
        "| method | variant | "
        + " | ".join(metric_names)
        + " | new chunk median (ms) | new chunk p95 (ms) | amortised per step (ms) |",
        "|---|---|" + "---|" * (len(metric_names) + 3),
        *rows,
        "",
        *targets,
        "## Training cost",
        "",
        "| method | parameters | update (ms / step) | samples / s | train time (min) | peak RSS (MiB) |",
        "|---|---|---|---|---|---|",
        *train_rows,
        "",
        "## Methods",
        "",
        *[
            f"- **{name}**: {m.description}. Extra training arguments: `{' '.join(m.train_args) or '(none)'}`"
            for name, m in methods.items()
        ],
        "",
        f"Plots: `{plot_names['success_vs_nfe']}`, `{plot_names['success']}`, `{plot_names['latency']}`.",
        "",
        *changed_section,
    ]
    raw = {
        "command": command,
        "budget": budget.__dict__,
        "train": {f"{n}/seed{s}": r for (n, s), r in trained.items()},
        "eval": {f"{n}/{v}/seed{s}": r for (n, v, s), r in evaluated.items()},
        "latency": {f"{n}/{v}": r for (n, v), r in latencies.items()},
    }
    write_results(out, lines, raw)

    # The headline metric's mean and std over the seeds, per (method, variant label).
    scores = {
        (n, v.label): mean_std([evaluated[(n, v.label, s)][task.headline] for s in seeds])
        for n, m in methods.items()
        for v in m.variants
    }
    series = {}
    for name, method in methods.items():
        for curve in dict.fromkeys(v.curve for v in method.variants):
            variants = sorted((v for v in method.variants if v.curve == curve), key=lambda v: v.nfe)
            series[f"{name} {curve}".strip()] = (
                [v.nfe for v in variants],
                [scores[(name, v.label)][0] for v in variants],
                [scores[(name, v.label)][1] for v in variants],
            )
    line_chart(
        series,
        "network evaluations per chunk (NFE)",
        task.headline,
        f"{args.task}: {task.headline} vs NFE",
        out.with_name(plot_names["success_vs_nfe"]),
        log_x=True,
        ylim=(-0.05, 1.05),
    )
    # Many one-NFE rows (the ablations) crowd the NFE axis at 1; one bar per variant shows them apart.
    bar_chart(
        {f"{n} {v}": mean for (n, v), (mean, _) in scores.items()},
        {f"{n} {v}": (std, std) for (n, v), (_, std) in scores.items()},
        f"{task.headline}, mean ± std over {len(seeds)} training seed(s)",
        f"{args.task}: {task.headline} per variant",
        out.with_name(plot_names["success"]),
        ylim=(0.0, 1.05),
    )
    labels = {
        f"{n} {v}": latencies[(n, v)] for n, m in methods.items() for v in [x.label for x in m.variants]
    }
    bar_chart(
        {k: statistics.median(v["chunk_ms"]) for k, v in labels.items()},
        {
            k: (0.0, percentile(v["chunk_ms"], 0.95) - statistics.median(v["chunk_ms"]))
            for k, v in labels.items()
        },
        "new chunk latency (ms)",
        f"select_action on {args.task}, batch 1, CPU: median, bar to p95",
        out.with_name(plot_names["latency"]),
        log_y=True,
    )
