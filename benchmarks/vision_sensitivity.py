"""Do learned tactile-place policies look at the camera? For checkpoints of a touch-suite work dir (or any
given ones), how much the front camera's ResNet-18 features and the first action chunk change with where
the box is.

    python benchmarks/vision_sensitivity.py --work-dir outputs/side_by_side/tactile_place_cam64
    python benchmarks/vision_sensitivity.py --checkpoint run_a/checkpoints/000250/pretrained_model --checkpoint ...

Each of ``--episodes`` env seeds resets the env: the hand is at home in every one, so the state is the
same and the images differ only in the box (its place and size). Per checkpoint:
- the relative spread of the vision ResNet-18's activations after its stem and each of its four stages:
  the standard deviation over the episodes, averaged over units, over the mean |activation|. A freshly
  initialised ResNet-18 of the same config (torch seed 0) on the same images is the reference row: a
  trained one whose spread falls far below it has learnt to map every image to the same features;
- the first action chunk for a fixed noise draw: the spread (mm) over the episodes of its last action's
  x and y and their correlation with the box's x and y. The scripted expert's action after as many steps
  (``n_action_steps``) on the same episodes is the reference (it moves toward the box).
Writes `benchmarks/results/vision_sensitivity/vision_sensitivity.md`, the raw numbers as JSON and a PNG of the
spreads per stage.
"""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

import numpy as np
import torch
from lerobot.policies.factory import make_pre_post_processors
from msci_bench.results import header_lines, line_chart, write_results
from tactile_place_stages import checkpoints, observation_batch
from torch import Tensor

from lerobot_policy_msci import MsciConfig, MsciPolicy
from lerobot_policy_msci.encoders import ImageEncoder
from lerobot_policy_msci.envs.configs import TACTILE_PLACE_FRONT_FEATURE
from lerobot_policy_msci.envs.tactile_place import MsciTactilePlaceEnv
from lerobot_policy_msci.envs.tactile_place_expert import TactilePlaceExpert

RESULTS = Path(__file__).parent / "results"
# The ResNet-18 trunk's children (conv, norm, relu, maxpool, layer1..layer4) after which the spread is read.
STAGES = {"stem": 3, "layer1": 4, "layer2": 5, "layer3": 6, "layer4": 7}


def relative_spread(activations: Tensor) -> float:
    """Std over the batch (dim 0), averaged over the other dims, over the mean |activation|."""
    flat = activations.flatten(1)
    return float(flat.std(dim=0).mean() / flat.abs().mean().clamp_min(1e-12))


def stage_spreads(encoder: ImageEncoder, images: Tensor) -> dict[str, float]:
    """The relative spread after each of ``STAGES`` of the encoder's ResNet-18 trunk, on the images as the
    encoder prepares them (in eval mode: a configured crop is centred)."""
    spreads = {}
    with torch.no_grad():
        h = encoder.trunk_input(images)
        for index, layer in enumerate(encoder.trunk):
            h = layer(h)
            spreads.update({name: relative_spread(h) for name, at in STAGES.items() if at == index})
    return spreads


def reset_observations(
    seeds: list[int], size: tuple[int, int], expert_steps: int
) -> tuple[list[dict], np.ndarray, np.ndarray]:
    """Each seed's first observation (front camera at ``size`` = (H, W)), the box's x, y, and the expert's
    action after ``expert_steps`` steps from there."""
    env = MsciTactilePlaceEnv(observation_height=size[0], observation_width=size[1])
    observations, boxes, expert_actions = [], [], []
    for seed in seeds:
        observation, _ = env.reset(seed=seed)
        observations.append(
            {
                "agent_pos": observation["agent_pos"].copy(),
                "pixels": {k: v.copy() for k, v in observation["pixels"].items()},
            }
        )
        boxes.append(env.box_pose()[0][:2])
        expert = TactilePlaceExpert(np.random.default_rng(seed))
        for _ in range(expert_steps):
            action = expert.act(env)
            env.step(action)
        expert_actions.append(action[:2])
    env.close()
    return observations, np.array(boxes), np.array(expert_actions)


def chunk_sensitivity(moves: np.ndarray, boxes: np.ndarray) -> dict[str, float | None]:
    """Spread (mm) of the actions' x, y over the episodes and their correlation with the box's x, y (None
    where the actions do not vary at all: no correlation is defined)."""
    result = {}
    for axis, name in enumerate("xy"):
        result[f"spread_{name}_mm"] = float(1000 * moves[:, axis].std())
        constant = moves[:, axis].std() == 0
        result[f"corr_{name}"] = (
            None if constant else float(np.corrcoef(boxes[:, axis], moves[:, axis])[0, 1])
        )
    return result


def measure(checkpoint: Path, observations: list[dict], boxes: np.ndarray) -> tuple[dict, Tensor]:
    """The checkpoint's row on ``observations``, and their camera images normalised as it sees them."""
    policy = MsciPolicy.from_pretrained(checkpoint).eval()
    config = policy.config
    preprocessor, postprocessor = make_pre_post_processors(config, pretrained_path=str(checkpoint))
    batch = preprocessor(observation_batch(observations))
    noise = torch.randn(
        (1, config.horizon, config.action_feature.shape[0]), generator=torch.Generator().manual_seed(0)
    ).expand(len(observations), -1, -1)
    policy.reset()
    with torch.inference_mode():
        chunk = postprocessor(policy.predict_action_chunk(batch, noise=noise.clone())).numpy()
    trained = policy.model.obs_encoder.image_encoders["vision"]
    images = batch[TACTILE_PLACE_FRONT_FEATURE]
    return {"spreads": stage_spreads(trained, images), **chunk_sensitivity(chunk[:, -1, :2], boxes)}, images


def scene_setting(name: str, config: MsciConfig) -> tuple[tuple[int, int], int]:
    """The camera (H, W) and chunk length the reset scenes and the expert's reference are made for."""
    if TACTILE_PLACE_FRONT_FEATURE not in config.input_features:
        raise SystemExit(
            f"{name}: no {TACTILE_PLACE_FRONT_FEATURE} input (inputs {sorted(config.input_features)})"
        )
    return tuple(config.input_features[TACTILE_PLACE_FRONT_FEATURE].shape[1:]), config.n_action_steps


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--work-dir", type=Path, help="a side_by_side.py work dir of tactile_place")
    source.add_argument(
        "--checkpoint", type=Path, action="append", help="a pretrained_model dir (repeatable)"
    )
    parser.add_argument("--episodes", type=int, default=30, help="env seeds (box placements)")
    parser.add_argument("--first-seed", type=int, default=300_000)
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args(argv)
    if args.episodes < 3:
        parser.error(f"--episodes must be >= 3 (a spread and a correlation), got {args.episodes}")
    torch.set_num_threads(1)
    if args.work_dir:
        runs = {
            f"{method} seed {seed}": path
            for method, by_seed in checkpoints(args.work_dir).items()
            for seed, path in by_seed.items()
        }
    else:
        runs = {str(path): path for path in args.checkpoint}
    seeds = list(range(args.first_seed, args.first_seed + args.episodes))
    configs = {name: MsciConfig.from_pretrained(path) for name, path in runs.items()}
    # One set of scenes and one reference row for all: checkpoints that need others are measured apart.
    settings = {name: scene_setting(name, config) for name, config in configs.items()}
    if len(set(settings.values())) > 1:
        raise SystemExit(
            f"camera (H, W) and n_action_steps differ between checkpoints: {settings}; "
            "measure them in separate invocations"
        )
    observations, boxes, expert_actions = reset_observations(seeds, *next(iter(settings.values())))
    rows, images = {}, None
    for name, path in runs.items():
        rows[name], images = measure(path, observations, boxes)
    config = next(iter(configs.values()))
    torch.manual_seed(0)
    fresh = ImageEncoder(
        3,
        config.obs_token_dim,
        config.spatial_softmax_num_keypoints,
        config.use_group_norm,
        None,
        config.crop_shape,
        config.crop_is_random,
    ).eval()
    reference = {"spreads": stage_spreads(fresh, images), **chunk_sensitivity(expert_actions, boxes)}
    rows = {"fresh ResNet-18 / scripted expert": reference, **rows}

    def cells(row: dict) -> str:
        spreads = " | ".join(f"{row['spreads'][stage]:.4f}" for stage in STAGES)
        corr = " / ".join(
            "n/a" if row[f"corr_{axis}"] is None else f"{row[f'corr_{axis}']:.2f}" for axis in "xy"
        )
        return f"{spreads} | {row['spread_x_mm']:.2f} / {row['spread_y_mm']:.2f} | {corr}"

    out = args.out or RESULTS / "vision_sensitivity" / "vision_sensitivity.md"
    command = "python benchmarks/vision_sensitivity.py " + shlex.join(
        argv if argv is not None else sys.argv[1:]
    )
    lines = header_lines(
        "Tactile place: do the policies look at the camera?",
        False,
        command,
        [
            f"checkpoints: {'every finished run in `' + str(args.work_dir) + '`' if args.work_dir else 'as given'}",
            f"{args.episodes} env resets (seeds {seeds[0]}..{seeds[-1]}): hand at home, the box placed at random",
        ],
    ) + [
        "Relative spread: std over the episodes of the vision ResNet-18's activations after each stage, over",
        "their mean |activation|. First chunk: the last action of the chunk predicted at reset (fixed noise),",
        "its spread over the episodes (mm) and correlation with the box's x and y. Reference row: a freshly",
        "initialised ResNet-18 for the spreads, the scripted expert's action after as many steps as the chunk",
        "has actions for the chunk columns.",
        "",
        "| checkpoint | "
        + " | ".join(f"spread after {stage}" for stage in STAGES)
        + " | first chunk spread x / y (mm) | corr with box x / y |",
        "|---|" + "---|" * (len(STAGES) + 2),
        *[f"| {name} | {cells(row)} |" for name, row in rows.items()],
        "",
        f"Plot: `{out.with_suffix('').name}.png`.",
    ]
    write_results(out, lines, {"command": command, "seeds": seeds, "rows": rows})
    line_chart(
        {
            name: (list(range(len(STAGES))), [row["spreads"][s] for s in STAGES], [0.0] * len(STAGES))
            for name, row in rows.items()
        },
        "ResNet-18 stage (0 stem, 1-4 layer1-layer4)",
        "relative spread over box placements",
        "front camera features: spread over box placements",
        out.with_suffix(".png"),
        log_y=True,
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
