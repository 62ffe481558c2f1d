"""Learning curves on Kitchen (one subtask, or the four-subtask chain with --num-subtasks 4), on LeRobot's PushT
(--task pusht, state observations) or on tactile place (--task tactile_place, camera + finger pads + state):
success against training wall-clock and steps, with the stock CLIs.

    python benchmarks/learning_curve.py --variants demo fast --seeds 0 1 2 --steps 8000 --save-every 1000
    python benchmarks/learning_curve.py --task pusht --variants demo_all_frames_state_range --demo-episodes 100
    python benchmarks/learning_curve.py --task tactile_place --variants touch_vision_tactile touch_vision_only \
        --batch-size 16 --demo-episodes 100
    python benchmarks/learning_curve.py --smoke      # a minute or two; what the test suite runs

Each variant and seed is one `lerobot-train` run (`make demo`'s settings plus the variant's arguments) that
saves a checkpoint every `--save-every` steps; every checkpoint is scored with `lerobot-eval` on evaluation
seeds that no setting was chosen on (`--eval-seed`, 200,000 + training seed by default). Variants that keep a
moving average of the weights are scored with it and, at the checkpoints `--online-at` names, also with the
online weights (the same checkpoint with the average left out), a paired comparison from one training.

The minutes of a checkpoint are the training process's wall-clock until that checkpoint was written, start-up
included, summed over resumed segments. Runs are resumable: an interrupted training resumes from its newest
complete checkpoint (a half-written one is deleted first, never reused), and a finished evaluation is reused
only for the same lerobot-eval arguments. `--train-minutes` gives each training a wall-clock budget too: a run
that reaches it stops at its newest complete checkpoint, which is then scored. Writes `<out>.md` (curve and
time-to-mastery tables), `<out>.json` (raw numbers) and PNG plots of success against minutes and against steps.
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import subprocess
import time
from concurrent.futures import FIRST_EXCEPTION, ThreadPoolExecutor, wait
from dataclasses import dataclass, replace
from pathlib import Path

from msci_bench.overrides import policy_config
from msci_bench.results import (
    add_earlier_results_argument,
    command_line,
    earlier_results_line,
    header_lines,
    line_chart,
    write_results,
)
from msci_bench.runs import BIN, run_cli, run_logged
from msci_bench.suites import DIFFUSION_SIZE, MEANFLOW_LOGIT_NORMAL, TOUCH_METHODS
from msci_bench.tasks import KITCHEN_ENV_ARGS, KITCHEN_SUBTASKS, TASKS, episode_successes, task_metrics
from safetensors import safe_open
from safetensors.torch import load_file, save_file
from tqdm import tqdm

from lerobot_policy_msci.envs.kitchen import ACTION_MODES, DEFAULT_ACTION_MODE, SUBTASKS, check_subtask_order
from lerobot_policy_msci.envs.pusht_expert import PUSHT_TOP_K

RESULTS = Path(__file__).parent / "results"
PUSHT_TASK = "pusht"
TACTILE_TASK = "tactile_place"
CURVE_TASKS = (*KITCHEN_SUBTASKS, PUSHT_TASK, TACTILE_TASK)
# Tactile place's camera: 64 x 64 trains in about half the time of the env's 96 x 96
# (results/side_by_side_tactile_place_touch).
TOUCH_OBSERVATION_SIZE = 64
# `make demo`'s lerobot-train settings (examples/demo.sh) until 2026-12-19, the base of every variant, so that the
# results measured on them still reproduce; make demo now trains as `demo_all_frames_state_range` (tested).
DEMO_TRAIN_ARGS = (
    "--policy.type=msci",
    "--policy.hidden_dim=128",
    "--policy.num_heads=4",
    "--policy.obs_token_dim=128",
    "--policy.fusion_num_layers=1",
    "--policy.use_aga=false",
    "--policy.consistency_loss_reduction=mean",
    "--policy.optimizer_lr=5e-4",
    "--policy.scheduler_warmup_steps=200",
    "--policy.n_action_steps=1",
)


@dataclass(frozen=True)
class Variant:
    train_args: tuple[str, ...]
    description: str
    base: tuple[str, ...] = DEMO_TRAIN_ARGS  # another policy's settings for the baselines that are not msci
    # The one task the variant's inputs fit (None: the state tasks, Kitchen and PushT).
    task: str | None = None

    @property
    def has_ema(self) -> bool:
        return getattr(policy_config([*self.base, *self.train_args]), "use_ema_weights", False)

    @property
    def is_msci(self) -> bool:
        return policy_config(self.base).type == "msci"

    def fits(self, task: str) -> bool:
        """Whether the variant's inputs are the task's: tactile place's images, or the state tasks' states."""
        return (self.task == TACTILE_TASK) == (task == TACTILE_TASK)

    @property
    def arguments(self) -> str:
        """The variant's lerobot-train arguments as the results files show them: those added to its task's
        base settings, or the other policy's base and those added to it."""
        added = " ".join(self.train_args) or "(none)"
        if self.base != base_settings(self.task)[0]:
            return f"instead of the base: {' '.join(self.base)}; added: {added}"
        return added


ONE_OBS = ("--policy.n_obs_steps=1",)
FAST = (*ONE_OBS, "--policy.actions_per_token=2")
EMA = ("--policy.use_ema_weights=true",)
# Every frame a training sample: the demos end at the success, which Diffusion Policy's 7 dropped frames held.
ALL_FRAMES = ("--policy.drop_n_last_frames=0",)
# Min-max state ranges of at least 0.05: object joints no demo moves are not stretched to full-scale noise.
STATE_RANGE = ("--policy.min_state_range=0.05",)
# What make demo adds to DEMO_TRAIN_ARGS for its slide-cabinet demos (examples/demo.sh).
RECIPE = (*ALL_FRAMES, *STATE_RANGE)
# make demo's AdamW with the learning rate held at its peak after the warm-up (stock lerobot-train options; a
# decay to 5e-4 is no decay), so that a checkpoint mid-run is what a shorter run would end with.
CONSTANT_LR = (
    "--use_policy_training_preset=false",
    "--optimizer.type=adamw",
    "--optimizer.lr=5e-4",
    "--optimizer.betas=[0.95,0.999]",
    "--optimizer.weight_decay=1e-6",
    "--optimizer.grad_clip_norm=10",
    "--scheduler.type=cosine_decay_with_warmup",
    "--scheduler.num_warmup_steps=200",
    "--scheduler.num_decay_steps=1",
    "--scheduler.peak_lr=5e-4",
    "--scheduler.decay_lr=5e-4",
)
# The touch suite's settings (results/side_by_side_tactile_place_touch): learning rate 1e-4, at which the camera's
# ResNet-18 trained from scratch keeps image-dependent features (5e-4 collapses them,
# results/vision_sensitivity/vision_sensitivity_lr.md); one observation step and 4 actions of each chunk; the
# finger pads' 16 x 16 force maps upsampled to 32 x 32 (a quarter of the default 64's ResNet cost); the trunks'
# gradients centred over the batch, without which the camera's trunk collapses in most seeds (findings 2026-12-24;
# the default since, named here so that the runs trained before it became one keep their command).
TOUCH_TRAIN_ARGS = (
    *(
        arg
        for arg in DEMO_TRAIN_ARGS
        if not arg.startswith(("--policy.optimizer_lr=", "--policy.n_action_steps="))
    ),
    "--policy.optimizer_lr=1e-4",
    "--policy.n_obs_steps=1",
    "--policy.n_action_steps=4",
    "--policy.tactile_min_size=32",
    "--policy.center_trunk_gradients=true",
)
VARIANTS = {
    "demo": Variant((), "make demo's settings"),
    "demo_ema": Variant(EMA, "make demo's settings, moving average of the weights"),
    "demo_state_range": Variant(
        STATE_RANGE,
        "make demo's settings, state ranges of at least 0.05 (object joints no demo moves are not stretched)",
    ),
    "demo_all_frames": Variant(ALL_FRAMES, "make demo's settings, every frame a training sample"),
    "demo_all_frames_state_range": Variant(
        RECIPE,
        "make demo's settings, every frame, state ranges of at least 0.05",
    ),
    # Diffusion Policy's replanning: 8 actions of each chunk before the next (n_action_steps only sets inference).
    "recipe_chunk8": Variant(
        (*RECIPE, "--policy.n_action_steps=8"),
        "make demo's recipe (every frame, state ranges of at least 0.05), 8 actions of each chunk executed",
    ),
    "demo_all_frames_ema": Variant(
        (*ALL_FRAMES, *EMA), "make demo's settings, every frame, moving average of the weights"
    ),
    # The methods of the mastery issue's target 4 on make demo's current recipe (every frame, widened state ranges).
    "recipe_paper": Variant(
        (*RECIPE, "--policy.use_aga=true", "--policy.consistency_loss_reduction=sum"),
        "the paper's method on make demo's network and recipe: AGA, L_MC summed over j",
    ),
    "recipe_shortcut": Variant(
        (*RECIPE, "--policy.consistency_schedule=2"),
        "the Shortcut baseline (2-step targets), make demo's recipe",
    ),
    "recipe_flow_matching": Variant(
        (*RECIPE, "--policy.training_objective=flow_matching"), "plain flow matching, make demo's recipe"
    ),
    "recipe_meanflow": Variant(
        (*RECIPE, *MEANFLOW_LOGIT_NORMAL), "MeanFlow with its paper's logit-normal times, make demo's recipe"
    ),
    # MeanFlow at its own paper's learning rate (and the plugin's default) instead of make demo's 5e-4.
    "recipe_meanflow_lr_1e-4": Variant(
        (*RECIPE, *MEANFLOW_LOGIT_NORMAL, "--policy.optimizer_lr=1e-4"),
        "MeanFlow at learning rate 1e-4 (its paper's), make demo's recipe",
    ),
    # MeanFlow with its ablation's uniform times, which draw the one-step query's long steps 40x as often.
    "recipe_meanflow_uniform_times": Variant(
        (*RECIPE, "--policy.training_objective=meanflow", "--policy.meanflow_time_distribution=uniform"),
        "MeanFlow with uniform times (its paper's ablation), make demo's recipe",
    ),
    # Touch against vision only (the tactile issue): the same demos, the tactile images excluded from one.
    "touch_vision_tactile": Variant(
        RECIPE,
        "front camera + both finger pads' force maps + state; make demo's recipe at the touch settings",
        TOUCH_TRAIN_ARGS,
        TACTILE_TASK,
    ),
    "touch_vision_only": Variant(
        (*RECIPE, TOUCH_METHODS["vision_only"].train_args[-1]),
        "front camera + state (the tactile images excluded); the same settings",
        TOUCH_TRAIN_ARGS,
        TACTILE_TASK,
    ),
    "one_obs": Variant(ONE_OBS, "one observation step (no history window to load; what RTC requires)"),
    "one_obs_ema": Variant((*ONE_OBS, *EMA), "one observation step, moving average of the weights"),
    "fast": Variant(FAST, "one observation step (no history window to load), two actions per token"),
    "fast_ema": Variant((*FAST, *EMA), "fast, moving average of the weights"),
    # The other methods on the same network, one observation step and schedule (AGA is off in the base).
    "one_obs_shortcut": Variant(
        (*ONE_OBS, "--policy.consistency_schedule=2"),
        "the paper's Shortcut baseline: 2-step consistency targets",
    ),
    "one_obs_flow_matching": Variant(
        (*ONE_OBS, "--policy.training_objective=flow_matching"), "plain flow matching, Euler at d = 0"
    ),
    "one_obs_meanflow": Variant(
        (*ONE_OBS, *MEANFLOW_LOGIT_NORMAL),
        "MeanFlow's average-velocity objective, its paper's logit-normal times",
    ),
    "one_obs_ema_const": Variant(
        (*ONE_OBS, *EMA, *CONSTANT_LR),
        "one observation step, moving average of the weights, learning rate constant after the warm-up",
    ),
    # LeRobot's own policy with its own defaults (two observation frames, 8 actions of each 16-step chunk, its
    # AdamW preset); lerobot-eval samples it with DDPM's 100 steps.
    "diffusion": Variant((), "LeRobot's diffusion policy, its defaults, U-Net sized to msci", DIFFUSION_SIZE),
    # Target 4's diffusion: make demo's recipe but the widened state ranges, which LeRobot's normalizer lacks.
    "diffusion_all_frames": Variant(
        ALL_FRAMES, "LeRobot's diffusion policy, sized to msci, every frame", DIFFUSION_SIZE
    ),
}
THRESHOLDS = (0.5, 0.8, 0.95)
# PushT's mean max coverage: the mastery issue's target 3 is 0.9 (Diffusion Policy's state policy scores 0.95).
COVERAGE_THRESHOLDS = (0.5, 0.8, 0.9)
DEFAULT_EVAL_SEED = 200_000
# A budget's success is the mean over its last checkpoints, not the best one (Diffusion Policy averages its last 10).
FINAL_POINTS = 3


@dataclass
class Budget:
    steps: int
    save_every: int
    batch_size: int
    demo_episodes: int
    eval_episodes: int
    eval_batch_size: int
    num_workers: int
    extra_train_args: tuple[str, ...] = ()
    episode_length: int = 200
    device: str = "cpu"  # where lerobot-train and lerobot-eval run
    demo_action_noise: float = 0.0  # msci-record-demos --action-noise (DART)
    action_mode: str = DEFAULT_ACTION_MODE  # the demos' and the env's --action-mode
    demo_subtasks: tuple[str, ...] = ()  # msci-record-demos --subtasks, the expert's order (none: random)
    # A CURVE_TASKS name: Kitchen (one subtask or the chain), PushT or tactile place.
    task: str = "kitchen_one_subtask"
    demo_expert_top_k: int = PUSHT_TOP_K  # PushT: msci-record-demos --expert-top-k
    observation_size: int = TOUCH_OBSERVATION_SIZE  # tactile place: the front camera's width and height
    # Each training's wall-clock budget over all its segments (None: until its steps): a run that reaches it
    # stops, and its complete checkpoints are scored, the newest one included.
    train_minutes: float | None = None

    def __post_init__(self):
        if self.task not in CURVE_TASKS:
            raise ValueError(f"Budget.task: expected one of {list(CURVE_TASKS)}, got {self.task!r}")

    @property
    def pusht(self) -> bool:
        return self.task == PUSHT_TASK

    @property
    def num_subtasks(self) -> int:
        """Subtasks an episode asks for (Kitchen's --env.num_subtasks; PushT's demos record 1)."""
        return KITCHEN_SUBTASKS.get(self.task, 1)

    @property
    def metric(self) -> str:
        """The success measure: Kitchen's p<num_subtasks> (the fraction of episodes that complete the whole
        task) or PushT's mean max coverage."""
        return TASKS[self.task].headline

    @property
    def thresholds(self) -> tuple[float, ...]:
        return COVERAGE_THRESHOLDS if self.pusht else THRESHOLDS

    @property
    def env_args(self) -> tuple[str, ...]:
        """lerobot-eval's env arguments but the action mode (Kitchen's as before PushT, so cached scores match)."""
        if self.task == TACTILE_TASK:
            size = self.observation_size
            return (
                *TASKS[TACTILE_TASK].env_args,
                f"--env.observation_width={size}",
                f"--env.observation_height={size}",
            )
        if self.pusht:
            return TASKS[PUSHT_TASK].env_args
        return (*KITCHEN_ENV_ARGS, f"--env.num_subtasks={self.num_subtasks}")


SMOKE = Budget(
    steps=4,
    save_every=2,
    batch_size=4,
    demo_episodes=2,
    eval_episodes=1,
    eval_batch_size=1,
    num_workers=0,
    extra_train_args=("--policy.horizon=8", "--policy.n_action_steps=4", "--policy.drop_n_last_frames=3"),
    episode_length=20,
)

# What a complete lerobot-train checkpoint holds; a directory missing any of these was cut off while written.
CHECKPOINT_FILES = (
    "pretrained_model/config.json",
    "pretrained_model/model.safetensors",
    "pretrained_model/train_config.json",
    "training_state/training_step.json",
    "training_state/optimizer_state.safetensors",
)


def is_complete_checkpoint(path: Path) -> bool:
    """Every file written, and the weights' safetensors header readable (a truncated file is not)."""
    if not all((path / name).is_file() for name in CHECKPOINT_FILES):
        return False
    try:
        with safe_open(str(path / "pretrained_model" / "model.safetensors"), "pt") as weights:
            for key in weights.keys():  # noqa: SIM118 - safe_open has keys(), not iteration
                weights.get_slice(key)
        json.loads((path / "training_state" / "training_step.json").read_text())
    except Exception:  # noqa: BLE001 - any read error means the checkpoint is not usable
        return False
    return True


def checkpoints(run_dir: Path) -> dict[int, Path]:
    """The run's checkpoint directories by step (the `last` link excluded)."""
    root = run_dir / "checkpoints"
    if not root.is_dir():
        return {}
    return {int(p.name): p for p in root.iterdir() if p.name.isdigit() and not p.is_symlink()}


def drop_partial_checkpoints(run_dir: Path) -> int | None:
    """Delete the checkpoints that are not complete and point `last` at the newest complete one; returns its step."""
    found = checkpoints(run_dir)
    for path in found.values():
        if not is_complete_checkpoint(path):
            shutil.rmtree(path)
    complete = sorted(step for step, path in found.items() if path.exists())
    last = run_dir / "checkpoints" / "last"
    if last.is_symlink() or last.exists():
        last.unlink()
    if not complete:
        return None
    last.symlink_to(found[complete[-1]].name)
    return complete[-1]


def train_command(variant: Variant, seed: int, demos: Path, run_dir: Path, budget: Budget) -> list[str]:
    return [
        str(BIN / "lerobot-train"),
        f"--dataset.repo_id={demo_repo_id(budget.task)}",
        f"--dataset.root={demos}",
        *variant.base,
        *variant.train_args,
        *([f"--policy.consistency_schedule_steps={budget.steps}"] if variant.is_msci else []),
        "--policy.push_to_hub=false",
        f"--policy.device={budget.device}",
        f"--steps={budget.steps}",
        f"--batch_size={budget.batch_size}",
        f"--save_freq={budget.save_every}",
        "--log_freq=100",
        f"--num_workers={budget.num_workers}",
        "--wandb.enable=false",
        f"--seed={seed}",
        f"--output_dir={run_dir}",
        *budget.extra_train_args,
    ]


def train(
    name: str,
    variant: Variant,
    seed: int,
    demos: Path,
    work: Path,
    budget: Budget,
    threads: int,
    resume: bool = True,
) -> dict:
    """Train (or resume, or reuse) one run; returns {step: training seconds until that checkpoint}. Without
    ``resume`` an unfinished run is left where it stopped and only its complete checkpoints are returned."""
    run_dir = work / "train" / name / f"seed{seed}"
    timing_file = timing_path(work, name, seed)
    cmd = train_command(variant, seed, demos, run_dir, budget)
    if not resume and not timing_file.is_file():
        return {}  # never trained: reported as unfinished at step 0
    timing = (
        json.loads(timing_file.read_text()) if timing_file.is_file() else {"command": cmd, "segments": []}
    )
    if timing["command"][1:] != cmd[1:]:  # the same arguments; the executable's path may differ
        raise SystemExit(
            f"{run_dir} was trained by another command than this invocation's; use another "
            f"--work-dir or delete it.\n  run: {' '.join(timing['command'])}\n  now: {' '.join(cmd)}"
        )
    recover_interrupted_segments(timing, run_dir)
    resume_step = drop_partial_checkpoints(run_dir)
    offset = checkpoint_seconds(timing).get(resume_step, 0.0) if resume_step else 0.0
    time_left = None if budget.train_minutes is None else budget.train_minutes * 60 - offset
    if resume and resume_step != budget.steps and (time_left is None or time_left > 0):
        if resume_step is None:
            shutil.rmtree(run_dir, ignore_errors=True)
            run_cmd = cmd
        else:
            config = run_dir / "checkpoints" / "last" / "pretrained_model" / "train_config.json"
            run_cmd = [str(BIN / "lerobot-train"), f"--config_path={config}", "--resume=true"]
        log = run_dir.parent / f"seed{seed}.train{len(timing['segments'])}.log"
        # The segment is on disk before it runs (checkpoints None until it ends), so that a runner killed
        # before it could record its checkpoints' times leaves enough to recover them.
        segment = {
            "start": time.time(),
            "offset_s": offset,
            "resume_step": resume_step,
            "threads": threads,
            "checkpoints": None,
        }
        timing["segments"].append(segment)
        run_dir.parent.mkdir(parents=True, exist_ok=True)
        timing_file.write_text(json.dumps(timing, indent=1))
        try:
            run_cli(run_cmd, log, threads=threads, timeout=time_left)
        except subprocess.TimeoutExpired:
            # The budget ran out: the run ends at its newest complete checkpoint.
            drop_partial_checkpoints(run_dir)
        finally:
            # Checkpoints written before a failure or an interruption keep their times.
            segment["checkpoints"] = segment_checkpoint_seconds(run_dir, segment)
            timing_file.write_text(json.dumps(timing, indent=1))
    return checkpoint_seconds(timing)


def timing_path(work: Path, name: str, seed: int) -> Path:
    """A run's training segments and checkpoint times; the work dir holds the run once it exists."""
    return work / "train" / name / f"seed{seed}.timing.json"


def training_threads(work: Path, name: str, seed: int) -> list[int | None]:
    """The torch threads each training segment of a run had (None: a segment from before they were recorded)."""
    timing = json.loads(timing_path(work, name, seed).read_text())
    return [segment.get("threads") for segment in timing["segments"]]


def segment_checkpoint_seconds(run_dir: Path, segment: dict, until: int | None = None) -> dict[str, float]:
    """Training seconds until each complete checkpoint that a training segment wrote (the steps after its
    resume step, up to ``until``): its offset plus the weights' write time after the segment's start."""
    after = segment["resume_step"] or 0
    return {
        str(step): segment["offset_s"]
        + (path / "pretrained_model" / "model.safetensors").stat().st_mtime
        - segment["start"]
        for step, path in sorted(checkpoints(run_dir).items())
        if after < step and (until is None or step <= until) and is_complete_checkpoint(path)
    }


def recover_interrupted_segments(timing: dict, run_dir: Path) -> None:
    """Fill in the checkpoint times of segments whose runner was killed before it recorded them."""
    segments = timing["segments"]
    for i, segment in enumerate(segments):
        if segment["checkpoints"] is not None:
            continue
        later = segments[i + 1] if i + 1 < len(segments) else None
        if later is None:
            segment["checkpoints"] = segment_checkpoint_seconds(run_dir, segment)
        elif later["resume_step"] is None:  # restarted from scratch: its checkpoints are gone
            segment["checkpoints"] = {}
        else:
            segment["checkpoints"] = segment_checkpoint_seconds(run_dir, segment, later["resume_step"])


def checkpoint_seconds(timing: dict) -> dict[int, float]:
    return {int(step): s for segment in timing["segments"] for step, s in segment["checkpoints"].items()}


def online_weights(checkpoint: Path) -> Path:
    """A copy of a moving-average checkpoint's policy that acts with the online weights (the average left out)."""
    target = checkpoint.parent / "pretrained_model_online"
    if (target / "model.safetensors").is_file():
        return target
    tmp = checkpoint.parent / "pretrained_model_online.tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    shutil.copytree(checkpoint, tmp)
    state = load_file(str(checkpoint / "model.safetensors"))
    save_file({k: v for k, v in state.items() if not k.startswith("ema.")}, str(tmp / "model.safetensors"))
    config = json.loads((tmp / "config.json").read_text())
    config["use_ema_weights"] = False
    (tmp / "config.json").write_text(json.dumps(config, indent=4))
    tmp.rename(target)
    return target


def evaluate(
    policy_dir: Path,
    out_dir: Path,
    eval_seed: int,
    budget: Budget,
    threads: int,
    policy_args: tuple[str, ...] = (),
) -> dict:
    """lerobot-eval of one checkpoint (``policy_args``: inference overrides such as --policy.n_action_steps=8),
    or its cached result when it was run with the same arguments."""
    cmd = [
        str(BIN / "lerobot-eval"),
        f"--policy.path={policy_dir}",
        *budget.env_args,
        f"--env.episode_length={budget.episode_length}",
        f"--eval.n_episodes={budget.eval_episodes}",
        f"--eval.batch_size={budget.eval_batch_size}",
        f"--policy.device={budget.device}",
        # Named only when not the default, so that evaluations cached before the option existed are reused.
        *([f"--env.action_mode={budget.action_mode}"] if budget.action_mode != DEFAULT_ACTION_MODE else []),
        *policy_args,
        f"--seed={eval_seed}",
        f"--output_dir={out_dir}",
    ]
    done = out_dir / "eval_result.json"
    if done.is_file() and json.loads(done.read_text())["command"][1:] == cmd[1:]:
        return json.loads(done.read_text())
    shutil.rmtree(out_dir, ignore_errors=True)
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    seconds, _ = run_logged(cmd, out_dir.parent / f"{out_dir.name}.eval.log", threads)
    eval_info = json.loads((out_dir / "eval_info.json").read_text())
    successes = episode_successes(eval_info)
    result = {
        "eval_s": seconds,
        "episodes": len(successes),
        "successes": sum(successes),
        **task_metrics(budget.task, eval_info),
        "command": cmd,
    }
    done.write_text(json.dumps(result, indent=1))
    return result


def earlier_points(
    paths: list[Path], budgets: dict[str, Budget], runs: list[tuple[str, int]], eval_seed: int
) -> dict[tuple[str, int], list[tuple[int, float, dict]]]:
    """The scored checkpoints of ``runs`` as earlier results files (this script's JSON) hold them, for runs whose
    work dir is gone: (label, seed) -> [(step, minutes, result)], each run from the first file that has it.
    Refused unless the file's budget for the variant and the run's evaluation seed are this invocation's."""
    found: dict[tuple[str, int], list[tuple[int, float, dict]]] = {}
    for path in paths:
        earlier = json.loads(path.read_text())
        have = {(label.split(" ")[0], seed) for label, seed in found}
        rows_by_run: dict[tuple[str, int], list[tuple[str, int, dict]]] = {}
        for label, by_step in earlier["points"].items():
            for step, rows in by_step.items():
                for row in rows:
                    run = (label.split(" ")[0], row["seed"])
                    if run in runs and run not in have:
                        rows_by_run.setdefault(run, []).append((label, int(step), row))
        for (name, seed), rows in rows_by_run.items():
            wanted, recorded = json.loads(json.dumps(vars(budgets[name]))), earlier["budgets"][name]
            differ = [
                f"{key} {recorded.get(key)!r} there, {wanted.get(key)!r} here"
                for key in sorted(wanted.keys() | recorded.keys())
                if recorded.get(key) != wanted.get(key)
            ]
            if differ:
                raise SystemExit(f"--earlier-results {path}: {name}'s budget differs: " + "; ".join(differ))
            recorded_args = earlier.get("train_args", {}).get(name)
            if recorded_args != variant_train_args(name):
                raise SystemExit(
                    f"--earlier-results {path}: {name} was trained with other settings: "
                    f"{recorded_args or 'none recorded (a file from before they were kept)'} there, "
                    f"{variant_train_args(name)} here"
                )
            for label, step, row in rows:
                scored_with = next(arg for arg in row["command"] if arg.startswith("--seed="))
                if scored_with != f"--seed={eval_seed + seed}":
                    raise SystemExit(
                        f"--earlier-results {path}: {label} seed {seed} was scored with lerobot-eval "
                        f"{scored_with}, not --seed={eval_seed + seed} (--eval-seed {eval_seed} + training seed)"
                    )
                result = {key: value for key, value in row.items() if key not in ("seed", "minutes")}
                found.setdefault((label, seed), []).append((step, row["minutes"], result))
    return found


def variant_train_args(name: str) -> list[str]:
    """The lerobot-train settings of a variant (its base's and its own), as results files record them."""
    return [*VARIANTS[name].base, *VARIANTS[name].train_args]


def base_settings(task: str | None) -> tuple[tuple[str, ...], str]:
    """The lerobot-train settings a task's variants add to (None: the state tasks'), and what the results files
    call them."""
    if task == TACTILE_TASK:
        return TOUCH_TRAIN_ARGS, "the touch settings"
    return DEMO_TRAIN_ARGS, "`make demo`"


def curve_task(task: str, num_subtasks: int) -> str:
    """The CURVE_TASKS name of a --task (as demos.json records it too): Kitchen's is the Kitchen task whose
    episodes ask for ``num_subtasks`` subtasks."""
    if task != "kitchen":
        return task
    return next(name for name, count in KITCHEN_SUBTASKS.items() if count == num_subtasks)


def demo_repo_id(task: str) -> str:
    """The repo id a work dir's demos are recorded, trained and read under."""
    return f"local/{task}_curve"


def record_demos(work: Path, budget: Budget) -> Path:
    """The work dir's demos, recorded once: into a temporary folder that becomes ``demos`` only when the
    recording has finished, with its settings beside it; a work dir whose demos were recorded with other
    settings is refused (demos from before the settings were kept are reused as they are)."""
    root, settings_file = work / "demos", work / "demos.json"
    settings = {
        "episodes": budget.demo_episodes,
        "action_noise": budget.demo_action_noise,
        "action_mode": budget.action_mode,
        "subtasks": list(budget.demo_subtasks),
        "num_subtasks": budget.num_subtasks,
        "task": "kitchen" if budget.task in KITCHEN_SUBTASKS else budget.task,
        **({"expert_top_k": budget.demo_expert_top_k} if budget.pusht else {}),
        **({"observation_size": budget.observation_size} if budget.task == TACTILE_TASK else {}),
    }
    recorded = recorded_demo_settings(work)
    if recorded is not None and recorded != settings:
        raise SystemExit(
            f"{root} holds demos recorded with {settings_file.read_text()}, not {settings}; use another "
            "--work-dir or delete it"
        )
    if not (root / "meta" / "info.json").is_file():
        work.mkdir(parents=True, exist_ok=True)
        partial = work / "demos.partial"
        shutil.rmtree(partial, ignore_errors=True)
        run_logged(
            [
                str(BIN / "msci-record-demos"),
                *record_args(budget),
                "--episodes",
                str(budget.demo_episodes),
                "--root",
                str(partial),
                "--repo-id",
                demo_repo_id(budget.task),
            ],
            work / "record.log",
            threads=1,
        )
        partial.rename(root)
    if not settings_file.is_file():
        settings_file.write_text(json.dumps(settings))
    return root


def record_args(budget: Budget) -> list[str]:
    """msci-record-demos' task arguments for the budget's demos (all but the episodes and the folders)."""
    if budget.task == TACTILE_TASK:
        return [*TASKS[TACTILE_TASK].record_args, "--observation-size", str(budget.observation_size)]
    if budget.pusht:
        # Named only when not the default, so that the demos recorded before the option existed are reused.
        top_k = budget.demo_expert_top_k
        return [
            *TASKS[PUSHT_TASK].record_args,
            *(["--expert-top-k", str(top_k)] if top_k != PUSHT_TOP_K else []),
        ]
    return [
        "--task",
        "kitchen",
        "--num-subtasks",
        str(budget.num_subtasks),
        "--action-noise",
        str(budget.demo_action_noise),
        "--action-mode",
        budget.action_mode,
        *(["--subtasks", *budget.demo_subtasks] if budget.demo_subtasks else []),
    ]


def recorded_demo_settings(work: Path) -> dict | None:
    """The settings the work dir's demos were recorded with (None before any were), with the defaults filled in
    for settings that were not options yet when they were recorded (velocity actions, random subtasks, one
    subtask per episode, Kitchen)."""
    settings_file = work / "demos.json"
    if not settings_file.is_file():
        return None
    defaults = {"action_mode": DEFAULT_ACTION_MODE, "subtasks": [], "num_subtasks": 1, "task": "kitchen"}
    settings = {**defaults, **json.loads(settings_file.read_text())}
    if settings["task"] == PUSHT_TASK:
        settings.setdefault("expert_top_k", PUSHT_TOP_K)
    return settings


def demos_action_mode(work: Path) -> str:
    """The action mode the work dir's demos were recorded in (velocity if none were recorded yet)."""
    return (recorded_demo_settings(work) or {}).get("action_mode", DEFAULT_ACTION_MODE)


def eval_folder(eval_seed: int) -> str:
    """The work dir's folder of evaluations on ``eval_seed``: each seed base has its own, so that scoring the
    checkpoints on other episodes keeps the earlier scores (``eval`` for the default base)."""
    return "eval" if eval_seed == DEFAULT_EVAL_SEED else f"eval_{eval_seed}"


def demos_kept(root: Path) -> int:
    """Episodes in the recorded demo dataset."""
    return json.loads((root / "meta" / "info.json").read_text())["total_episodes"]


def time_to(points: list[tuple[float, int, float]], threshold: float) -> tuple[float, int] | None:
    """Minutes and step of the first (minutes, step, success) point whose success reaches ``threshold``; None
    if none does."""
    return next(((minutes, step) for minutes, step, success in points if success >= threshold), None)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--variants", nargs="+", default=["demo", "fast_ema"], choices=sorted(VARIANTS))
    parser.add_argument(
        "--task",
        choices=("kitchen", PUSHT_TASK, TACTILE_TASK),
        default="kitchen",
        help="Kitchen, LeRobot's PushT with state observations (success: mean max coverage), or tactile place "
        "(front camera, finger pads, state; the touch_* variants)",
    )
    parser.add_argument("--seeds", nargs="+", type=int, default=[0])
    parser.add_argument(
        "--steps",
        nargs="+",
        type=int,
        default=[8000],
        help="training steps: one number for every variant, or one per variant",
    )
    parser.add_argument(
        "--save-every",
        nargs="+",
        type=int,
        default=[1000],
        help="checkpoint interval: one for every variant, or one per variant",
    )
    parser.add_argument(
        "--train-minutes",
        type=float,
        default=None,
        help="each training's wall-clock budget: a run still short of its steps then stops, and its checkpoints "
        "so far are scored, its newest one included (default: train every run to its steps)",
    )
    parser.add_argument("--batch-size", type=int, default=64)
    parser.add_argument("--demo-episodes", type=int, default=80)
    parser.add_argument(
        "--demo-action-noise",
        type=float,
        default=0.0,
        help="Gaussian noise on the actions the expert executes while recording, the recorded actions "
        "staying its own (DART; msci-record-demos --action-noise)",
    )
    parser.add_argument(
        "--demo-expert-top-k",
        type=int,
        default=PUSHT_TOP_K,
        help="PushT: the planner picks at random among its best this many pushes (msci-record-demos "
        "--expert-top-k; 1: always the best)",
    )
    parser.add_argument(
        "--observation-size",
        type=int,
        default=TOUCH_OBSERVATION_SIZE,
        help="tactile place: the front camera's width and height (msci-record-demos --observation-size)",
    )
    parser.add_argument(
        "--action-mode",
        choices=ACTION_MODES,
        default=DEFAULT_ACTION_MODE,
        help="what the demos record and the policy commands: the env's velocity actions or the servos' joint "
        "targets (msci-record-demos --action-mode, lerobot-eval --env.action_mode)",
    )
    parser.add_argument(
        "--num-subtasks",
        type=int,
        choices=(1, len(SUBTASKS)),
        default=1,
        help="subtasks an episode asks for (lerobot-eval --env.num_subtasks): one, or the four-subtask chain; "
        "success is p<this>",
    )
    parser.add_argument(
        "--demo-subtasks",
        "--demo-subtask",
        nargs="+",
        choices=SUBTASKS,
        default=(),
        help="the subtasks every demo does, in this order (msci-record-demos --subtasks); default: a random "
        "subtask (order) per demo",
    )
    parser.add_argument(
        "--episode-length",
        type=int,
        default=None,
        help="evaluation episode steps (default: the task's, 200 for one subtask, 450 for the chain)",
    )
    parser.add_argument("--eval-episodes", type=int, default=50)
    parser.add_argument(
        "--eval-seed",
        type=int,
        default=DEFAULT_EVAL_SEED,
        help="evaluation seed base; + the training seed (another base evaluates into its own folder)",
    )
    parser.add_argument(
        "--online-at",
        nargs="*",
        type=int,
        default=None,
        help="steps at which average-weight variants are also scored with the online weights "
        "(default: the last three scored checkpoints)",
    )
    parser.add_argument(
        "--eval-steps",
        nargs="*",
        type=int,
        default=None,
        help="score only the checkpoints at these steps (default: every checkpoint)",
    )
    parser.add_argument("--num-workers", type=int, default=1, help="lerobot-train's data-loading processes")
    parser.add_argument(
        "--device", default="cpu", help="where lerobot-train and lerobot-eval run (cpu, cuda)"
    )
    parser.add_argument(
        "--train-jobs",
        type=int,
        default=1,
        help="trainings at a time (1: each alone, so its minutes are its own; more share the machine)",
    )
    parser.add_argument(
        "--threads", type=int, default=1, help="torch threads of each training and evaluation"
    )
    parser.add_argument(
        "--eval-jobs",
        type=int,
        default=2,
        help="lerobot-eval processes at a time (evaluation is not timed; training runs alone)",
    )
    parser.add_argument(
        "--train-only", action="store_true", help="train (or resume) every run, evaluate nothing"
    )
    parser.add_argument(
        "--eval-only",
        action="store_true",
        help="score the checkpoints the runs have, train nothing (a run that stopped early or never started is "
        "reported as far as it got)",
    )
    parser.add_argument("--work-dir", type=Path, default=Path("outputs/learning_curve"))
    add_earlier_results_argument(parser, "with the same budget and evaluation seeds")
    parser.add_argument("--out", type=Path, default=RESULTS / "learning_curve" / "kitchen_one_subtask.md")
    parser.add_argument("--smoke", action="store_true")
    args = parser.parse_args(argv)
    if args.eval_only and args.train_only:
        parser.error("--eval-only and --train-only exclude each other")
    if args.task != "kitchen":
        kitchen_only = {
            "--num-subtasks": (args.num_subtasks, 1),
            "--demo-subtasks": (tuple(args.demo_subtasks), ()),
            "--action-mode": (args.action_mode, DEFAULT_ACTION_MODE),
            "--demo-action-noise": (args.demo_action_noise, 0.0),
        }
        for option, (given, default) in kitchen_only.items():
            if given != default:
                parser.error(f"{option} is for Kitchen only; --task {args.task} got {given!r}")
    if args.task != PUSHT_TASK and args.demo_expert_top_k != PUSHT_TOP_K:
        parser.error(
            f"--demo-expert-top-k is for PushT only; --task {args.task} got {args.demo_expert_top_k}"
        )
    if args.demo_subtasks:
        try:
            check_subtask_order(args.demo_subtasks, args.num_subtasks)
        except ValueError as error:
            parser.error(f"--demo-subtasks: {error}")
    for option in ("steps", "save_every"):
        if len(getattr(args, option)) not in (1, len(args.variants)):
            parser.error(
                f"--{option.replace('_', '-')}: give one value, or one per variant ({len(args.variants)})"
            )
    for name in args.variants:
        fits = VARIANTS[name].task
        if not VARIANTS[name].fits(args.task):
            parser.error(
                f"--variants {name}: its inputs are for {fits or 'the state tasks (kitchen, pusht)'}, not "
                f"--task {args.task}"
            )
    if args.task != TACTILE_TASK and args.observation_size != TOUCH_OBSERVATION_SIZE:
        parser.error(f"--observation-size is for --task {TACTILE_TASK} only; --task {args.task} got it")
    task = curve_task(args.task, args.num_subtasks)
    budget = (
        replace(
            SMOKE,
            action_mode=args.action_mode,
            demo_subtasks=tuple(args.demo_subtasks),
            episode_length=args.episode_length or SMOKE.episode_length,
            task=task,
            demo_expert_top_k=args.demo_expert_top_k,
            observation_size=args.observation_size,
            train_minutes=args.train_minutes,
        )
        if args.smoke
        else Budget(
            args.steps[0],
            args.save_every[0],
            args.batch_size,
            args.demo_episodes,
            args.eval_episodes,
            min(10, args.eval_episodes),
            args.num_workers,
            device=args.device,
            demo_action_noise=args.demo_action_noise,
            action_mode=args.action_mode,
            demo_subtasks=tuple(args.demo_subtasks),
            task=task,
            demo_expert_top_k=args.demo_expert_top_k,
            observation_size=args.observation_size,
            train_minutes=args.train_minutes,
        )
    )
    if not args.smoke:
        budget = replace(budget, episode_length=args.episode_length or TASKS[budget.task].episode_length)
    budgets = {
        name: budget
        if args.smoke
        else replace(
            budget,
            steps=args.steps[i % len(args.steps)],
            save_every=args.save_every[i % len(args.save_every)],
        )
        for i, name in enumerate(args.variants)
    }
    demos = record_demos(args.work_dir, budget)

    def train_run(run: tuple[str, int]) -> dict:
        name, seed = run
        return train(
            name, VARIANTS[name], seed, demos, args.work_dir, budgets[name], args.threads, not args.eval_only
        )

    # Seed by seed: with --train-jobs equal to the number of variants, a seed's variants share the machine alike.
    trainings = [(name, seed) for seed in args.seeds for name in args.variants]
    earlier = earlier_points(
        args.earlier_results,
        budgets,
        [run for run in trainings if not timing_path(args.work_dir, *run).is_file()],
        args.eval_seed,
    )
    earlier_runs = {(label.split(" ")[0], seed) for label, seed in earlier}
    trainings = [run for run in trainings if run not in earlier_runs]
    with ThreadPoolExecutor(args.train_jobs) as pool, tqdm(total=len(trainings), desc="lerobot-train") as bar:
        futures = {pool.submit(train_run, run): run for run in trainings}
        for future in futures:
            future.add_done_callback(lambda _: bar.update())
        _, pending = wait(futures, return_when=FIRST_EXCEPTION)
        for future in pending:  # a failed training stops the ones not yet started
            future.cancel()
        runs = {futures[future]: future.result() for future in futures}
    if args.train_only:
        return 0
    if args.eval_only and not any(runs.values()) and not earlier:
        raise SystemExit(
            f"--eval-only: no run has been trained in {args.work_dir} ("
            + ", ".join(f"{name} seed {seed}" for name, seed in trainings)
            + "); run without --eval-only first"
        )

    points = {}  # (label, seed) -> [(step, minutes, result)]
    jobs = []
    for (name, seed), seconds in runs.items():
        steps = {step for step in seconds if args.eval_steps is None or step in args.eval_steps}
        if args.train_minutes is not None and seconds:
            steps.add(max(seconds))  # where the time budget left the run
        steps = sorted(steps)
        online_at = set(steps[-3:] if args.online_at is None else args.online_at)
        for step in steps:
            checkpoint = args.work_dir / "train" / name / f"seed{seed}" / "checkpoints" / f"{step:06d}"
            checkpoint = checkpoint / "pretrained_model"
            jobs.append((name, seed, step, checkpoint))
            if VARIANTS[name].has_ema and step in online_at:
                jobs.append((f"{name} (online weights)", seed, step, checkpoint))

    def evaluate_job(job):
        label, seed, step, checkpoint = job
        policy = online_weights(checkpoint) if label.endswith("(online weights)") else checkpoint
        label_dir = label.replace(" ", "_").replace("(", "").replace(")", "")
        out_dir = args.work_dir / eval_folder(args.eval_seed) / label_dir / f"seed{seed}" / f"{step:06d}"
        return evaluate(policy, out_dir, args.eval_seed + seed, budget, args.threads)

    with ThreadPoolExecutor(args.eval_jobs) as pool:
        results = list(tqdm(pool.map(evaluate_job, jobs), total=len(jobs), desc="lerobot-eval"))
    threads = {run: training_threads(args.work_dir, *run) for run, seconds in runs.items() if seconds}
    for (label, seed, step, _), result in zip(jobs, results, strict=True):
        run = (label.split(" ")[0], seed)
        points.setdefault((label, seed), []).append(
            (step, runs[run][step] / 60, {**result, "training_threads": threads[run]})
        )
    variant_order = {name: i for i, name in enumerate(args.variants)}
    points = dict(
        sorted(
            {**earlier, **points}.items(),
            key=lambda item: (variant_order[item[0][0].split(" ")[0]], item[0][0], item[0][1]),
        )
    )
    newest = {run: max(seconds_at_step, default=0) for run, seconds_at_step in runs.items()}
    unfinished = {run: step for run, step in newest.items() if step < budgets[run[0]].steps}
    write_report(args, budgets, points, argv, unfinished, earlier_runs)
    return 0


def write_report(
    args,
    budgets: dict[str, Budget],
    points: dict,
    argv: list[str] | None,
    unfinished: dict[tuple[str, int], int],
    earlier_runs: set[tuple[str, int]],
) -> None:
    """The results file; ``unfinished`` gives the newest checkpoint of each run that stopped short of its steps,
    ``earlier_runs`` the runs taken from --earlier-results."""
    labels = list(dict.fromkeys(label for label, _ in points))
    seeds = sorted({seed for _, seed in points})
    command = command_line(__file__, argv)
    budget = next(iter(budgets.values()))
    task_base, base_name = base_settings(budget.task)
    # Results files from before the threads were kept in them give None.
    threads = sorted(
        {
            str(n)
            for rows in points.values()
            for *_, result in rows
            for n in result.get("training_threads", [None])
        }
    )
    metric = budget.metric
    task_title = TASKS[budget.task].title
    order = " ".join(f"'{name}'" for name in budget.demo_subtasks)
    demo_count = (
        f"{demos_kept(args.work_dir / 'demos')} kept of {budget.demo_episodes} scripted-expert episodes"
    )
    if budget.task not in KITCHEN_SUBTASKS:
        demos_line = (
            f"demos: {demo_count} requested (`msci-record-demos {' '.join(record_args(budget))}`; it keeps "
            "the successful ones)"
        )
    else:
        demos_line = (
            f"demos: {demo_count} requested (`msci-record-demos --num-subtasks {budget.num_subtasks} "
            f"--action-noise {budget.demo_action_noise} --action-mode {budget.action_mode}"
            + (f" --subtasks {order}" if order else "")
            + "`; it keeps the successful ones; every demo does "
            + (
                f"the {' then the '.join(budget.demo_subtasks[: budget.num_subtasks])}"
                if order
                else "a random one of the four subtasks"
                if budget.num_subtasks == 1
                else f"{budget.num_subtasks} subtasks in a random order"
            )
            + ")"
        )
    lines = header_lines(
        f"Learning curves: {task_title}, {metric} at 1 NFE",
        args.smoke,
        command,
        [
            "budget: "
            + "; ".join(
                f"{name} {b.steps} steps (a checkpoint every {b.save_every})" for name, b in budgets.items()
            )
            + (f", at most {budget.train_minutes:g} minutes each" if budget.train_minutes is not None else "")
            + f", batch {budget.batch_size}, the base settings' cosine learning rate over each run's steps unless the variant "
            f"sets another; {budget.num_workers} "
            f"data-loading worker(s), {'/'.join(threads)} torch thread(s) per training (None: not recorded), "
            f"{args.threads} per evaluation, device {budget.device}, "
            f"{args.train_jobs} training(s) at a time (a checkpoint's minutes include whatever else ran on the "
            "machine meanwhile)",
            demos_line,
            f"evaluation: {budget.eval_episodes} episodes of {budget.episode_length} steps per point, lerobot-eval "
            f"--seed {args.eval_seed} + training seed; training seeds {seeds}",
            f"base settings ({base_name}): `" + " ".join(task_base) + "`",
            *earlier_results_line(
                args.earlier_results,
                {
                    name: [seed for n, seed in sorted(earlier_runs) if n == name]
                    for name in budgets
                    if any(n == name for n, _ in earlier_runs)
                },
            ),
            *(
                [
                    "unfinished (--eval-only or --train-minutes; scored as far as trained): "
                    + "; ".join(
                        f"{name} seed {seed} to step {step} of {budgets[name].steps}"
                        for (name, seed), step in sorted(unfinished.items())
                    )
                ]
                if unfinished
                else []
            ),
        ],
    )
    lines += ["| variant | lerobot-train arguments added |", "|---|---|"]
    for name in dict.fromkeys(label.split(" ")[0] for label in labels):
        variant = VARIANTS[name]
        lines.append(f"| {name} | `{variant.arguments}` — {variant.description} |")
    lines += [
        "",
        f"## Success ({metric}) per checkpoint",
        "",
        f"| variant | step | minutes (mean over seeds) | {metric} per seed | {metric} mean |",
        "|---|---|---|---|---|",
    ]
    curves_minutes, curves_steps, raw = {}, {}, {}
    for label in labels:
        by_step = {}
        for seed in seeds:
            for step, minutes, result in points.get((label, seed), []):
                by_step.setdefault(step, []).append((minutes, result[metric], seed, result))
        xs_m, xs_s, means, stds = [], [], [], []
        for step in sorted(by_step):
            rows = by_step[step]
            success = [r[1] for r in rows]
            minutes = statistics.fmean(r[0] for r in rows)
            mean = statistics.fmean(success)
            std = statistics.pstdev(success) if len(success) > 1 else 0.0
            lines.append(
                f"| {label} | {step} | {minutes:.1f} | {' / '.join(f'{v:.2f}' for v in success)} | {mean:.2f} |"
            )
            xs_m.append(minutes), xs_s.append(step), means.append(mean), stds.append(std)
            raw.setdefault(label, {})[step] = [{"seed": r[2], "minutes": r[0], **r[3]} for r in rows]
        curves_minutes[label] = (xs_m, means, stds)
        curves_steps[label] = (xs_s, means, stds)
    if budget.pusht:  # gym-pusht's success: coverage above 0.95 at some step
        lines += [
            "",
            "## Episodes that succeed (coverage above 0.95) per checkpoint, mean over seeds",
            "",
            "| variant | step | success |",
            "|---|---|---|",
        ]
        for label, by_step in raw.items():
            for step, rows in sorted(by_step.items()):
                lines.append(f"| {label} | {step} | {statistics.fmean(r['success'] for r in rows):.2f} |")
    if budget.num_subtasks > 1:  # how far along the chain the policies get
        ks = range(1, budget.num_subtasks + 1)
        lines += [
            "",
            "## Subtasks completed per checkpoint (p_k: episodes completing at least k, mean over seeds)",
            "",
            "| variant | step | " + " | ".join(f"p{k}" for k in ks) + " |",
            "|---|---|" + "---|" * len(ks),
        ]
        for label, by_step in raw.items():
            for step, rows in sorted(by_step.items()):
                cells = " | ".join(f"{statistics.fmean(r[f'p{k}'] for r in rows):.2f}" for k in ks)
                lines.append(f"| {label} | {step} | {cells} |")
    lines += [
        "",
        f"## Time to mastery (minutes of this CPU, and the step, until the mean {metric} over seeds first reaches "
        "it)",
        "",
        "| variant | "
        + " | ".join(f"{metric} ≥ {t}" for t in budget.thresholds)
        + f" | {metric}, mean of the last (up to) {FINAL_POINTS} "
        "checkpoints |",
        "|---|" + "---|" * (len(budget.thresholds) + 1),
    ]
    for label in labels:
        xs, means, _ = curves_minutes[label]
        budget_minutes = max(xs) if xs else 0.0
        curve = list(zip(xs, curves_steps[label][0], means, strict=True))
        cells = [time_to(curve, t) for t in budget.thresholds]
        lines.append(
            f"| {label} | "
            + " | ".join(
                f"{c[0]:.1f} (step {c[1]})" if c is not None else f"not within {budget_minutes:.0f}"
                for c in cells
            )
            + f" | {statistics.fmean(means[-FINAL_POINTS:]):.2f} |"
        )
    stem = args.out.with_suffix("")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    line_chart(
        curves_minutes,
        "training wall-clock (min, 2-core CPU)",
        f"{metric} at 1 NFE",
        task_title,
        Path(f"{stem}_vs_minutes.png"),
        ylim=(0, 1),
    )
    line_chart(
        curves_steps,
        "training steps",
        f"{metric} at 1 NFE",
        task_title,
        Path(f"{stem}_vs_steps.png"),
        ylim=(0, 1),
    )
    lines += ["", f"Plots: `{stem.name}_vs_minutes.png`, `{stem.name}_vs_steps.png`."]
    raw_budgets = {name: vars(b) for name, b in budgets.items()}
    train_args = {name: variant_train_args(name) for name in budgets}
    write_results(args.out, lines, {"budgets": raw_budgets, "train_args": train_args, "points": raw})


if __name__ == "__main__":
    raise SystemExit(main())
