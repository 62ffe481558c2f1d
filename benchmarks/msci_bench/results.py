"""Writing benchmark results: a markdown file with the machine, command, budget and date, the raw numbers as JSON
beside it, and PNG plots."""

from __future__ import annotations

import argparse
import json
import os
import platform
import shlex
import sys
from collections.abc import Mapping, Sequence
from datetime import UTC, datetime
from pathlib import Path

import torch


def command_line(script: str, argv: Sequence[str] | None) -> str:
    """How the benchmark ``script`` (its ``__file__``) was run, quoted so that it pastes into a shell: with
    ``argv``, or the process's own arguments when None."""
    args = sys.argv[1:] if argv is None else list(argv)
    return f"python benchmarks/{Path(script).name} {shlex.join(args)}".rstrip()


def header_lines(title: str, smoke: bool, command: str, budget: list[str]) -> list[str]:
    """The title and the facts every results file states."""
    return [
        f"# {title}{' (smoke run: not a measurement)' if smoke else ''}",
        "",
        f"- date: {datetime.now(UTC).isoformat(timespec='seconds')}",
        f"- machine: {platform.platform()}, {platform.processor() or platform.machine()}, "
        f"{os.cpu_count()} CPU cores, {torch.get_num_threads()} torch threads in the runner's own process (a "
        f"subprocess's are in the budget), torch {torch.__version__}, "
        f"{'CUDA ' + torch.cuda.get_device_name() if torch.cuda.is_available() else 'CPU only'}",
        f"- command: `{command.strip()}`",
        *[f"- {line}" for line in budget],
        "",
    ]


def add_earlier_results_argument(parser: argparse.ArgumentParser, same: str) -> None:
    """--earlier-results: a runner's own results JSON files standing in for runs whose work dir is gone, taken
    when they were made the ``same`` way."""
    parser.add_argument(
        "--earlier-results",
        nargs="+",
        type=Path,
        default=[],
        help="results JSON files of this script that stand in for runs the work dir does not hold (their "
        f"checkpoints gone), {same}: such a run is taken, neither trained nor run again, from the first file "
        "that has it",
    )


def earlier_results_line(paths: Sequence[Path], seeds: Mapping[str, Sequence[int]]) -> list[str]:
    """The header line naming the runs that earlier results files stood in for (``seeds``: per method or
    variant); none when they stood in for nothing."""
    if not seeds:
        return []
    runs = "; ".join(f"{name} seed(s) {', '.join(map(str, by_seed))}" for name, by_seed in seeds.items())
    files = ", ".join(f"`{path}`" for path in paths)
    return [
        f"earlier results (runs the work dir does not hold, as recorded there; the first of {files} that has a run gives it): {runs}"
    ]


def write_results(out: Path, lines: list[str], raw: dict) -> None:
    """The markdown to ``out`` (``.md`` added when it has another suffix or none) and ``raw`` to the JSON file
    beside it; prints the markdown."""
    if out.suffix != ".md":
        out = out.with_name(out.name + ".md")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(lines) + "\n")
    out.with_suffix(".json").write_text(json.dumps(raw, indent=1))
    print("\n".join(lines))


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def bar_chart(
    values: Mapping[str, float],
    errors: Mapping[str, tuple[float, float]] | None,
    ylabel: str,
    title: str,
    path: Path,
    log_y: bool = False,
    ylim: tuple[float, float] | None = None,
) -> None:
    """One bar per key; ``errors`` gives each bar's whisker as (below, above) its top, e.g. (0, p95 − median)
    for a latency or (std, std) for a mean over seeds."""
    plt = _pyplot()
    names = list(values)
    fig, ax = plt.subplots(figsize=(max(6, 0.6 * len(names)), 5))
    ax.bar(
        range(len(names)),
        [values[n] for n in names],
        yerr=[[errors[n][0] for n in names], [errors[n][1] for n in names]] if errors else None,
        capsize=4,
    )
    ax.set_xticks(range(len(names)), names, rotation=30 if len(names) > 5 else 15, ha="right")
    if log_y:
        ax.set_yscale("log")
    if ylim:
        ax.set_ylim(*ylim)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)


# How far apart, in decades of a log x axis, the first and last of the points that share an x are drawn.
LOG_DODGE_SPAN = 0.06


def log_dodged_xs(series_xs: Sequence[Sequence[float]]) -> list[list[float]]:
    """The x values of each series, with the points that several series have at the same x spread evenly over
    ``LOG_DODGE_SPAN`` decades around it (in series order), so that they do not hide each other (e.g. many
    one-NFE methods with equal scores). An x that only one series has is kept as it is."""
    sharing = {}
    for i, xs in enumerate(series_xs):
        for x in xs:
            sharing.setdefault(x, []).append(i)

    def dodged(i: int, x: float) -> float:
        owners = sharing[x]
        if len(owners) == 1:
            return x
        return x * 10 ** (LOG_DODGE_SPAN * (owners.index(i) / (len(owners) - 1) - 0.5))

    return [[dodged(i, x) for x in xs] for i, xs in enumerate(series_xs)]


def line_chart(
    series: Mapping[str, tuple[Sequence[float], Sequence[float], Sequence[float]]],
    xlabel: str,
    ylabel: str,
    title: str,
    path: Path,
    log_x: bool = False,
    ylim: tuple[float, float] | None = None,
    log_y: bool = False,
) -> None:
    """``series`` maps a label to (xs, means, stds); each series has x values of its own. On a log x axis
    points that several series share an x at are dodged sideways by a few percent (``log_dodged_xs``);
    the ticks stay at the true x."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(9, 4))
    xs_per_series = [xs for xs, _, _ in series.values()]
    all_xs = sorted({x for xs in xs_per_series for x in xs})
    drawn_xs = log_dodged_xs(xs_per_series) if log_x else xs_per_series
    for drawn, (label, (_, means, stds)) in zip(drawn_xs, series.items(), strict=True):
        ax.errorbar(drawn, means, yerr=stds, marker="o", capsize=3, label=label)
    if log_x:
        ax.set_xscale("log")
        ax.set_xticks(all_xs, [str(x) for x in all_xs])
    if log_y:
        ax.set_yscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if ylim:
        ax.set_ylim(*ylim)
    ax.set_title(title)
    # Beside the axes, not over them: with many methods an inside legend hides points.
    ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize="small")
    fig.tight_layout()
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)


def grouped_bar_chart(groups: Mapping[str, Mapping[str, float]], ylabel: str, title: str, path: Path) -> None:
    """Shares in [0, 1]: one group of bars per key of ``groups``, one bar per inner key (the same in every group)."""
    plt = _pyplot()
    names = list(groups)
    bars = list(next(iter(groups.values())))
    width = 0.8 / len(bars)
    fig, ax = plt.subplots(figsize=(max(6, 1.5 * len(names)), 4))
    for j, bar in enumerate(bars):
        ax.bar(
            [i + (j - (len(bars) - 1) / 2) * width for i in range(len(names))],
            [groups[n][bar] for n in names],
            width,
            label=bar,
        )
    ax.set_xticks(range(len(names)), names)
    ax.set_ylabel(ylabel)
    ax.set_ylim(0, 1.05)
    ax.set_title(title)
    ax.legend(fontsize="small")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
