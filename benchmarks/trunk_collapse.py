"""Does an image encoder's ResNet-18 trunk learn to map every image to the same features early in training?

For learning_curve variants on a learning_curve work dir's demos, each seed trains the first ``--steps`` steps
of a ``--run-steps`` run in this process, built as lerobot-train builds it (config, policy, processors, optimizer
and scheduler; batches drawn uniformly from all frames instead of by LeRobot's episode-aware sampler), once with
``center_trunk_gradients`` off and once on. Every ``--every`` steps, for each image feature, it records the
spread of that feature's encoder output token over ``--frames`` fixed demo frames (standard deviation over the
frames, mean over the token's units, in eval mode). A run whose last spread is below ``COLLAPSED`` times its
step-0 spread (the fresh initialisation, the same for both settings) has collapsed.

    python benchmarks/trunk_collapse.py --work-dir /tmp/msci_work/touchc --seeds 0 1 2
    python benchmarks/trunk_collapse.py --smoke --work-dir W   # W: a learning_curve work dir, as the tests make

Finished runs are kept in ``<work-dir>/trunk_collapse/`` and reused by a rerun with the same budget. Writes
`benchmarks/results/trunk_collapse/trunk_collapse.md`, the raw numbers as JSON and a PNG per image feature.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np
import torch
from learning_curve import VARIANTS, demo_repo_id, variant_train_args
from lerobot.datasets.factory import make_train_eval_datasets
from lerobot.optim.factory import make_optimizer_and_scheduler
from lerobot.policies import make_policy, make_pre_post_processors
from lerobot.utils.collate import lerobot_collate_fn
from lerobot.utils.random_utils import set_seed
from msci_bench.overrides import train_config
from msci_bench.results import command_line, header_lines, line_chart, write_results
from tqdm import tqdm

RESULTS = Path(__file__).parent / "results" / "trunk_collapse"
COLLAPSED = 0.25
CENTRE_FLAG = "--policy.center_trunk_gradients="


def train_args(variant: str, centred: bool, demos: Path, repo_id: str, budget: dict, seed: int, out: Path):
    """lerobot-train's arguments for the run: the variant's, with the centring set either way."""
    return [
        f"--dataset.repo_id={repo_id}",
        f"--dataset.root={demos}",
        *(arg for arg in variant_train_args(variant) if not arg.startswith(CENTRE_FLAG)),
        f"{CENTRE_FLAG}{str(centred).lower()}",
        f"--policy.consistency_schedule_steps={budget['run_steps']}",
        "--policy.push_to_hub=false",
        "--policy.device=cpu",
        f"--steps={budget['run_steps']}",
        f"--batch_size={budget['batch_size']}",
        "--num_workers=0",
        "--wandb.enable=false",
        f"--seed={seed}",
        f"--output_dir={out}",
    ]


def float_images(batch: dict, camera_keys: list[str]) -> dict:
    """Camera frames stored as uint8 scaled to [0, 1], as lerobot-train does before its preprocessor."""
    return {
        k: v.to(torch.float32) / 255.0 if k in camera_keys and v.dtype == torch.uint8 else v
        for k, v in batch.items()
    }


def token_spreads(policy, probe: dict[str, torch.Tensor]) -> dict[str, float]:
    """Per image feature: the std over the probe frames of its encoder's output token, mean over units."""
    encoder = policy.model.obs_encoder
    was_training = policy.training
    policy.eval()
    spreads = {}
    with torch.no_grad():
        for key in encoder.image_keys:
            images = probe[key]
            tokens = encoder.image_encoders[encoder.image_modalities[key]](
                images.reshape(-1, *images.shape[-3:])
            )
            spreads[key] = float(tokens.std(dim=0).mean())
    policy.train(was_training)
    return spreads


def probe_run(args_list: list[str], steps: int, every: int, frames: int, desc: str) -> dict:
    """Train ``steps`` steps; the token spreads at step 0 and every ``every`` steps, and the mean loss between."""
    cfg = train_config(args_list)
    cfg.validate()
    set_seed(cfg.seed)
    dataset, _ = make_train_eval_datasets(cfg)
    policy = make_policy(cfg=cfg.policy, ds_meta=dataset.meta)
    preprocessor, _ = make_pre_post_processors(policy_cfg=cfg.policy, dataset_stats=dataset.meta.stats)
    optimizer, scheduler = make_optimizer_and_scheduler(cfg, policy)
    chosen = np.random.default_rng(0).choice(len(dataset), min(frames, len(dataset)), replace=False)
    items = [dataset[int(i)] for i in chosen]
    stacked = {k: torch.stack([item[k] for item in items]) for k in items[0] if k.startswith("observation")}
    probe = preprocessor(float_images(stacked, dataset.meta.camera_keys))
    loader = torch.utils.data.DataLoader(
        dataset,
        batch_size=cfg.batch_size,
        shuffle=True,
        num_workers=0,
        collate_fn=lerobot_collate_fn,
        drop_last=True,
        generator=torch.Generator().manual_seed(cfg.seed),
    )
    batches, losses = iter(loader), []
    points = [{"step": 0, "loss": None, "spread": token_spreads(policy, probe)}]
    policy.train()
    for step in tqdm(range(1, steps + 1), desc=desc, leave=False):
        try:
            batch = next(batches)
        except StopIteration:
            batches = iter(loader)
            batch = next(batches)
        loss, _ = policy.forward(preprocessor(float_images(batch, dataset.meta.camera_keys)))
        loss.backward()
        torch.nn.utils.clip_grad_norm_(policy.parameters(), cfg.optimizer.grad_clip_norm)
        optimizer.step()
        optimizer.zero_grad()
        if scheduler is not None:
            scheduler.step()
        policy.update()
        losses.append(loss.item())
        if step % every == 0 or step == steps:
            mean_loss = float(np.mean(losses))
            points.append({"step": step, "loss": mean_loss, "spread": token_spreads(policy, probe)})
            losses = []
    return {"command": ["lerobot-train", *args_list], "points": points}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--work-dir", type=Path, required=True, help="a learning_curve.py work dir (its demos)"
    )
    parser.add_argument("--variants", nargs="+", default=["touch_vision_tactile", "touch_vision_only"])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--steps", type=int, default=250, help="steps trained and probed")
    parser.add_argument(
        "--run-steps", type=int, default=6000, help="the length of the run whose start is probed"
    )
    parser.add_argument("--every", type=int, default=50)
    parser.add_argument("--batch-size", type=int, default=16)
    parser.add_argument("--frames", type=int, default=64, help="demo frames the spread is taken over")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument(
        "--smoke", action="store_true", help="4 steps, one seed, 8 frames: the test suite's run"
    )
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args(argv)
    if args.smoke:
        args.seeds, args.steps, args.run_steps, args.every, args.frames = [0], 4, 4, 2, 8
    out = args.out or RESULTS / ("trunk_collapse_smoke.md" if args.smoke else "trunk_collapse.md")
    demos_settings = args.work_dir / "demos.json"
    if not demos_settings.is_file():
        raise SystemExit(
            f"{args.work_dir} holds no demos (demos.json): record them with benchmarks/learning_curve.py"
        )
    task = json.loads(demos_settings.read_text())["task"]
    for name in args.variants:
        if name not in VARIANTS:
            raise SystemExit(f"--variants: unknown variant {name!r}; known: {sorted(VARIANTS)}")
        if not VARIANTS[name].is_msci:
            raise SystemExit(
                f"--variants: {name} is not an msci policy, which center_trunk_gradients belongs to"
            )
        variant_task = VARIANTS[name].task
        if not VARIANTS[name].fits(task):
            raise SystemExit(
                f"--variants: {name} is for {variant_task or 'the state tasks'}, the demos for {task}"
            )
    torch.set_num_threads(args.threads)
    budget = {k: getattr(args, k) for k in ("steps", "run_steps", "every", "batch_size", "frames")}
    cache = args.work_dir / "trunk_collapse"
    cache.mkdir(exist_ok=True)
    runs = {}
    for name in args.variants:
        for centred in (False, True):
            for seed in args.seeds:
                label = f"{name} centred={centred} seed {seed}"
                path = cache / f"{name}_centred{int(centred)}_seed{seed}.json"
                cached = json.loads(path.read_text()) if path.is_file() else None
                if cached is None or cached["budget"] != budget:
                    with tempfile.TemporaryDirectory() as tmp:
                        run_args = train_args(
                            name,
                            centred,
                            args.work_dir / "demos",
                            demo_repo_id(task),
                            budget,
                            seed,
                            Path(tmp) / "run",
                        )
                        cached = {
                            "budget": budget,
                            **probe_run(run_args, args.steps, args.every, args.frames, label),
                        }
                    path.write_text(json.dumps(cached))
                runs[label] = {"variant": name, "centred": centred, "seed": seed, **cached}
    write_report(args, out, runs, command_line(__file__, argv))
    return 0


def write_report(args, out: Path, runs: dict, command: str) -> None:
    steps = [point["step"] for point in next(iter(runs.values()))["points"]]
    features = sorted({key for run in runs.values() for key in run["points"][0]["spread"]})
    if not features:
        raise SystemExit(f"the variants {args.variants} have no image inputs on these demos")
    out.parent.mkdir(parents=True, exist_ok=True)  # the plots are written before the results file
    lines = header_lines(
        "Image encoders' token spread over the first training steps, with and without centred trunk gradients",
        args.smoke,
        command,
        [
            f"work dir: `{args.work_dir}` (demos {json.loads((args.work_dir / 'demos.json').read_text())})",
            f"budget: {args.steps} steps of a {args.run_steps}-step run, batch {args.batch_size}, spread over "
            f"{args.frames} demo frames (numpy seed 0) every {args.every} steps, seeds {args.seeds}, "
            f"{args.threads} torch threads",
            f"collapsed: last spread below {COLLAPSED} x the step-0 spread (the fresh init)",
            f"training command of each run (centring set either way): `{' '.join(next(iter(runs.values()))['command'])}`",
            "",
        ],
    )
    lines += [
        "| variant | centred | seed | feature | "
        + " | ".join(f"step {s}" for s in steps)
        + " | last / fresh |",
        "|---|---|---|---|" + "---|" * (len(steps) + 1),
    ]
    collapsed = {}
    for run in runs.values():
        for key in features:
            if key not in run["points"][0]["spread"]:
                continue
            values = [point["spread"][key] for point in run["points"]]
            ratio = values[-1] / values[0]
            group = (run["variant"], run["centred"], key)
            collapsed.setdefault(group, []).append(ratio < COLLAPSED)
            lines.append(
                f"| {run['variant']} | {run['centred']} | {run['seed']} | {key} | "
                + " | ".join(f"{v:.4f}" for v in values)
                + f" | {ratio:.2f}{' collapsed' if ratio < COLLAPSED else ''} |"
            )
    lines += ["", "| variant | centred | feature | runs collapsed |", "|---|---|---|---|"]
    lines += [f"| {v} | {c} | {k} | {sum(flags)} of {len(flags)} |" for (v, c, k), flags in collapsed.items()]
    lines += ["", "Mean training loss over each interval:", ""]
    lines += [
        f"- {label}: " + ", ".join(f"{p['step']}: {p['loss']:.3f}" for p in run["points"][1:])
        for label, run in runs.items()
    ]
    for key in features:
        series = {}
        for variant in args.variants:
            for centred in (False, True):
                by_seed = [
                    [p["spread"][key] for p in run["points"]]
                    for run in runs.values()
                    if run["variant"] == variant
                    and run["centred"] == centred
                    and key in run["points"][0]["spread"]
                ]
                if by_seed:
                    logs = np.log10(np.array(by_seed))
                    series[f"{variant}, centred={centred}"] = (
                        steps,
                        10 ** logs.mean(0),
                        np.zeros(len(steps)),
                    )
        png = out.with_name(f"{out.stem}_{key.split('.')[-1]}.png")
        line_chart(series, "training step", "token spread (geometric mean over seeds)", key, png, log_y=True)
        lines += ["", f"![{key}]({png.name})"]
    write_results(out, lines, {"args": {k: str(v) for k, v in vars(args).items()}, "runs": runs})


if __name__ == "__main__":
    sys.exit(main())
