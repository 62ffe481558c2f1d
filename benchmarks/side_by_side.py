"""msci against the policies users would pick instead, trained and evaluated side by side with the stock
LeRobot CLIs, on the same demos and seeds.

One runner; every method is a configuration (the `lerobot-train` arguments it adds, and the
`lerobot-eval` variants of each checkpoint):

    python benchmarks/side_by_side.py --task kitchen --suite main --seeds 0 1 2 --steps 4000 --eval-episodes 50
    python benchmarks/side_by_side.py --task kitchen --suite ablations --seeds 0 1 2
    python benchmarks/side_by_side.py --task kitchen_one_subtask --suite baselines --seeds 0 1 2   # make demo's task
    python benchmarks/side_by_side.py --task tactile_place --suite touch --seeds 0 1 2   # does touch help?
    python benchmarks/side_by_side.py --task tactile_place --suite touch --device cuda --jobs 6 --num-workers 2
    python benchmarks/side_by_side.py --task tactile_place --suite touch --observation-size 64   # a cheaper camera
    python benchmarks/side_by_side.py --smoke        # a minute; what the test suite runs (2 methods, 2 steps)

For each task it records the scripted expert's demos (`msci-record-demos`), then for each method and
seed runs `lerobot-train`, then `lerobot-eval` once per variant (NFE, sampler) with the checkpoint, and
times `select_action` on that checkpoint. Finished runs are reused, so an interrupted benchmark picks up
where it stopped (`--fresh` starts over); an evaluation is reused only for the same lerobot-eval
arguments. A finished run is checked against the invocation first: if its data, budget or any policy
setting differs, a changed default included, the runner stops and names the setting (`--reuse-changed`
reuses it and lists the difference in the results file). Writes
`benchmarks/results/side_by_side_<task>_<suite>/side_by_side_<task>_<suite>.md` with the table, the raw
numbers as JSON beside it, and PNG plots: success vs NFE, success per variant (bars, ± std over seeds) and
latency bars.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shlex
import shutil
import statistics
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path

import draccus
import torch
from lerobot.configs.policies import PreTrainedConfig
from tqdm import tqdm

from lerobot_policy_msci.envs.configs import (
    TACTILE_PLACE_FRONT_FEATURE,
    TACTILE_PLACE_TACTILE_FEATURES,
    MsciTactilePlaceEnvConfig,
)
from lerobot_policy_msci.envs.kitchen import SUBTASKS, kitchen_metrics_from_eval_info

sys.path.insert(0, str(Path(__file__).parent))
from inference_latency import checkpoint_latency, percentile  # noqa: E402
from report import bar_chart, header_lines, line_chart, one_sided_fisher_p, write_results  # noqa: E402

RESULTS = Path(__file__).parent / "results"
BIN = Path(sys.executable).parent


@dataclass(frozen=True)
class EvalVariant:
    """One way of running a trained checkpoint: a label, its network evaluations per chunk, and the
    `lerobot-eval` overrides that select it. Variants with the same ``curve`` are one line of the
    success-vs-NFE plot ("" is the method's own NFE sweep; another name, e.g. a different replanning
    interval, gets a line of its own)."""

    label: str
    nfe: int
    args: tuple[str, ...] = ()
    curve: str = ""


def nfe_variants(*nfes: int) -> tuple[EvalVariant, ...]:
    return tuple(EvalVariant(f"{n} NFE", n, (f"--policy.num_inference_steps={n}",)) for n in nfes)


@dataclass(frozen=True)
class Method:
    """A policy configuration: the `lerobot-train` arguments and the evaluation variants."""

    train_args: tuple[str, ...]
    variants: tuple[EvalVariant, ...]
    description: str
    family: str = "msci"  # "msci" methods get the shared msci sizing; "diffusion" its own


# The msci network used for every method built on UDiT1d (about 2.0M parameters on Kitchen).
MSCI_SIZE = ("--policy.type=msci", "--policy.hidden_dim=128", "--policy.num_heads=4", "--policy.obs_token_dim=128",
             "--policy.fusion_num_layers=1")
# LeRobot's diffusion U-Net scaled down from its 250M-parameter default to about 2.5M on Kitchen.
DIFFUSION_SIZE = ("--policy.type=diffusion", "--policy.down_dims=[48,96,192]", "--policy.diffusion_step_embed_dim=64")

NO_AGA = ("--policy.use_aga=false",)
MAIN_METHODS = {
    "msci": Method((), nfe_variants(1, 2, 4, 10), "msci defaults: 4-8-2 consistency schedule, AGA"),
    "msci_no_aga": Method(NO_AGA, nfe_variants(1, 10), "msci with the two losses summed (AGA off)"),
    "shortcut": Method(("--policy.consistency_schedule=2", *NO_AGA), nfe_variants(1, 2, 4, 10),
                       "the paper's Shortcut baseline: 2-step consistency targets, losses summed"),
    "flow_matching": Method(("--policy.training_objective=flow_matching", *NO_AGA),
                            nfe_variants(1, 10), "plain flow matching, no consistency loss, Euler at d = 0"),
    "meanflow": Method(("--policy.training_objective=meanflow", *NO_AGA), nfe_variants(1, 2),
                       "MeanFlow's JVP average-velocity objective on the same UDiT1d"),
    "diffusion": Method((), (
        EvalVariant("DDPM 100", 100, ("--policy.noise_scheduler_type=DDPM", "--policy.num_inference_steps=100")),
        EvalVariant("DDIM 10", 10, ("--policy.noise_scheduler_type=DDIM", "--policy.num_inference_steps=10")),
    ), "LeRobot's diffusion policy (U-Net sized to msci)", family="diffusion"),
}
ABLATION_METHODS = {
    "msci": Method((), nfe_variants(1, 3, 5, 10), "msci defaults (AGA on, schedule 4-8-2, c0 = 1.0)"),
    "msci_no_aga": Method(NO_AGA, nfe_variants(1), "AGA off (losses summed)"),
    **{f"msci_schedule_{s}": Method((f"--policy.consistency_schedule={s}",), nfe_variants(1), f"schedule {s}")
       for s in ("8", "4", "8-2", "4-2", "random")},
    **{f"msci_c0_{c}": Method((f"--policy.aga_c_init={c}",), nfe_variants(1), f"initial c = {c}")
       for c in ("0.5", "0.01")},
}
# What stabilises the consistency loss (in the 4-8-2 schedule L_FM rises in the k = 8 phase), and
# whether AGA's update, rescaled to the mean gradient's norm, stops starving flow matching, and how much of
# the batch the consistency loss should get. These runs were made when consistency_fraction defaulted to
# 1/4, so that fraction is pinned here (QUARTER) wherever it was used.
def consistency_share(fraction: float) -> tuple[str, ...]:
    return (f"--policy.consistency_fraction={fraction}",)


QUARTER = consistency_share(0.25)
MEAN_OVER_J = (*NO_AGA, "--policy.consistency_loss_reduction=mean")
CONSISTENCY_METHODS = {
    "flow_matching": MAIN_METHODS["flow_matching"],
    # Not "shortcut", "msci", "msci_no_aga": the main suite's methods of those names (at the default share,
    # 1/8, so they are also this suite's AGA and summed-L_MC runs at 1/8) would share their runs.
    "shortcut_quarter": Method((*MAIN_METHODS["shortcut"].train_args, *QUARTER), nfe_variants(1),
                               MAIN_METHODS["shortcut"].description + ", L_MC on 1/4 of the batch"),
    "msci_quarter": Method(QUARTER, nfe_variants(1),
                           "msci as in the paper (AGA, 4-8-2, L_MC summed), L_MC on 1/4 of the batch"),
    "msci_keep_scale": Method(("--policy.aga_keep_gradient_scale=true", *QUARTER), nfe_variants(1),
                              "AGA with its update rescaled to the norm of the mean gradient, 1/4"),
    "msci_no_aga_quarter": Method((*NO_AGA, *QUARTER), nfe_variants(1),
                                  "AGA off, 4-8-2, L_MC summed over j (the paper's equation), 1/4"),
    "msci_no_aga_mean": Method((*MEAN_OVER_J, *QUARTER), nfe_variants(1), "AGA off, 4-8-2, L_MC averaged over j, 1/4"),
    "msci_no_aga_mean_frac8": Method((*MEAN_OVER_J, *consistency_share(0.125)), nfe_variants(1),
                                     "AGA off, 4-8-2, L_MC averaged over j, on 1/8 of the batch"),
    "msci_no_aga_mean_frac16": Method((*MEAN_OVER_J, *consistency_share(0.0625)), nfe_variants(1),
                                      "AGA off, 4-8-2, L_MC averaged over j, on 1/16 of the batch"),
    "msci_no_aga_mean_frac32": Method((*MEAN_OVER_J, *consistency_share(0.03125)), nfe_variants(1),
                                      "AGA off, 4-8-2, L_MC averaged over j, on 1/32 of the batch"),
    "msci_no_aga_mean_frac8_levels3": Method((*MEAN_OVER_J, "--policy.num_step_levels=3", *consistency_share(0.125)),
                                             nfe_variants(1), "AGA off, 4-8-2, L_MC averaged over j, on 1/8 of the "
                                             "batch, d >= 1/8: the k = 8 targets are 8 flow-matching Euler steps"),
    **{f"msci_no_aga_mean_weighted{n}": Method(
        (*MEAN_OVER_J, "--policy.weight_losses_by_batch_share=true", *consistency_share(1 / n)), nfe_variants(1),
        f"AGA off, 4-8-2, L_MC averaged over j, on 1/{n} of the batch, each loss weighted by its share of the batch")
       for n in (4, 8)},
    "msci_no_aga_4-2": Method((*NO_AGA, "--policy.consistency_schedule=4-2", *QUARTER), nfe_variants(1),
                              "AGA off, schedule 4-2 (no k = 8 phase), 1/4"),
    "msci_no_aga_levels3": Method((*NO_AGA, "--policy.num_step_levels=3", *QUARTER), nfe_variants(1),
                                  "AGA off, 4-8-2, d >= 1/8: the k = 8 targets are 8 flow-matching Euler steps, 1/4"),
    "msci_no_aga_ema": Method((*NO_AGA, "--policy.use_ema_targets=true", "--policy.ema_decay=0.99", *QUARTER),
                              nfe_variants(1), "AGA off, 4-8-2, targets from an EMA of the network (decay 0.99), 1/4"),
}
# Issue 5's evidence: the same demos with and without the finger pads' force maps, trained with the objective
# `make demo` trains (the best-scoring one on Kitchen, and one backward pass per step, which image training on
# a CPU needs).
DEMO_OBJECTIVE = MEAN_OVER_J
TOUCH_METHODS = {
    "vision_tactile": Method(DEMO_OBJECTIVE, nfe_variants(1), "front camera + both tactile pads + state; AGA off, "
                             "L_MC averaged over j, 1/8 of the batch"),
    "vision_only": Method((*DEMO_OBJECTIVE,
                           f"--policy.excluded_observation_features=[{','.join(TACTILE_PLACE_TACTILE_FEATURES)}]"),
                          nfe_variants(1), "front camera + state (the tactile images are excluded); same objective"),
}
# The objective `make demo` trains (and the smaller share that scored best) and msci's defaults (the paper's
# AGA) beside every baseline the issue names; the same names as in the other suites, so their finished runs
# are reused. make demo's objective is also run replanning every 4 actions instead of msci's default 8 (the
# same checkpoint), to settle that default.
REPLAN_EVERY_4 = EvalVariant("1 NFE replan 4", 1, ("--policy.num_inference_steps=1", "--policy.n_action_steps=4"),
                             curve="replanning every 4 actions")
BASELINE_METHODS = {
    "msci_no_aga_mean_frac8": replace(CONSISTENCY_METHODS["msci_no_aga_mean_frac8"],
                                      variants=(*nfe_variants(1), REPLAN_EVERY_4)),
    "msci_no_aga_mean_frac16": CONSISTENCY_METHODS["msci_no_aga_mean_frac16"],
    "msci": MAIN_METHODS["msci"],
    "shortcut": replace(MAIN_METHODS["shortcut"], variants=nfe_variants(1, 10)),
    "meanflow": MAIN_METHODS["meanflow"],
    "flow_matching": MAIN_METHODS["flow_matching"],
    "diffusion": MAIN_METHODS["diffusion"],
}
SUITES = {"main": MAIN_METHODS, "ablations": ABLATION_METHODS, "consistency": CONSISTENCY_METHODS,
          "touch": TOUCH_METHODS, "baselines": BASELINE_METHODS}


@dataclass(frozen=True)
class Task:
    """A simulated task: how its demos are recorded, its `lerobot-eval` env arguments and its metrics."""

    record_args: tuple[str, ...]
    env_args: tuple[str, ...]
    headline: str  # the metric on the success-vs-NFE plot
    episode_length: int
    lr: float = 5e-4  # --lr's default for the task


# Sync envs: 2 cores gain nothing from 10 worker processes. Small renders: lerobot-eval always renders 10
# episodes to video, in software GL here.
KITCHEN_ENV_ARGS = ("--env.type=msci_kitchen", "--env.render_width=96", "--env.render_height=96",
                    "--eval.use_async_envs=false")
# The Kitchen tasks and the subtasks an episode needs (the metrics are p1..p<that>).
KITCHEN_SUBTASKS = {"kitchen": len(SUBTASKS), "kitchen_one_subtask": 1}
TASKS = {
    "kitchen": Task(("--task", "kitchen"), KITCHEN_ENV_ARGS, "p4", 450),
    # Any one of the four subtasks, the expert's random pick: `make demo`'s task. At the CPU budgets measured
    # the four-subtask chain leaves every method at p2 near 0, so only its p1 tells them apart.
    "kitchen_one_subtask": Task(("--task", "kitchen", "--num-subtasks", "1"),
                                (*KITCHEN_ENV_ARGS, "--env.num_subtasks=1"), "p1", 200),
    # Plotted by mean max coverage: at the budgets measured no PushT policy succeeds (coverage > 0.95), and
    # coverage still tells them apart.
    "pusht": Task(("--task", "pusht", "--obs-type", "environment_state_agent_pos"),
                  ("--env.type=pusht", "--env.obs_type=environment_state_agent_pos", "--eval.use_async_envs=false"),
                  "max_coverage", 300),
    # lr 1e-4 (msci's default): at 5e-4 the camera's ResNet-18, trained from scratch, maps every image to the
    # same features within 250 steps and never recovers
    # (benchmarks/results/vision_sensitivity/vision_sensitivity_lr.md).
    "tactile_place": Task(("--task", "tactile_place"), ("--env.type=msci_tactile_place", "--eval.use_async_envs=false"),
                          "success", 200, lr=1e-4),
}


# Metrics that are a mean over episodes rather than a fraction of them: no success count to test.
MEAN_METRICS = {"max_coverage"}
# The one-sided p below which a difference in a success rate is read as more than episode-to-episode luck.
SIGNIFICANCE = 0.05


def task_metrics(task: str, eval_info: dict) -> dict[str, float]:
    """The task's metrics from a `lerobot-eval` eval_info.json."""
    if task in KITCHEN_SUBTASKS:
        return kitchen_metrics_from_eval_info(eval_info, KITCHEN_SUBTASKS[task])
    episodes = [entry["metrics"] for entry in eval_info["per_task"]]
    successes = [bool(s) for m in episodes for s in m["successes"]]
    metrics = {"success": sum(successes) / len(successes)}
    if task == "pusht":
        # gym-pusht's reward is coverage / 0.95 clipped to 1, so the max reward is the episode's best coverage.
        max_rewards = [float(r) for m in episodes for r in m["max_rewards"]]
        metrics["max_coverage"] = 0.95 * statistics.fmean(max_rewards)
    return metrics


@dataclass
class Budget:
    steps: int
    batch_size: int
    eval_episodes: int
    eval_batch_size: int
    demo_episodes: int
    latency_chunks: int
    lr: float
    warmup: int
    episode_length: int | None = None  # None: the task's own
    extra_train_args: tuple[str, ...] = field(default_factory=tuple)
    device: str = "cpu"  # where lerobot-train and lerobot-eval run; latency is always timed on the CPU
    num_workers: int = 0  # lerobot-train's data-loader processes per training
    observation_size: int | None = None  # tactile_place only: the front camera's width and height; None: the env's


# Two steps on 4 samples, one 20-step episode, 8-step chunks: the runner end to end, in about a minute.
SMOKE_BUDGET = Budget(2, 4, 1, 1, 2, 2, 1e-4, 1, 20, ("--policy.horizon=8", "--policy.n_action_steps=4",
                                                      "--policy.drop_n_last_frames=3"))


def run_logged(cmd: list[str], log: Path, threads: int) -> tuple[float, int]:
    """Run ``cmd`` with its output in ``log``; returns (seconds, peak resident memory in MiB of that process
    tree). Raises with the log's tail if it fails."""
    env = {"MUJOCO_GL": "egl", **os.environ, "OMP_NUM_THREADS": str(threads), "MKL_NUM_THREADS": str(threads),
           "HF_HUB_OFFLINE": "1"}
    start = time.perf_counter()
    with log.open("w") as out:
        proc = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT, env=env)
        _, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    seconds = time.perf_counter() - start
    if proc.returncode != 0:
        tail = "\n".join(log.read_text(errors="replace").splitlines()[-30:])
        raise RuntimeError(f"{' '.join(cmd[:2])} failed (exit {proc.returncode}); last lines of {log}:\n{tail}")
    return seconds, usage.ru_maxrss // 1024


def train_log_rates(log: Path) -> dict[str, float]:
    """Mean update and data seconds per step over lerobot-train's log lines after the first (warm-up)."""
    text = log.read_text(errors="replace").replace("\r", "\n")
    updt = [float(x) for x in re.findall(r"updt_s:([0-9.]+)", text)]
    data = [float(x) for x in re.findall(r"data_s:([0-9.]+)", text)]
    if not updt:
        return {"update_s": float("nan"), "data_s": float("nan")}
    keep = slice(1, None) if len(updt) > 1 else slice(None)
    return {"update_s": statistics.fmean(updt[keep]), "data_s": statistics.fmean(data[keep])}


def checkpoint_dir(train_dir: Path) -> Path:
    return train_dir / "checkpoints" / "last" / "pretrained_model"


def record_args(task: str, budget: Budget) -> list[str]:
    """`msci-record-demos` arguments of the task at this budget (without the episode count and paths)."""
    size = ["--observation-size", str(budget.observation_size)] if budget.observation_size else []
    return [*TASKS[task].record_args, *size]


def env_args(task: str, budget: Budget) -> list[str]:
    """`lerobot-eval` env arguments of the task at this budget (without the episode length)."""
    size = budget.observation_size
    return [*TASKS[task].env_args, *([f"--env.observation_width={size}", f"--env.observation_height={size}"]
                                     if size else [])]


def record_demos(task: str, work: Path, budget: Budget) -> Path:
    """The work dir's demos, recorded first if missing. Demos recorded at another camera size than the budget
    asks for are an error: the policies would train on images the evaluation env does not produce."""
    root = work / "demos"
    info = root / "meta" / "info.json"
    if not info.is_file():
        shutil.rmtree(root, ignore_errors=True)
        run_logged([str(BIN / "msci-record-demos"), *record_args(task, budget), "--episodes", str(budget.demo_episodes),
                    "--root", str(root), "--repo-id", f"local/{task}_bench"], work / "record.log", threads=1)
    if task == "tactile_place":
        recorded = json.loads(info.read_text())["features"][TACTILE_PLACE_FRONT_FEATURE]["shape"][:2]
        expected = [budget.observation_size or MsciTactilePlaceEnvConfig.observation_height] * 2
        if recorded != expected:
            raise SystemExit(f"{root}: {TACTILE_PLACE_FRONT_FEATURE} was recorded at height x width {recorded}, this "
                             f"invocation asks for {expected} (--observation-size); use another --work-dir")
    return root


def train(name: str, method: Method, seed: int, task: str, demos: Path, work: Path, budget: Budget,
          threads: int, reuse_changed: bool = False) -> dict:
    """Train one method and seed, or reuse the finished run of the same settings in the work dir. A finished
    run whose settings differ (see `run_differences`) is an error, unless ``reuse_changed``: then it is
    reused and its differences are returned under "differences" for the report to list."""
    run_dir = work / "train" / name / f"seed{seed}"
    size = DIFFUSION_SIZE if method.family == "diffusion" else MSCI_SIZE
    schedule = [f"--policy.consistency_schedule_steps={budget.steps}"] if method.family == "msci" else []
    cmd = [str(BIN / "lerobot-train"), f"--dataset.repo_id=local/{task}_bench", f"--dataset.root={demos}",
           *size, *method.train_args, *schedule, "--policy.push_to_hub=false", f"--policy.device={budget.device}",
           f"--policy.optimizer_lr={budget.lr}", f"--policy.scheduler_warmup_steps={budget.warmup}",
           f"--steps={budget.steps}", f"--batch_size={budget.batch_size}", f"--save_freq={budget.steps}",
           f"--log_freq={max(1, min(100, budget.steps // 2))}", f"--num_workers={budget.num_workers}",
           "--wandb.enable=false", f"--seed={seed}", f"--output_dir={run_dir}", *budget.extra_train_args]
    done = run_dir / "train_result.json"
    if done.is_file():
        differences = run_differences(cmd, run_dir)
        if differences and not reuse_changed:
            raise RuntimeError(
                f"{run_dir} is a finished run of other settings than this invocation asks for: "
                + "; ".join(differences) + ". Delete it, pass --fresh to retrain every run, or pass --reuse-changed "
                "to reuse it and have the differences listed in the results file."
            )
        return {**json.loads(done.read_text()), "differences": differences}
    shutil.rmtree(run_dir, ignore_errors=True)
    run_dir.parent.mkdir(parents=True, exist_ok=True)
    log = run_dir.parent / f"seed{seed}.train.log"
    seconds, peak_mib = run_logged(cmd, log, threads)
    result = {"train_s": seconds, "peak_rss_mib": peak_mib, **train_log_rates(log), "command": " ".join(cmd)}
    result["samples_per_s"] = budget.batch_size / (result["update_s"] + result["data_s"])
    done.write_text(json.dumps(result, indent=1))
    return {**result, "differences": []}


# Policy settings that lerobot-train fills from the dataset, not from the command, and where it ran.
NOT_COMPARED = {"input_features", "output_features", "device"}


def cli_settings(args: list[str] | tuple[str, ...]) -> dict[str, str]:
    """`--key=value` arguments as {key: value}; of a key given twice the later wins, as in lerobot-train."""
    return dict(arg.removeprefix("--").split("=", 1) for arg in args)


def run_differences(cmd: list[str], run_dir: Path) -> list[str]:
    """How the finished run in ``run_dir`` differs from what the lerobot-train command ``cmd`` would train now:
    its data, budget and seed, and every policy setting, defaults included, so that a default changed since
    the run is caught. A setting the run's saved config lacks was added to the plugin after the run, and is
    not compared: this project adds options with the earlier behaviour as their default."""
    saved = json.loads((checkpoint_dir(run_dir) / "train_config.json").read_text())
    args = cli_settings(cmd[1:])
    policy_args = [f"--{key.removeprefix('policy.')}={value}" for key, value in args.items()
                   if key.startswith("policy.") and key != "policy.type"]
    policy_class = PreTrainedConfig.get_choice_class(args["policy.type"])
    expected = draccus.encode(draccus.parse(policy_class, args=policy_args))
    differences = [f"policy.{key} is {saved['policy'][key]!r} in the run, {value!r} now"
                   for key, value in expected.items()
                   if key not in NOT_COMPARED and key in saved["policy"] and saved["policy"][key] != value]
    for key, saved_value in (("steps", saved["steps"]), ("batch_size", saved["batch_size"]), ("seed", saved["seed"]),
                             ("dataset.root", saved["dataset"]["root"])):
        if str(saved_value) != args[key]:
            differences.append(f"{key} is {saved_value!r} in the run, {args[key]!r} now")
    return differences


def evaluate(name: str, variant: EvalVariant, seed: int, task: str, work: Path, budget: Budget,
             threads: int) -> dict:
    """Evaluate one checkpoint variant with lerobot-eval, or reuse the finished evaluation of the same
    lerobot-eval arguments (the episode count, length, variant and seed included; not the executable's path)."""
    out_dir = work / "eval" / name / variant.label.replace(" ", "_") / f"seed{seed}"
    cmd = [str(BIN / "lerobot-eval"), f"--policy.path={checkpoint_dir(work / 'train' / name / f'seed{seed}')}",
           *variant.args, *env_args(task, budget), f"--env.episode_length={episode_length(task, budget)}",
           f"--eval.n_episodes={budget.eval_episodes}", f"--eval.batch_size={budget.eval_batch_size}",
           f"--policy.device={budget.device}", f"--seed={100_000 + seed}", f"--output_dir={out_dir}"]
    done = out_dir / "eval_result.json"
    if done.is_file():
        cached = json.loads(done.read_text())
        if cached["command"].partition(" ")[2] == " ".join(cmd[1:]):
            return cached
    shutil.rmtree(out_dir, ignore_errors=True)
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    seconds, _ = run_logged(cmd, out_dir.parent / f"seed{seed}.eval.log", threads)
    eval_info = json.loads((out_dir / "eval_info.json").read_text())
    result = {"eval_s": seconds, "n_episodes": eval_info["overall"]["n_episodes"], **task_metrics(task, eval_info),
              "command": " ".join(cmd)}
    done.write_text(json.dumps(result, indent=1))
    return result


def episode_length(task: str, budget: Budget) -> int:
    return budget.episode_length or TASKS[task].episode_length


def trains_with_aga(train_args: tuple[str, ...]) -> bool:
    """Whether `lerobot-train` with these msci arguments trains with AGA (the config's default without
    --policy.use_aga)."""
    default = PreTrainedConfig.get_choice_class("msci").__dataclass_fields__["use_aga"].default
    return cli_settings(train_args).get("policy.use_aga", str(default)).lower() != "false"


def target_lines(methods: dict[str, Method], trained: dict, evaluated: dict, latencies: dict, seeds: list[int],
                 metric_names: list[str], extra_train_args: tuple[str, ...] = ()) -> list[str]:
    """The project's targets (issue 4), each reported as met or missed from this run's numbers, for every msci
    objective in the suite (the methods named msci*: `make demo`'s objective stands in for msci in the
    baselines suite). Success targets are checked on every metric of the task; one where both sides are 0
    everywhere shows nothing; each success rate's line gives its episodes pooled over the seeds and the
    one-sided Fisher p of the difference. "Touch helps" claims a gain, so it is met only beyond noise (p <
    SIGNIFICANCE). The AGA step cost is checked only for methods that train with AGA, with the invocation's
    ``extra_train_args`` (`--train-arg`, which come last) applied."""
    def has(name: str, label: str) -> bool:
        return name in methods and any(v.label == label for v in methods[name].variants)

    def scores(name: str, label: str) -> dict[str, float]:
        return {m: statistics.fmean(evaluated[(name, label, s)][m] for s in seeds) for m in metric_names}

    def counts(name: str, label: str, metric: str) -> tuple[int, int]:
        """The metric's successes and episodes, pooled over the seeds."""
        runs = [evaluated[(name, label, s)] for s in seeds]
        return round(sum(r[metric] * r["n_episodes"] for r in runs)), sum(r["n_episodes"] for r in runs)

    def compare(text: str, a: tuple[str, str], b: tuple[str, str], margin: float,
                superiority: bool = False) -> tuple[str, str]:
        """a's scores against b's on every metric. A non-inferiority claim (a >= b - margin) is judged on the
        means; a superiority claim (a > b) is met only where every success rate is higher with one-sided
        Fisher p < SIGNIFICANCE on the pooled episodes, and missed only where b's is higher by that test."""
        a_scores, b_scores = scores(*a), scores(*b)
        p_higher, p_lower, values = {}, {}, []
        for m in metric_names:
            value = f"{m} {a_scores[m]:.3f} vs {b_scores[m]:.3f}"
            if m not in MEAN_METRICS:
                (a_hits, a_n), (b_hits, b_n) = counts(*a, m), counts(*b, m)
                p_higher[m] = one_sided_fisher_p(a_hits, a_n, b_hits, b_n)
                p_lower[m] = one_sided_fisher_p(b_hits, b_n, a_hits, a_n)
                value += f" ({a_hits}/{a_n} vs {b_hits}/{b_n} episodes, one-sided Fisher p {p_higher[m]:.2g})"
            values.append(value)
        line = f"{text}: {', '.join(values)}"
        if not any(a_scores.values()) and not any(b_scores.values()):
            return "not shown (both 0 on every metric)", line
        if not superiority:
            return ("met" if all(a_scores[m] >= b_scores[m] - margin for m in metric_names) else "**missed**"), line
        if p_higher and all(p < SIGNIFICANCE for p in p_higher.values()):
            return "met", line
        if any(p < SIGNIFICANCE for p in p_lower.values()):
            return "**missed**", line
        return f"not shown (within noise: p >= {SIGNIFICANCE} on a success rate)", line

    def median_chunk(name: str, label: str) -> float:
        return statistics.median(latencies[(name, label)]["chunk_ms"])

    def mean_update_s(name: str) -> float:
        return statistics.fmean(trained[(name, s)]["update_s"] for s in seeds)

    checks = []
    for msci in (name for name in methods if name.startswith("msci") and has(name, "1 NFE")):
        if has("shortcut", "1 NFE"):
            checks.append(compare(f"{msci} 1 NFE >= Shortcut 1 NFE", (msci, "1 NFE"), ("shortcut", "1 NFE"), 0.0))
        if has("diffusion", "DDPM 100"):
            checks.append(compare(f"{msci} 1 NFE within 2 points of diffusion DDPM 100", (msci, "1 NFE"),
                                  ("diffusion", "DDPM 100"), 0.02))
            ratio = median_chunk("diffusion", "DDPM 100") / median_chunk(msci, "1 NFE")
            checks.append(("met" if ratio >= 30 else "**missed**",
                           f"{msci} chunk latency >= 30x lower than diffusion DDPM 100: {ratio:.0f}x"))
        if "flow_matching" in methods and trains_with_aga((*methods[msci].train_args, *extra_train_args)):
            ratio = mean_update_s(msci) / mean_update_s("flow_matching")
            checks.append(("met" if ratio <= 2.5 else "**missed**",
                           f"{msci}: an AGA training step <= 2.5x a plain flow-matching step: {ratio:.2f}x"))
    if has("vision_tactile", "1 NFE") and has("vision_only", "1 NFE"):
        checks.append(compare("touch helps: vision + tactile > vision only", ("vision_tactile", "1 NFE"),
                              ("vision_only", "1 NFE"), 0.0, superiority=True))
    if not checks:
        return []
    return ["## Targets", "", *[f"- {verdict}: {text}" for verdict, text in checks], ""]


def measure_latency(name: str, variant: EvalVariant, seed: int, work: Path, budget: Budget) -> dict:
    done = work / "latency" / name / f"{variant.label.replace(' ', '_')}_seed{seed}_{budget.latency_chunks}.json"
    if done.is_file():
        return json.loads(done.read_text())
    result = checkpoint_latency(checkpoint_dir(work / "train" / name / f"seed{seed}"), variant.args,
                                budget.latency_chunks)
    done.parent.mkdir(parents=True, exist_ok=True)
    done.write_text(json.dumps(result))
    return result


def mean_std(values: list[float]) -> tuple[float, float]:
    return statistics.fmean(values), (statistics.stdev(values) if len(values) > 1 else 0.0)


def fmt(values: list[float]) -> str:
    mean, std = mean_std(values)
    return f"{mean:.3f} ± {std:.3f}" if len(values) > 1 else f"{mean:.3f}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", choices=list(TASKS), default="kitchen")
    parser.add_argument("--suite", choices=list(SUITES), default="main")
    parser.add_argument("--methods", nargs="*", default=None, help="a subset of the suite's methods")
    parser.add_argument("--variants", nargs="*", default=None,
                        help='evaluate only the variants with these labels, e.g. "1 NFE" "DDPM 100"')
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--steps", type=int, default=4000)
    parser.add_argument("--batch-size", type=int, default=64)
    parser.add_argument("--lr", type=float, default=None,
                        help="peak learning rate; default: the task's (5e-4 for the state-only tasks, 1e-4 for "
                             "tactile_place, whose from-scratch camera ResNet-18 collapses at 5e-4)")
    parser.add_argument("--warmup", type=int, default=200)
    parser.add_argument("--demo-episodes", type=int, default=40, help="expert episodes (failed ones are dropped)")
    parser.add_argument("--eval-episodes", type=int, default=50)
    parser.add_argument("--eval-batch-size", type=int, default=10)
    parser.add_argument("--latency-chunks", type=int, default=100)
    parser.add_argument("--train-arg", action="append", default=[], metavar="ARG",
                        help="an extra lerobot-train argument for every method, e.g. --train-arg=--policy.n_obs_steps=1"
                             " (repeat it for several; they come last, so they override a method's own)")
    parser.add_argument("--jobs", type=int, default=2, help="trainings / evaluations run at once, 1 thread each")
    parser.add_argument("--device", default="cpu", help="where lerobot-train and lerobot-eval run (cpu, cuda); "
                        "select_action latency is timed on the CPU either way")
    parser.add_argument("--num-workers", type=int, default=0, help="lerobot-train's data-loader processes per training")
    parser.add_argument("--observation-size", type=int, default=None,
                        help="tactile_place only: width and height of the front camera image, for the demos and "
                             "the evaluation env (default the env's 96)")
    parser.add_argument("--work-dir", type=Path, default=None, help="default outputs/side_by_side/<task>")
    parser.add_argument("--fresh", action="store_true", help="delete the work dir's runs first")
    parser.add_argument("--reuse-changed", action="store_true",
                        help="reuse finished runs whose settings differ from this invocation's (a default changed "
                             "since), and list the differences in the results file, instead of stopping")
    parser.add_argument("--smoke", action="store_true", help="2 methods, 2 training steps, 1 short episode")
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args(argv)

    methods = SUITES[args.suite]
    budget = Budget(args.steps, args.batch_size, args.eval_episodes, args.eval_batch_size, args.demo_episodes,
                    args.latency_chunks, TASKS[args.task].lr if args.lr is None else args.lr, args.warmup,
                    extra_train_args=tuple(args.train_arg),
                    device=args.device, num_workers=args.num_workers, observation_size=args.observation_size)
    if args.observation_size is not None and args.task != "tactile_place":
        raise SystemExit(f"--observation-size is for --task tactile_place (its front camera), not {args.task!r}")
    if args.smoke:
        # Two methods (msci and diffusion for the main suite), their first variant, one seed, 2 steps,
        # one 20-step episode.
        names = ("msci", "diffusion") if args.suite == "main" else tuple(methods)[:2]
        methods = {k: Method(methods[k].train_args, methods[k].variants[:1], methods[k].description,
                             methods[k].family) for k in names}
        args.seeds = [0]
        budget = replace(SMOKE_BUDGET, extra_train_args=(*SMOKE_BUDGET.extra_train_args, *args.train_arg),
                         device=args.device, num_workers=args.num_workers, observation_size=args.observation_size)
    if args.methods:
        unknown = sorted(set(args.methods) - set(methods))
        if unknown:
            raise SystemExit(f"--methods: {unknown} are not in suite {args.suite!r}: {list(methods)}")
        methods = {k: methods[k] for k in args.methods}
    if args.variants:
        methods = {k: Method(m.train_args, tuple(v for v in m.variants if v.label in args.variants), m.description,
                             m.family) for k, m in methods.items()}
        empty = sorted(k for k, m in methods.items() if not m.variants)
        if empty:
            raise SystemExit(f"--variants {args.variants}: methods {empty} have none of them")
    work = args.work_dir or Path("outputs/side_by_side") / (args.task + ("_smoke" if args.smoke else ""))
    if args.fresh:
        for stage in ("train", "eval", "latency"):
            shutil.rmtree(work / stage, ignore_errors=True)
    work.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    demos = record_demos(args.task, work, budget)
    jobs = [(name, seed) for name in methods for seed in args.seeds]
    with ThreadPoolExecutor(args.jobs) as pool, tqdm(total=len(jobs), desc="training") as bar:
        def train_one(job):
            name, seed = job
            result = train(name, methods[name], seed, args.task, demos, work, budget, threads=1,
                           reuse_changed=args.reuse_changed)
            bar.update()
            return job, result
        trained = dict(pool.map(train_one, jobs))
    eval_jobs = [(name, variant, seed) for name in methods for variant in methods[name].variants for seed in args.seeds]
    with ThreadPoolExecutor(args.jobs) as pool, tqdm(total=len(eval_jobs), desc="evaluation") as bar:
        def eval_one(job):
            name, variant, seed = job
            result = evaluate(name, variant, seed, args.task, work, budget, threads=1)
            bar.update()
            return (name, variant.label, seed), result
        evaluated = dict(pool.map(eval_one, eval_jobs))
    torch.set_num_threads(1)
    latencies = {}
    for name in tqdm(methods, desc="latency"):
        for variant in methods[name].variants:
            latencies[(name, variant.label)] = measure_latency(name, variant, args.seeds[0], work, budget)
    elapsed = time.perf_counter() - started
    write_report(args, methods, budget, trained, evaluated, latencies, elapsed, argv)
    return 0


def write_report(args, methods: dict[str, Method], budget: Budget, trained: dict, evaluated: dict, latencies: dict,
                 elapsed: float, argv: list[str] | None) -> None:
    task = TASKS[args.task]
    metric_names = list(next(iter(evaluated.values())).keys() - {"eval_s", "n_episodes", "command"})
    metric_names.sort()
    suffix = f"{args.task}_{args.suite}" + ("_smoke" if args.smoke else "")
    out = args.out or RESULTS / f"side_by_side_{args.task}_{args.suite}" / f"side_by_side_{suffix}.md"
    command = "python benchmarks/side_by_side.py " + shlex.join(argv if argv is not None else sys.argv[1:])
    seeds = args.seeds
    plot_names = {kind: f"{out.with_suffix('').name}_{kind}.png" for kind in ("success_vs_nfe", "success", "latency")}

    rows = []
    for name, method in methods.items():
        for variant in method.variants:
            lat = latencies[(name, variant.label)]
            cells = [fmt([evaluated[(name, variant.label, s)][m] for s in seeds]) for m in metric_names]
            rows.append(f"| {name} | {variant.label} | " + " | ".join(cells)
                        + f" | {statistics.median(lat['chunk_ms']):.1f} | {percentile(lat['chunk_ms'], 0.95):.1f}"
                        f" | {lat['amortised_ms']:.2f} |")
    train_rows = []
    for name in methods:
        runs = [trained[(name, s)] for s in seeds]
        params = latencies[(name, methods[name].variants[0].label)]["parameters"]
        train_rows.append(f"| {name} | {params:,} | {statistics.fmean(r['update_s'] for r in runs) * 1000:.0f}"
                          f" | {statistics.fmean(r['samples_per_s'] for r in runs):.0f}"
                          f" | {statistics.fmean(r['train_s'] for r in runs) / 60:.1f}"
                          f" | {max(r['peak_rss_mib'] for r in runs):,} |")
    targets = target_lines(methods, trained, evaluated, latencies, seeds, metric_names, budget.extra_train_args)
    changed_runs = [f"- {name} seed {seed}: " + "; ".join(result["differences"])
                    for (name, seed), result in trained.items() if result["differences"]]
    changed_section = ["## Reused runs whose settings differ from this invocation's", "",
                       "Trained by an earlier invocation and reused with `--reuse-changed`; their numbers are of "
                       "the settings they ran with:", "", *changed_runs, ""] if changed_runs else []
    lines = header_lines(f"Side by side on {args.task} ({args.suite})", args.smoke, command, [
        f"budget: {budget.steps} training steps at batch {budget.batch_size} (lr {budget.lr}, warm-up {budget.warmup})"
        + (f", extra training arguments `{' '.join(budget.extra_train_args)}`" if budget.extra_train_args else "") + ","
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
    ]) + [
        "## Success and latency",
        "",
        "Mean ± std over the training seeds. Latency: `select_action` on the seed-0 checkpoint, batch 1, one",
        "thread, random observations of the policy's input shapes; a new chunk every `n_action_steps` calls.",
        "",
        "| method | variant | " + " | ".join(metric_names)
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
        *[f"- **{name}**: {m.description}. Extra training arguments: `{' '.join(m.train_args) or '(none)'}`"
          for name, m in methods.items()],
        "",
        f"Plots: `{plot_names['success_vs_nfe']}`, `{plot_names['success']}`, `{plot_names['latency']}`.",
        "",
        *changed_section,
    ]
    raw = {"command": command, "budget": budget.__dict__,
           "train": {f"{n}/seed{s}": r for (n, s), r in trained.items()},
           "eval": {f"{n}/{v}/seed{s}": r for (n, v, s), r in evaluated.items()},
           "latency": {f"{n}/{v}": r for (n, v), r in latencies.items()}}
    write_results(out, lines, raw)

    # The headline metric's mean and std over the seeds, per (method, variant label).
    scores = {(n, v.label): mean_std([evaluated[(n, v.label, s)][task.headline] for s in seeds])
              for n, m in methods.items() for v in m.variants}
    series = {}
    for name, method in methods.items():
        for curve in dict.fromkeys(v.curve for v in method.variants):
            variants = sorted((v for v in method.variants if v.curve == curve), key=lambda v: v.nfe)
            series[f"{name} {curve}".strip()] = ([v.nfe for v in variants],
                                                  [scores[(name, v.label)][0] for v in variants],
                                                  [scores[(name, v.label)][1] for v in variants])
    line_chart(series, "network evaluations per chunk (NFE)", task.headline, f"{args.task}: {task.headline} vs NFE",
               out.with_name(plot_names["success_vs_nfe"]), log_x=True, ylim=(-0.05, 1.05))
    # Many one-NFE rows (the ablations) crowd the NFE axis at 1; one bar per variant shows them apart.
    bar_chart({f"{n} {v}": mean for (n, v), (mean, _) in scores.items()},
              {f"{n} {v}": (std, std) for (n, v), (_, std) in scores.items()},
              f"{task.headline}, mean ± std over {len(seeds)} training seed(s)",
              f"{args.task}: {task.headline} per variant", out.with_name(plot_names["success"]), ylim=(0.0, 1.05))
    labels = {f"{n} {v}": latencies[(n, v)] for n, m in methods.items() for v in [x.label for x in m.variants]}
    bar_chart({k: statistics.median(v["chunk_ms"]) for k, v in labels.items()},
              {k: (0.0, percentile(v["chunk_ms"], 0.95) - statistics.median(v["chunk_ms"])) for k, v in labels.items()},
              "new chunk latency (ms)", f"select_action on {args.task}, batch 1, CPU: median, bar to p95",
              out.with_name(plot_names["latency"]), log_y=True)


if __name__ == "__main__":
    sys.exit(main())
