"""Samples per second of lerobot-train's loop (LeRobot's dataset, sampler, data loader and pre-processor, the policy's
forward and backward pass, AdamW and `update()`), per policy setting and per split of the CPU between torch threads
and data-loading workers.

    python benchmarks/training_throughput.py --dataset-root outputs/demo/demos_1_subtasks
    python benchmarks/training_throughput.py --task tactile_place --dataset-root <learning-curve work dir>/demos
    python benchmarks/training_throughput.py --smoke      # seconds; what the test suite runs

Each row times `--steps` training steps after `--warmup` ones, three ways: the whole loop (what lerobot-train
gets), the data loader alone and the training step alone on one cached batch. Run it alone on the machine.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import torch
from learning_curve import DEMO_TRAIN_ARGS, EMA, FAST, TACTILE_TASK, TOUCH_TRAIN_ARGS, VARIANTS
from lerobot.datasets.factory import resolve_delta_timestamps
from lerobot.datasets.lerobot_dataset import LeRobotDataset, LeRobotDatasetMetadata
from lerobot.datasets.sampler import EpisodeAwareSampler
from lerobot.policies.factory import make_policy, make_pre_post_processors
from msci_bench.overrides import policy_config
from msci_bench.results import bar_chart, command_line, header_lines, write_results
from tqdm import tqdm

from lerobot_policy_msci import MsciConfig

RESULTS = Path(__file__).parent / "results"
KITCHEN_SETTINGS = {
    "demo": (),
    "demo, 2 actions per token": ("--policy.actions_per_token=2",),
    "demo, 1 observation step": ("--policy.n_obs_steps=1",),
    "fast": FAST,
    "fast + weight average": (*FAST, *EMA),
    "fast, 4 actions per token": ("--policy.n_obs_steps=1", "--policy.actions_per_token=4"),
}
# The touch variants of learning_curve.py, on the touch settings.
TOUCH_SETTINGS = {
    "vision + tactile": VARIANTS["touch_vision_tactile"].train_args,
    "vision only": VARIANTS["touch_vision_only"].train_args,
}
# task -> (the base settings, the settings timed on it, the task in the plot's title)
THROUGHPUT_TASKS = {
    "kitchen_one_subtask": (DEMO_TRAIN_ARGS, KITCHEN_SETTINGS, "one-subtask Kitchen"),
    TACTILE_TASK: (TOUCH_TRAIN_ARGS, TOUCH_SETTINGS, "tactile place"),
}
# (torch threads in the training process, data-loading worker processes)
SPLITS = ((1, 1), (2, 0), (1, 2), (2, 1))


def setting_config(args: tuple[str, ...], base: tuple[str, ...] = DEMO_TRAIN_ARGS) -> MsciConfig:
    """The config lerobot-train would build from the base settings (`make demo`'s) and a setting's --policy.*
    arguments, on the CPU."""
    return policy_config([*base, *args, "--policy.device=cpu", "--policy.push_to_hub=false"])


def measure(
    name: str,
    args: tuple[str, ...],
    base: tuple[str, ...],
    threads: int,
    workers: int,
    root: Path,
    batch_size: int,
    warmup: int,
    steps: int,
) -> dict:
    torch.set_num_threads(threads)
    cfg = setting_config(args, base)
    meta = LeRobotDatasetMetadata("local/throughput", root=root)
    dataset = LeRobotDataset(
        "local/throughput", root=root, delta_timestamps=resolve_delta_timestamps(cfg, meta)
    )
    policy = make_policy(cfg, ds_meta=meta).train()
    preprocessor, _ = make_pre_post_processors(cfg, dataset_stats=meta.stats)
    optimizer = cfg.get_optimizer_preset().build(policy.get_optim_params())
    sampler = EpisodeAwareSampler(
        meta.episodes["dataset_from_index"],
        meta.episodes["dataset_to_index"],
        drop_n_last_frames=cfg.drop_n_last_frames,
        shuffle=True,
        seed=0,
    )
    loader = torch.utils.data.DataLoader(
        dataset,
        batch_size=batch_size,
        sampler=sampler,
        num_workers=workers,
        drop_last=True,
        persistent_workers=workers > 0,
    )

    def batches():
        while True:
            yield from loader

    def train_step(batch):
        loss, _ = policy.forward(batch)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(policy.parameters(), cfg.optimizer_grad_clip_norm)
        optimizer.step()
        optimizer.zero_grad()
        policy.update()

    stream = batches()
    step_s = []
    for i in range(warmup + steps):
        start = time.perf_counter()
        train_step(preprocessor(next(stream)))
        if i >= warmup:
            step_s.append(time.perf_counter() - start)
    data_s = []
    for _ in range(steps):
        start = time.perf_counter()
        next(stream)
        data_s.append(time.perf_counter() - start)
    cached = preprocessor(next(stream))
    compute_s = []
    for _ in range(steps):
        start = time.perf_counter()
        train_step(cached)
        compute_s.append(time.perf_counter() - start)
    del stream
    return {
        "setting": name,
        "threads": threads,
        "workers": workers,
        "samples_per_s": batch_size / statistics.fmean(step_s),
        "data_samples_per_s": batch_size / statistics.fmean(data_s),
        "step_samples_per_s": batch_size / statistics.fmean(compute_s),
        "raw_step_s": step_s,
        "raw_data_s": data_s,
        "raw_compute_s": compute_s,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--dataset-root",
        type=Path,
        required=False,
        help="a demo dataset of the task (msci-record-demos --task kitchen --num-subtasks 1, or learning_curve.py's "
        "tactile-place demos)",
    )
    parser.add_argument(
        "--task",
        choices=list(THROUGHPUT_TASKS),
        default="kitchen_one_subtask",
        help="the base settings and settings to time: make demo's on Kitchen, or the touch variants'",
    )
    parser.add_argument(
        "--settings",
        nargs="+",
        default=None,
        help=f"default: all of the task's ({'; '.join(f'{t}: {list(v[1])}' for t, v in THROUGHPUT_TASKS.items())})",
    )
    parser.add_argument("--batch-size", type=int, default=64)
    parser.add_argument("--warmup", type=int, default=10)
    parser.add_argument("--steps", type=int, default=40)
    parser.add_argument(
        "--out", type=Path, default=None, help="default: results/training_throughput/<task>.md"
    )
    parser.add_argument("--smoke", action="store_true")
    args = parser.parse_args(argv)
    if args.dataset_root is None:
        parser.error("--dataset-root is required")
    base, task_settings, title = THROUGHPUT_TASKS[args.task]
    unknown = sorted(set(args.settings or ()) - set(task_settings))
    if unknown:
        parser.error(f"--settings {unknown}: --task {args.task} has {list(task_settings)}")
    args.settings = args.settings or list(task_settings)
    args.out = args.out or RESULTS / "training_throughput" / f"{args.task}.md"
    splits = SPLITS[:1] if args.smoke else SPLITS
    settings = args.settings[:2] if args.smoke else args.settings
    batch_size, warmup, steps = (4, 1, 2) if args.smoke else (args.batch_size, args.warmup, args.steps)
    rows = [
        measure(
            name, task_settings[name], base, threads, workers, args.dataset_root, batch_size, warmup, steps
        )
        for name in tqdm(settings, desc="settings")
        for threads, workers in splits
    ]
    lines = header_lines(
        "Training throughput: samples per second of lerobot-train's loop",
        args.smoke,
        command_line(__file__, argv),
        [
            f"dataset: `{args.dataset_root}`; batch {batch_size}; {warmup} warm-up steps, then {steps} timed",
            ("base settings (`make demo`): `" if base == DEMO_TRAIN_ARGS else "base settings: `")
            + " ".join(base)
            + "`",
        ],
    )
    lines += [
        "| setting | arguments added | torch threads | data workers | samples/s (loop) | samples/s (data "
        "loader alone) | samples/s (training step alone) |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['setting']} | `{' '.join(task_settings[r['setting']]) or '(none)'}` | {r['threads']} | "
            f"{r['workers']} | {r['samples_per_s']:.0f} | {r['data_samples_per_s']:.0f} | "
            f"{r['step_samples_per_s']:.0f} |"
        )
    best = {}
    for r in rows:
        best[r["setting"]] = max(best.get(r["setting"], 0.0), r["samples_per_s"])
    args.out.parent.mkdir(parents=True, exist_ok=True)
    bar_chart(
        best,
        None,
        "samples / s (best split)",
        f"lerobot-train loop, {title}",
        args.out.with_suffix(".png"),
    )
    lines += ["", f"Plot: `{args.out.with_suffix('.png').name}` (each setting's best split)."]
    write_results(args.out, lines, {"rows": rows})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
