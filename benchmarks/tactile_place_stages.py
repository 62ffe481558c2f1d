"""How far learned tactile-place policies get: for every checkpoint of a side-by-side work dir (each method
and seed of the touch suite), roll out msci_tactile_place episodes and count the stages each reached:
both pads on the box, the box held 2 cm above the table, the box resting within 10 mm and within 5 mm (the success
tolerance) of a target's centre, and success; plus the placement error of the episodes that lifted the box
(where it ended, and where it was first put down), and how far from the box the hand was when it first came
down to the box's height (the reach error: a policy that has not learnt to find the box in the camera image
misses it there). `lerobot-eval` reports success alone, which cannot tell "never grasps the box" from "puts it
down a few mm off", and only the second is what touch can fix. The offset carried over says whether a policy
makes up for where the box sits in its grasp, which only touch shows well: the (robust) slope of the box's x
error when first put down on its x offset in the hand (1: placed as if centred; 0: made up for). The scripted
expert's episodes on the same env seeds are the reference row (it reads the box's pose from the simulator).

    python benchmarks/tactile_place_stages.py --work-dir outputs/side_by_side/tactile_place --episodes 20
    python benchmarks/tactile_place_stages.py --work-dir <smoke work dir> --smoke    # 1 short episode each

The rollout is `lerobot-eval`'s: `preprocess_observation`, the checkpoint's pre- and post-processors and
`select_action`, every episode of a batch in lockstep, on the CPU, with torch seeded by the batch's first env
seed (the prior's noise), so a rerun gives the same episodes. Each checkpoint's episodes are kept in its
run's dir, so a rerun (after more runs finished) rolls out only the new checkpoints. Writes
`benchmarks/results/tactile_place_stages/tactile_place_stages.md`, the raw per-episode numbers as JSON and a
PNG of the stage rates per method.
"""

from __future__ import annotations

import argparse
import json
import shlex
import statistics
import sys
from pathlib import Path

import numpy as np
import torch
from learning_curve import is_complete_checkpoint
from lerobot.envs.utils import preprocess_observation
from lerobot.policies.factory import make_pre_post_processors
from msci_bench.results import (
    add_earlier_results_argument,
    earlier_results_line,
    grouped_bar_chart,
    header_lines,
    write_results,
)
from msci_bench.stats import SIGNIFICANCE, one_sided_fisher_p, theil_sen_slope
from tqdm import tqdm

from lerobot_policy_msci import MsciPolicy
from lerobot_policy_msci.envs.configs import TACTILE_PLACE_FRONT_FEATURE, MsciTactilePlaceEnvConfig
from lerobot_policy_msci.envs.tactile_place import MsciTactilePlaceEnv
from lerobot_policy_msci.envs.tactile_place_expert import TactilePlaceExpert

RESULTS = Path(__file__).parent / "results"
# The observation features the env type gives a policy.
TACTILE_PLACE_FEATURES = frozenset(MsciTactilePlaceEnvConfig().features_map.values()) - {"action"}
LIFT_M = 0.02
NEAR_M = 0.010
STAGES = ("grasped", "lifted", "within_10mm", "within_5mm", "success")
EPISODE_KEYS = frozenset(
    {
        "seed",
        *STAGES,
        "final_error_mm",
        "reach_error_x_mm",
        "reach_error_y_mm",
        "released",
        "in_hand_x_mm",
        "final_error_x_mm",
        "put_down_error_mm",
        "put_down_error_x_mm",
    }
)
EXPERT_ROW = "scripted expert (privileged)"
# (with touch, without): side_by_side.py's touch suite and learning_curve.py's touch variants.
TOUCH_PAIRS = (("vision_tactile", "vision_only"), ("touch_vision_tactile", "touch_vision_only"))
LIFT_TARGET = 0.8  # the touch issue: both inputs lift the box in at least 80 % of the episodes
SLOPE_DRAWS = 1000


class EpisodeStages:
    """The stages one episode has reached so far, updated after each env step; the box's distance to the
    nearest target where the episode ended (max over x and y, as the success test measures it); the
    hand's |x|, |y| distance from the box the first time the hand's centre came down to the box's top; and
    what touch can tell: the box's offset along the fingers (x) in the hand when it was first lifted, beside
    its error and signed x error from the nearest target when it was first put down after that. Placing as if
    the box were centred in the grasp leaves that offset in the x error (slope 1); making up for it removes it
    (slope 0). The put-down's error, not the final one: only success ends an episode, and after a near miss a
    policy may move the box again, outside its demos (they end at the success)."""

    def __init__(self):
        self.reached = dict.fromkeys(STAGES, False)
        self.released = False
        self.final_error_m = float("nan")
        self.final_error_x_m = float("nan")
        # The error and the signed x error where the box was first put down.
        self.put_down_errors_m: tuple[float, float] | None = None
        self.in_hand_x_m: float | None = None
        self.reach_error_m: np.ndarray | None = None
        self.done = False

    def update(self, env: MsciTactilePlaceEnv, terminated: bool) -> None:
        if self.done:
            return
        position, _ = env.box_pose()
        hand = env.hand_position()
        if self.reach_error_m is None and hand[2] <= 2 * env.box_half_size[2]:
            self.reach_error_m = np.abs(hand[:2] - position[:2])
        touching = [bool(env.tactile(name)[0].sum() > 1e-3) for name in ("tactile_left", "tactile_right")]
        bottom = position[2] - env.box_half_size[2]
        reached = self.reached
        reached["grasped"] |= all(touching)
        # Held between the pads: a wild action can fling the box without grasping it.
        reached["lifted"] |= all(touching) and bool(bottom >= LIFT_M)
        if reached["lifted"] and self.in_hand_x_m is None:
            self.in_hand_x_m = float(position[0] - hand[0])
        errors = np.abs(env.targets - position[:2]).max(axis=1)
        nearest = int(errors.argmin())
        error = self.final_error_m = float(errors[nearest])
        error_x = self.final_error_x_m = float(position[0] - env.targets[nearest][0])
        put_down = reached["lifted"] and not any(touching) and abs(bottom) < 0.003
        if put_down and not self.released:
            self.put_down_errors_m = (error, error_x)
        self.released |= bool(put_down)
        reached["within_10mm"] |= bool(put_down and error <= NEAR_M)
        reached["within_5mm"] |= bool(put_down and error <= env.success_tolerance)
        reached["success"] |= bool(terminated)
        self.done = bool(terminated)

    def as_dict(self) -> dict:
        reach = [None, None] if self.reach_error_m is None else [float(1000 * e) for e in self.reach_error_m]
        in_hand = None if self.in_hand_x_m is None else 1000 * self.in_hand_x_m
        put_down = self.put_down_errors_m
        return {
            **self.reached,
            "final_error_mm": 1000 * self.final_error_m,
            "reach_error_x_mm": reach[0],
            "reach_error_y_mm": reach[1],
            "released": self.released,
            "in_hand_x_mm": in_hand,
            "final_error_x_mm": 1000 * self.final_error_x_m,
            "put_down_error_mm": None if put_down is None else 1000 * put_down[0],
            "put_down_error_x_mm": None if put_down is None else 1000 * put_down[1],
        }


def put_down_episodes(episodes: list[dict]) -> list[dict]:
    """The episodes that lifted the box (an in-hand offset was measured) and let go of it."""
    return [e for e in episodes if e["released"] and e["in_hand_x_mm"] is not None]


def offset_carry_over(episodes: list[dict]) -> tuple[float, float, int] | None:
    """Theil-Sen slope (the median of the pairwise slopes) and Spearman correlation of the x error at the first
    put-down on the in-hand x offset, over the episodes that lifted the box and put it down, and their number;
    None for fewer than 3 or no spread in offset. Robust, because a flung box can land metres away."""
    put_down = put_down_episodes(episodes)
    offsets = np.array([e["in_hand_x_mm"] for e in put_down])
    errors = np.array([e["put_down_error_x_mm"] for e in put_down])
    if len(put_down) < 3 or offsets.std() == 0:
        return None
    slope = theil_sen_slope(offsets, errors)
    ranks = [np.argsort(np.argsort(values)) for values in (offsets, errors)]
    return slope, float(np.corrcoef(*ranks)[0, 1]), len(put_down)


def slope_lower_p(a: list[dict], b: list[dict], draws: int = SLOPE_DRAWS) -> float | None:
    """One-sided bootstrap p for "a carries less of the in-hand offset over than b": the share of resamples
    (each input's put-down episodes drawn with replacement, seeded) in which a's slope is not below b's; None
    when either has under 3 put-down episodes."""
    put_down = [put_down_episodes(eps) for eps in (a, b)]
    if min(map(len, put_down)) < 3:
        return None
    rng = np.random.default_rng(0)
    not_below = counted = 0
    for _ in range(draws):
        fits = [
            offset_carry_over([eps[i] for i in rng.integers(len(eps), size=len(eps))]) for eps in put_down
        ]
        if None not in fits:
            not_below += fits[0][0] >= fits[1][0]
            counted += 1
    return not_below / counted if counted else None


def touch_lines(raw: dict[str, dict[int, list[dict]]]) -> list[str]:
    """The touch issue's verdict for each (with touch, without) pair of methods present: touch helps when
    vision + tactile succeeds more often (one-sided Fisher p < SIGNIFICANCE, episodes pooled over the seeds) and
    carries clearly less of the offset over (bootstrap p < SIGNIFICANCE); and whether both lift the box in at
    least LIFT_TARGET of the episodes."""
    lines = []
    for touch, vision in TOUCH_PAIRS:
        if touch not in raw or vision not in raw:
            continue
        pooled = {name: [e for eps in raw[name].values() for e in eps] for name in (touch, vision)}
        hits = {name: sum(e["success"] for e in eps) for name, eps in pooled.items()}
        n = {name: len(eps) for name, eps in pooled.items()}
        lifted = {name: sum(e["lifted"] for e in eps) / len(eps) for name, eps in pooled.items()}
        fits = {name: offset_carry_over(eps) for name, eps in pooled.items()}
        success_p = one_sided_fisher_p(hits[touch], n[touch], hits[vision], n[vision])
        slope_p = slope_lower_p(pooled[touch], pooled[vision])
        helps = success_p < SIGNIFICANCE and slope_p is not None and slope_p < SIGNIFICANCE
        slopes = " vs ".join(
            "n/a" if fits[name] is None else f"{fits[name][0]:.2f}" for name in (touch, vision)
        )
        lines += [
            f"## Does touch help? {touch} against {vision}",
            "",
            f"- {'**met**' if helps else 'not shown'}: touch helps (success higher at one-sided p < "
            f"{SIGNIFICANCE} and the offset slope below at bootstrap p < {SIGNIFICANCE})",
            f"- success {hits[touch]}/{n[touch]} vs {hits[vision]}/{n[vision]} episodes, one-sided Fisher p "
            f"{success_p:.2g}",
            f"- offset carried over (slope) {slopes}, bootstrap one-sided p "
            + ("n/a (under 3 put down)" if slope_p is None else f"{slope_p:.2g}")
            + f" ({SLOPE_DRAWS} resamples)",
            f"- lifted {lifted[touch]:.2f} vs {lifted[vision]:.2f}: "
            + ("met" if min(lifted.values()) >= LIFT_TARGET else "**missed**")
            + f" (both at least {LIFT_TARGET})",
            "",
        ]
    return lines


def observation_batch(observations: list[dict]) -> dict:
    """One observation per env, batched as lerobot-eval batches its vector env's (before the preprocessor)."""
    batch = preprocess_observation(
        {
            "agent_pos": np.stack([o["agent_pos"] for o in observations]),
            "pixels": {
                k: np.stack([o["pixels"][k] for o in observations]) for k in observations[0]["pixels"]
            },
        }
    )
    batch["task"] = [MsciTactilePlaceEnv.task_description] * len(observations)
    return batch


def rollout(checkpoint: Path, seeds: list[int], episode_length: int) -> list[dict]:
    """One batch of episodes, one per env seed, in lockstep; each episode's ``EpisodeStages``."""
    policy = MsciPolicy.from_pretrained(checkpoint).eval()
    unknown = sorted(set(policy.config.input_features) - TACTILE_PLACE_FEATURES)
    if unknown:
        raise SystemExit(
            f"{checkpoint}: inputs {unknown} are not msci_tactile_place features "
            f"{sorted(TACTILE_PLACE_FEATURES)}; is it a tactile_place work dir?"
        )
    preprocessor, postprocessor = make_pre_post_processors(policy.config, pretrained_path=str(checkpoint))
    # The camera at the size the policy was trained on (side_by_side.py --observation-size).
    front = policy.config.input_features.get(TACTILE_PLACE_FRONT_FEATURE)
    camera = (
        {} if front is None else {"observation_height": front.shape[1], "observation_width": front.shape[2]}
    )
    envs = [MsciTactilePlaceEnv(**camera) for _ in seeds]
    observations = [env.reset(seed=seed)[0] for env, seed in zip(envs, seeds, strict=True)]
    policy.reset()
    torch.manual_seed(
        seeds[0]
    )  # the prior's noise, as lerobot-eval's --seed does: a rerun gives the same episodes
    stages = [EpisodeStages() for _ in envs]
    for _ in range(episode_length):
        with torch.inference_mode():
            actions = postprocessor(
                policy.select_action(preprocessor(observation_batch(observations)))
            ).numpy()
        for i, env in enumerate(envs):
            observations[i], _, terminated, _, _ = env.step(actions[i])
            stages[i].update(env, terminated)
        if all(s.done for s in stages):
            break
    for env in envs:
        env.close()
    return [{"seed": seed, **s.as_dict()} for seed, s in zip(seeds, stages, strict=True)]


def expert_rollout(seeds: list[int], episode_length: int) -> list[dict]:
    """The scripted expert's episodes on the same env seeds (its own draws seeded by each env seed)."""
    env, episodes = MsciTactilePlaceEnv(), []
    for seed in seeds:
        env.reset(seed=seed)
        expert, stages = TactilePlaceExpert(np.random.default_rng(seed)), EpisodeStages()
        for _ in range(episode_length):
            stages.update(env, env.step(expert.act(env))[2])
            if stages.done:
                break
        episodes.append({"seed": seed, **stages.as_dict()})
    env.close()
    return episodes


def checkpoints(work: Path, step: int | None = None) -> dict[str, dict[int, Path]]:
    """method -> training seed -> checkpoint: the last one of every finished run in a side-by-side work dir, or
    with ``step`` that step's complete checkpoint of every run in a learning-curve work dir."""
    found: dict[str, dict[int, Path]] = {}
    if step is None:
        runs = [done.parent for done in sorted((work / "train").glob("*/seed*/train_result.json"))]
        pattern = "train/<method>/seed<N>/train_result.json"
    else:
        runs = [
            path.parents[1]
            for path in sorted((work / "train").glob(f"*/seed*/checkpoints/{step:06d}"))
            if is_complete_checkpoint(path)
        ]
        pattern = f"train/<variant>/seed<N>/checkpoints/{step:06d}, complete"
    for run in runs:
        found.setdefault(run.parent.name, {})[int(run.name.removeprefix("seed"))] = (
            run / "checkpoints" / ("last" if step is None else f"{step:06d}") / "pretrained_model"
        )
    if not found:
        raise SystemExit(f"--work-dir {work}: no checkpoints ({pattern})")
    return found


def earlier_episodes(
    paths: list[Path], settings: dict, have: dict[str, dict[int, Path]], parse
) -> dict[str, dict[int, list[dict]]]:
    """The episodes of runs the work dir does not hold (their checkpoints gone) as earlier results files (this
    script's JSON) hold them: method -> training seed -> episodes, each run from the first file that has it.
    Refused unless the file rolled out the same ``settings`` (``parse`` reads its command's)."""
    found: dict[str, dict[int, list[dict]]] = {}
    for path in paths:
        earlier = json.loads(path.read_text())
        recorded = rollout_settings(parse(shlex.split(earlier["command"])[2:]))
        differ = [
            f"{key} {recorded[key]} there, {value} here"
            for key, value in settings.items()
            if recorded[key] != value
        ]
        if differ:
            raise SystemExit(
                f"--earlier-results {path}: rolled out with other settings: " + "; ".join(differ)
            )
        for method, by_seed in earlier["episodes"].items():
            for seed, episodes in by_seed.items():
                if (
                    method == EXPERT_ROW
                    or int(seed) in have.get(method, {})
                    or int(seed) in found.get(method, {})
                ):
                    continue
                if not is_current(episodes):
                    raise SystemExit(
                        f"--earlier-results {path}: {method} seed {seed}'s episodes are an earlier version's"
                    )
                found.setdefault(method, {})[int(seed)] = episodes
    return found


def is_current(episodes: list[dict]) -> bool:
    """Whether stored episodes hold this version's per-episode numbers (an earlier version's are rolled out again
    or refused)."""
    return all(e.keys() == EPISODE_KEYS for e in episodes)


def rollout_settings(args: argparse.Namespace) -> dict:
    """What makes two rollouts of a checkpoint the same episodes."""
    return {
        f"--{name.replace('_', '-')}": getattr(args, name)
        for name in ("step", "episodes", "episode_length", "first_seed", "batch_size")
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--work-dir",
        type=Path,
        required=True,
        help="a tactile_place work dir of side_by_side.py, or of learning_curve.py with --step",
    )
    parser.add_argument(
        "--step", type=int, default=None, help="learning_curve.py work dirs: the checkpoint step to roll out"
    )
    parser.add_argument("--episodes", type=int, default=20, help="per checkpoint")
    parser.add_argument("--batch-size", type=int, default=10, help="episodes run in lockstep")
    parser.add_argument("--episode-length", type=int, default=200)
    parser.add_argument("--first-seed", type=int, default=200_000, help="env seed of the first episode")
    parser.add_argument("--smoke", action="store_true", help="one 20-step episode per checkpoint")
    parser.add_argument("--out", type=Path, default=None)
    add_earlier_results_argument(
        parser, "rolled out with the same --step, --episodes, --episode-length, --first-seed and --batch-size"
    )

    def parse(arguments: list[str] | None) -> argparse.Namespace:
        parsed = parser.parse_args(arguments)
        for name in ("episodes", "batch_size", "episode_length"):
            if getattr(parsed, name) < 1:
                parser.error(f"--{name.replace('_', '-')} must be >= 1, got {getattr(parsed, name)}")
        if parsed.smoke:
            parsed.episodes, parsed.batch_size, parsed.episode_length = 1, 1, 20
        return parsed

    args = parse(argv)
    torch.set_num_threads(1)
    runs = checkpoints(args.work_dir, args.step)
    earlier = earlier_episodes(args.earlier_results, rollout_settings(args), runs, parse)
    seeds = list(range(args.first_seed, args.first_seed + args.episodes))
    batches = [seeds[i : i + args.batch_size] for i in range(0, len(seeds), args.batch_size)]
    raw: dict[str, dict[int, list[dict]]] = {}
    with tqdm(total=sum(map(len, runs.values())) * len(batches), desc="rollout batches") as bar:
        for method, by_seed in runs.items():
            for train_seed, checkpoint in by_seed.items():
                # Kept in the run's dir (side by side) or the checkpoint's (a learning curve), deleted with it
                # when the runner retrains, so a rerun only rolls out the checkpoints that are new.
                done = (checkpoint.parents[2] if args.step is None else checkpoint.parent) / (
                    f"stages_{args.episodes}x{args.episode_length}_from{seeds[0]}_batch{args.batch_size}.json"
                )
                cached = json.loads(done.read_text()) if done.is_file() else []
                # An earlier version's file (other per-episode numbers) is rolled out again.
                if cached and is_current(cached):
                    episodes = cached
                    bar.update(len(batches))
                else:
                    episodes = []
                    for batch in batches:
                        episodes += rollout(checkpoint, batch, args.episode_length)
                        bar.update()
                    done.write_text(json.dumps(episodes))
                raw.setdefault(method, {})[train_seed] = episodes
    for method, by_seed in earlier.items():
        raw[method] = dict(sorted({**raw.get(method, {}), **by_seed}.items()))
    raw[EXPERT_ROW] = {0: expert_rollout(seeds, args.episode_length)}

    def rate(episodes: list[dict], stage: str) -> float:
        return sum(e[stage] for e in episodes) / len(episodes)

    rows, plotted = [], {}
    for method, by_seed in raw.items():
        per_seed = {stage: [rate(eps, stage) for eps in by_seed.values()] for stage in STAGES}
        plotted[method] = {stage: statistics.fmean(values) for stage, values in per_seed.items()}
        episodes = [e for eps in by_seed.values() for e in eps]
        lifted_errors = [e["final_error_mm"] for e in episodes if e["lifted"]]
        median_error = f"{statistics.median(lifted_errors):.1f}" if lifted_errors else "n/a (none lifted)"
        put_down_errors = [e["put_down_error_mm"] for e in put_down_episodes(episodes)]
        median_put_down = (
            f"{statistics.median(put_down_errors):.1f} ({len(put_down_errors)})"
            if put_down_errors
            else "n/a (none put down)"
        )
        came_down = [e for e in episodes if e["reach_error_x_mm"] is not None]
        reach = (
            (
                " / ".join(
                    f"{statistics.median(e[f'reach_error_{axis}_mm'] for e in came_down):.1f}"
                    for axis in "xy"
                )
                + f" ({len(came_down)})"
            )
            if came_down
            else "n/a (never came down)"
        )
        carry = offset_carry_over(episodes)
        carry_cell = (
            "n/a (under 3 put down)" if carry is None else f"{carry[0]:.2f}, {carry[1]:.2f} ({carry[2]})"
        )
        cells = [" ".join(f"{v:.2f}" for v in per_seed[stage]) for stage in STAGES]
        seeds_cell = "-" if method == EXPERT_ROW else len(by_seed)
        rows.append(
            f"| {method} | {seeds_cell} | "
            + " | ".join(cells)
            + f" | {median_error} | {median_put_down} | {reach} | {carry_cell} |"
        )
    out = args.out or RESULTS / "tactile_place_stages" / (
        "tactile_place_stages" + ("_smoke" if args.smoke else "") + ".md"
    )
    command = "python benchmarks/tactile_place_stages.py " + shlex.join(
        argv if argv is not None else sys.argv[1:]
    )
    lines = header_lines(
        "Tactile place: the stages learned policies reach",
        args.smoke,
        command,
        [
            (
                f"checkpoints: every finished run in `{args.work_dir}` (its side-by-side results file gives their "
                "training)"
                if args.step is None
                else f"checkpoints: step {args.step} of every run in `{args.work_dir}` (its learning-curve results "
                "file gives their training)"
            ),
            f"{args.episodes} episodes of at most {args.episode_length} steps per checkpoint, env seeds "
            f"{seeds[0]}..{seeds[-1]}, {args.batch_size} in lockstep, 1 torch thread",
            *earlier_results_line(args.earlier_results, earlier),
        ],
    ) + [
        "Rate of episodes that reached each stage, one value per training seed (in seed order). Lifted: the",
        f"box held between both pads with its bottom {LIFT_M * 100:.0f} cm above the table. Within 10 / 5 mm: after",
        "lifting, the box rested released with its centre that close to a target's (max over x and y). The placement",
        "error columns: the median final error over all seeds' episodes that lifted the box, and the median error",
        "when first put down after lifting (their number in brackets; only success ends an episode, so a policy",
        "may move the box again after a near miss). Reach error: the",
        "hand's |x| and |y| distance from the box when its centre first came down to the box's top, median over",
        "the episodes that came down (their number in brackets); the expert grasps at a random offset of up to",
        "+-12 mm along x on purpose, and the box's half-width along y is 12-20 mm. Offset carried over: what",
        "touch can tell. Over the episodes that lifted the box and put it down (their number in brackets), the",
        "Theil-Sen slope and the Spearman correlation of the box's signed x error from the nearest target when",
        "first put down on its x offset in the hand when first lifted: 1 places as if the box were centred in the",
        "grasp, 0 makes up for the offset, as the privileged expert does.",
        "",
        "| method | seeds | "
        + " | ".join(STAGES)
        + " | final error when lifted, median (mm) | error when put down, median (mm) (n)"
        " | reach error x / y, median (mm)"
        " | offset carried over: slope, r (n) |",
        "|---|---|" + "---|" * (len(STAGES) + 4),
        *rows,
        "",
        *touch_lines(raw),
        f"Plot: `{out.with_suffix('').name}.png` (mean over the seeds).",
    ]
    write_results(out, lines, {"command": command, "episodes": raw})
    grouped_bar_chart(
        plotted,
        "share of episodes",
        "tactile place: stages reached (mean over training seeds)",
        out.with_suffix(".png"),
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
