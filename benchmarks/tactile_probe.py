"""Do tactile-place policies see where the box sits in the grasp, and do their actions use it?

On a learning_curve.py tactile-place work dir, for every complete checkpoint of every run (and, for the pads'
encoding, a fresh initialisation of each run's config), on frames of its demos:

- encoded: how well each finger pad's token (its ResNet-18's output, which the fusion transformer reads)
  predicts where the box touches that pad, the normal-force centroid along the pad's columns (world x), over
  demo frames where both pads touch the box: the 5-fold cross-validated R^2 of a ridge regression.
- used: on demo frames with the box held over a target (the expert's commanded x is already the put-down x,
  the target's minus the box's offset in the hand), the in-hand offset the pads show (the mean of the two pads'
  centroids, in mm along world x) and the x of the last action of the chunk the policy generates there (the
  prior's noise drawn with the same seed for every generation of a frame). Two Theil-Sen slopes: "own", that x
  on the pads' offset with every input as recorded (a check that the policy follows the demos, not a test of
  sensing: the state's hand x already holds the expert's put-down x there); "swapped", the change in
  that x when both pad images are replaced by another such frame's, on the change in the pads' offset: what
  the pads alone move. The demos' slope (the expert's action x on the pads' offset) is the reference; a policy
  that ignores the pads has a swapped slope of 0.

    python benchmarks/tactile_probe.py --work-dir /tmp/msci_work/touchc
    python benchmarks/tactile_probe.py --work-dir W --smoke   # W: a learning_curve work dir, as the tests make

Each checkpoint's numbers are kept beside it (deleted with it when the runner retrains), so a rerun probes only
new checkpoints. Writes `benchmarks/results/tactile_probe/tactile_probe.md`, the raw numbers as JSON and PNGs
of both measures against the training step.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch
from learning_curve import checkpoints, demo_repo_id, is_complete_checkpoint
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from lerobot.policies.factory import make_pre_post_processors
from msci_bench.results import command_line, header_lines, line_chart, write_results
from msci_bench.stats import theil_sen_slope
from tqdm import tqdm
from trunk_collapse import float_images

from lerobot_policy_msci import MsciConfig, MsciPolicy
from lerobot_policy_msci.envs.configs import TACTILE_PLACE_TACTILE_FEATURES
from lerobot_policy_msci.envs.tactile_place import BUMP_SPACING, TARGET_Y, TAXELS

RESULTS = Path(__file__).parent / "results" / "tactile_probe"
LEFT, RIGHT = TACTILE_PLACE_TACTILE_FEATURES
# A pad touches the box when its normal-force channel (0; the shear channels read 0.5 untouched) sums above this.
TOUCHED = 1e-3
OVER_TARGET_M = 0.01  # the hand's |y| within this of a target's: carried over it or being lowered onto it
FOLDS = 5
# The ridge penalty per training frame on standardised tokens: it shrinks a unit-variance direction by
# 1 / (1 + RIDGE), little for a readable target, and tames 128 correlated token dimensions over ~320 frames.
RIDGE = 0.1


def column_centroid(pad: torch.Tensor) -> float:
    """The normal-force centroid of a (3, rows, columns) pad image along its columns, in taxels."""
    force = pad[0].sum(dim=0)
    return float((force * torch.arange(force.shape[0], dtype=force.dtype)).sum() / force.sum())


def pads_offset_mm(left: torch.Tensor, right: torch.Tensor) -> float:
    """Where the box touches the pads along world x, from the hand's centre: the left pad's columns run along
    +x, the right one's along -x (see the env's docstring)."""
    centre = (TAXELS - 1) / 2
    along_x = [column_centroid(left) - centre, centre - column_centroid(right)]
    return 1000 * BUMP_SPACING * float(np.mean(along_x))


def is_touched(frame: dict) -> bool:
    return all(float(frame[key][0].sum()) > TOUCHED for key in (LEFT, RIGHT))


def ridge_cv_r2(features: np.ndarray, target: np.ndarray) -> float:
    """Cross-validated R^2 of a ridge regression of ``target`` on ``features`` (standardised on each training
    fold), over FOLDS contiguous folds of the (shuffled) frames."""
    predicted = np.zeros_like(target)
    indices = np.arange(len(target))
    for test in np.array_split(indices, FOLDS):
        train = np.setdiff1d(indices, test)
        mean, std = features[train].mean(0), features[train].std(0) + 1e-8
        a = (features[train] - mean) / std
        offset = target[train].mean()
        weights = np.linalg.solve(
            a.T @ a + RIDGE * len(train) * np.eye(a.shape[1]), a.T @ (target[train] - offset)
        )
        predicted[test] = (features[test] - mean) / std @ weights + offset
    return float(1 - ((target - predicted) ** 2).sum() / ((target - target.mean()) ** 2).sum())


def demo_frames(dataset: LeRobotDataset, touched: int, over_target: int, chunk: int) -> dict:
    """Shuffled (numpy seed 0) demo frames: ``touched`` with both pads touching the box, and ``over_target``
    with both touching and the hand over a target, each with the expert's action ``chunk - 1`` frames on
    (the time of the policy's last action of a chunk), which must lie in the same episode."""
    columns = dataset.hf_dataset.with_format("numpy")
    states = np.stack(columns["observation.state"])
    actions = np.stack(columns["action"])
    episodes = np.asarray(columns["episode_index"]).reshape(-1)
    rng = np.random.default_rng(0)
    order = rng.permutation(len(dataset))
    later = np.minimum(np.arange(len(dataset)) + chunk - 1, len(dataset) - 1)
    same_episode = episodes[later] == episodes
    over = same_episode & (np.abs(np.abs(states[:, 1]) - TARGET_Y) < OVER_TARGET_M)

    def take(candidates: np.ndarray, count: int) -> list[dict]:
        found = []
        for index in candidates:
            frame = dataset[int(index)]
            if is_touched(frame):
                found.append({**frame, "later_action": torch.from_numpy(actions[later[index]])})
            if len(found) == count:
                break
        return found

    return {
        "touched": take(order, touched),
        "over_target": take(order[over[order]], over_target),
        "chunk": chunk,
    }


def observation_batch(frames: list[dict], policy, preprocessor, camera_keys: list[str]) -> dict:
    stacked = {key: torch.stack([frame[key] for frame in frames]) for key in policy.observation_keys}
    return preprocessor(float_images(stacked, camera_keys))


def pad_tokens(policy, batch: dict) -> dict[str, np.ndarray]:
    """Each pad image's token from its modality's encoder (the fusion's input, before the source embedding)."""
    encoder = policy.inference_model.obs_encoder
    with torch.no_grad():
        return {
            key: encoder.image_encoders[encoder.image_modalities[key]](batch[key]).numpy()
            for key in encoder.image_keys
            if key in (LEFT, RIGHT)
        }


def last_action_x(policy, postprocessor, batch: dict, seed: int) -> np.ndarray:
    """The x (m) of the last action of each frame's chunk, the prior's noise drawn from torch seed ``seed``."""
    policy.reset()
    torch.manual_seed(seed)
    return postprocessor(policy.predict_action_chunk(batch))[:, -1, 0].numpy()


def probe_checkpoint(checkpoint: Path, frames: dict, camera_keys: list[str], train_seed: int) -> dict:
    """The encoded and used measures of one checkpoint (the pads' R^2 also for a fresh initialisation)."""
    policy = MsciPolicy.from_pretrained(checkpoint).eval()
    if policy.config.n_action_steps != frames["chunk"]:
        raise SystemExit(
            f"{checkpoint}: n_action_steps {policy.config.n_action_steps}, the frames were chosen for "
            f"{frames['chunk']} (the first checkpoint's); probe runs with one n_action_steps together"
        )
    preprocessor, postprocessor = make_pre_post_processors(policy.config, pretrained_path=str(checkpoint))
    has_pads = {LEFT, RIGHT} <= set(policy.observation_keys)
    result: dict = {"r2": {}, "fresh_r2": {}, "own_slope": None, "swapped_slope": None}
    touched = frames["touched"]
    if has_pads and len(touched) >= FOLDS:
        batch = observation_batch(touched, policy, preprocessor, camera_keys)
        torch.manual_seed(train_seed)
        fresh = MsciPolicy(policy.config).eval()
        for name, model in (("r2", policy), ("fresh_r2", fresh)):
            for key, tokens in pad_tokens(model, batch).items():
                centroids = np.array([column_centroid(frame[key]) for frame in touched])
                result[name][key] = ridge_cv_r2(tokens, centroids)
    over = frames["over_target"]
    if len(over) >= 3:
        offsets = np.array([pads_offset_mm(frame[LEFT], frame[RIGHT]) for frame in over])
        batch = observation_batch(over, policy, preprocessor, camera_keys)
        x_mm = 1000 * last_action_x(policy, postprocessor, batch, train_seed)
        result["own_slope"] = theil_sen_slope(offsets, x_mm)
        if has_pads:
            partner = np.random.default_rng(1).permutation(len(over))
            swapped = {**batch, **{key: batch[key][partner] for key in (LEFT, RIGHT)}}
            swapped_mm = 1000 * last_action_x(policy, postprocessor, swapped, train_seed)
            result["swapped_slope"] = theil_sen_slope(offsets[partner] - offsets, swapped_mm - x_mm)
    return result


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--work-dir", type=Path, required=True, help="a learning_curve.py work dir of --task tactile_place"
    )
    parser.add_argument("--touched-frames", type=int, default=400, help="frames the pads' R^2 is taken over")
    parser.add_argument(
        "--over-target-frames", type=int, default=200, help="frames the action slopes are taken over"
    )
    parser.add_argument("--steps", type=int, nargs="*", default=None, help="checkpoint steps (default: all)")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--smoke", action="store_true", help="16 and 8 frames: the test suite's run")
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args(argv)
    if args.smoke:
        args.touched_frames, args.over_target_frames = 16, 8
    out = args.out or RESULTS / ("tactile_probe_smoke.md" if args.smoke else "tactile_probe.md")
    settings_path = args.work_dir / "demos.json"
    settings = json.loads(settings_path.read_text()) if settings_path.is_file() else {}
    if settings.get("task") != "tactile_place":
        raise SystemExit(
            f"--work-dir {args.work_dir}: expected tactile_place demos (demos.json task), got "
            f"{settings.get('task', 'no demos.json')!r}"
        )
    runs = {
        (run.parent.name, int(run.name.removeprefix("seed"))): {
            step: path
            for step, path in sorted(checkpoints(run).items())
            if (args.steps is None or step in args.steps) and is_complete_checkpoint(path)
        }
        for run in sorted((args.work_dir / "train").glob("*/seed*"))
        if run.is_dir()  # beside each run dir: its seed<N>.timing.json and logs
    }
    runs = {run: found for run, found in runs.items() if found}
    if not runs:
        raise SystemExit(f"--work-dir {args.work_dir}: no complete checkpoints (steps {args.steps or 'any'})")
    torch.set_num_threads(args.threads)
    first = next(iter(next(iter(runs.values())).values())) / "pretrained_model"
    chunk = MsciConfig.from_pretrained(first).n_action_steps
    dataset = LeRobotDataset(demo_repo_id("tactile_place"), root=args.work_dir / "demos")
    frames = demo_frames(dataset, args.touched_frames, args.over_target_frames, chunk)
    camera_keys = dataset.meta.camera_keys
    demo_offsets = np.array([pads_offset_mm(f[LEFT], f[RIGHT]) for f in frames["over_target"]])
    demo_x_mm = np.array([1000 * float(f["later_action"][0]) for f in frames["over_target"]])
    demo_slope = theil_sen_slope(demo_offsets, demo_x_mm) if len(demo_x_mm) >= 3 else None
    budget = {"touched_frames": args.touched_frames, "over_target_frames": args.over_target_frames}
    results: dict[str, dict[int, dict[int, dict]]] = {}
    with tqdm(total=sum(map(len, runs.values())), desc="checkpoints") as bar:
        for (variant, seed), found in runs.items():
            for step, checkpoint in found.items():
                cache = checkpoint / f"tactile_probe_{args.touched_frames}_{args.over_target_frames}.json"
                cached = json.loads(cache.read_text()) if cache.is_file() else None
                if cached is None or cached["budget"] != budget:
                    cached = {
                        "budget": budget,
                        **probe_checkpoint(checkpoint / "pretrained_model", frames, camera_keys, seed),
                    }
                    cache.write_text(json.dumps(cached))
                results.setdefault(variant, {}).setdefault(seed, {})[step] = cached
                bar.update()
    write_report(args, out, results, frames, demo_slope, command_line(__file__, argv))
    return 0


def cell(value: float | None) -> str:
    return "n/a" if value is None else f"{value:.2f}"


def write_report(args, out: Path, results: dict, frames: dict, demo_slope, command: str) -> None:
    out.parent.mkdir(parents=True, exist_ok=True)  # the plots are written before the results file
    lines = header_lines(
        "Tactile place: do the pads' tokens carry the box's place in the grasp, and do the actions use it?",
        args.smoke,
        command,
        [
            f"work dir: `{args.work_dir}` (demos {json.loads((args.work_dir / 'demos.json').read_text())}; its "
            "learning-curve results file gives the runs' training)",
            f"frames: {len(frames['touched'])} demo frames with both pads touched (R^2, {FOLDS}-fold, ridge "
            f"{RIDGE} per frame), {len(frames['over_target'])} of them with the hand over a target (slopes); "
            f"numpy seed 0; the prior's noise from torch seed = training seed; {args.threads} torch threads",
            f"the demos' slope (the expert's action x on the pads' offset, the reference): {cell(demo_slope)}",
            "",
        ],
    )
    lines += [
        "R^2: how well each pad's token predicts its contact centroid along world x (fresh: the same config",
        "freshly initialised). Own slope: the chunk's last action x (mm) on the pads' in-hand offset (mm) over",
        "frames held over a target, all inputs as recorded. Swapped slope: its change when both pad images come",
        "from another such frame, on the change in the pads' offset. The demos' slope is the reference for both;",
        "0 ignores the offset.",
        "",
        "| variant | seed | step | R^2 left / right | fresh R^2 left / right | own slope | swapped slope |",
        "|---|---|---|---|---|---|---|",
    ]
    for variant, by_seed in results.items():
        for seed, by_step in by_seed.items():
            for step, r in by_step.items():
                r2 = " / ".join(cell(r["r2"].get(key)) for key in (LEFT, RIGHT))
                fresh = " / ".join(cell(r["fresh_r2"].get(key)) for key in (LEFT, RIGHT))
                lines.append(
                    f"| {variant} | {seed} | {step} | {r2} | {fresh} | {cell(r['own_slope'])} | "
                    f"{cell(r['swapped_slope'])} |"
                )
    measures = {
        "R^2": lambda r: float(np.mean(list(r["r2"].values()))) if r["r2"] else None,
        "own slope": lambda r: r["own_slope"],
        "swapped slope": lambda r: r["swapped_slope"],
    }
    charts = {"r2": ["R^2"], "slopes": ["own slope", "swapped slope"]}
    for chart, names in charts.items():
        series = {}
        for variant, by_seed in results.items():
            steps = sorted({step for by_step in by_seed.values() for step in by_step})
            for name in names:
                points = []
                for step in steps:
                    values = [
                        measures[name](by_step[step]) for by_step in by_seed.values() if step in by_step
                    ]
                    values = [v for v in values if v is not None]
                    if values:
                        points.append((step, float(np.mean(values)), float(np.std(values))))
                if points:
                    series[f"{variant}, {name}"] = tuple(map(list, zip(*points, strict=True)))
        if chart == "slopes" and demo_slope is not None and series:
            steps = sorted({step for xs, _, _ in series.values() for step in xs})
            series["demos (reference)"] = (steps, [demo_slope] * len(steps), [0.0] * len(steps))
        if series:
            png = out.with_name(f"{out.stem}_{chart}.png")
            ylabel = "pads' R^2, mean of the two" if chart == "r2" else "action x (mm) per mm of pads' offset"
            line_chart(series, "training step", ylabel + " (mean ± std over seeds)", "tactile place", png)
            lines += ["", f"![{chart}]({png.name})"]
    write_results(
        out,
        lines,
        {"args": {k: str(v) for k, v in vars(args).items()}, "demo_slope": demo_slope, "results": results},
    )


if __name__ == "__main__":
    sys.exit(main())
