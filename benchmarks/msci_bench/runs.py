"""Running LeRobot's and the plugin's CLIs (`run_cli`, for the benchmarks and the tests), and the side-by-side run
cache: record a task's demos, train a method and seed with `lerobot-train`, evaluate a checkpoint variant with
`lerobot-eval` and time its `select_action`, each reused when a finished run of the same settings is in the work
dir."""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import draccus

from lerobot_policy_msci.envs.configs import TACTILE_PLACE_FRONT_FEATURE, MsciTactilePlaceEnvConfig
from msci_bench.latency import checkpoint_latency
from msci_bench.overrides import train_config
from msci_bench.suites import DIFFUSION_SIZE, MSCI_SIZE, EvalVariant, Method
from msci_bench.tasks import TASKS, task_metrics

# The console scripts of the environment that runs this (lerobot-train, lerobot-eval, msci-record-demos).
BIN = Path(sys.executable).parent


def cli_env(threads: int | None = None, extra: Mapping[str, str] | None = None) -> dict[str, str]:
    """The environment a CLI runs in: this one, offline, MuJoCo rendering through EGL unless it names another
    backend, ``threads`` OpenMP and MKL threads when given, then ``extra``."""
    threads_env = {"OMP_NUM_THREADS": str(threads), "MKL_NUM_THREADS": str(threads)} if threads else {}
    return {"MUJOCO_GL": "egl", **os.environ, "HF_HUB_OFFLINE": "1", **threads_env, **(extra or {})}


@dataclass(frozen=True)
class CliRun:
    """How a command-line run ended."""

    returncode: int
    seconds: float
    peak_rss_mib: int  # of the process tree
    output: str  # stdout and stderr, interleaved as written


def run_cli(
    cmd: Sequence[str],
    log: Path | None = None,
    *,
    threads: int | None = None,
    env: Mapping[str, str] | None = None,
    cwd: Path | None = None,
    timeout: float | None = None,
    check: bool = True,
) -> CliRun:
    """Run ``cmd`` in ``cli_env(threads, env)``, its output written to ``log`` when given, and return how it
    ended. With ``check``, a non-zero exit raises with the output's last lines; a run longer than ``timeout``
    seconds is killed and raises `subprocess.TimeoutExpired`."""
    timed_out = threading.Event()
    start = time.perf_counter()
    with log.open("w+", errors="replace") if log else tempfile.TemporaryFile("w+", errors="replace") as out:
        proc = subprocess.Popen(
            list(cmd), stdout=out, stderr=subprocess.STDOUT, env=cli_env(threads, env), cwd=cwd
        )

        def kill() -> None:
            timed_out.set()
            proc.kill()

        killer = threading.Timer(timeout, kill) if timeout else None
        if killer:
            killer.start()
        # wait4, not wait: it also gives the finished process tree's peak memory.
        _, status, usage = os.wait4(proc.pid, 0)
        seconds = time.perf_counter() - start
        if killer:
            killer.cancel()
        proc.returncode = os.waitstatus_to_exitcode(status)
        out.seek(0)
        output = out.read()
    if timed_out.is_set() and proc.returncode == -signal.SIGKILL:
        raise subprocess.TimeoutExpired(list(cmd), timeout, output=output)
    run = CliRun(proc.returncode, seconds, usage.ru_maxrss // 1024, output)
    if check and run.returncode != 0:
        tail = "\n".join(output.splitlines()[-30:])
        raise RuntimeError(
            f"{' '.join(cmd[:2])} failed (exit {run.returncode}); last lines of {log or 'its output'}:"
            f"\n{tail}"
        )
    return run


def run_logged(cmd: list[str], log: Path, threads: int) -> tuple[float, int]:
    """A benchmark's step: ``cmd`` with its output in ``log``, ``threads`` threads; returns (seconds, peak
    resident memory in MiB of that process tree). Raises with the log's tail if it fails."""
    run = run_cli(cmd, log, threads=threads)
    return run.seconds, run.peak_rss_mib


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
    observation_size: int | None = (
        None  # tactile_place only: the front camera's width and height; None: the env's
    )


# Two steps on 4 samples, one 20-step episode, 8-step chunks: the runner end to end, in about a minute.
SMOKE_BUDGET = Budget(
    2,
    4,
    1,
    1,
    2,
    2,
    1e-4,
    1,
    20,
    ("--policy.horizon=8", "--policy.n_action_steps=4", "--policy.drop_n_last_frames=3"),
)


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


def episode_length(task: str, budget: Budget) -> int:
    return budget.episode_length or TASKS[task].episode_length


def record_args(task: str, budget: Budget) -> list[str]:
    """`msci-record-demos` arguments of the task at this budget (without the episode count and paths)."""
    size = ["--observation-size", str(budget.observation_size)] if budget.observation_size else []
    return [*TASKS[task].record_args, *size]


def env_args(task: str, budget: Budget) -> list[str]:
    """`lerobot-eval` env arguments of the task at this budget (without the episode length)."""
    size = budget.observation_size
    return [
        *TASKS[task].env_args,
        *([f"--env.observation_width={size}", f"--env.observation_height={size}"] if size else []),
    ]


def record_demos(task: str, work: Path, budget: Budget) -> Path:
    """The work dir's demos, recorded first if missing. Demos recorded at another camera size than the budget
    asks for are an error: the policies would train on images the evaluation env does not produce."""
    root = work / "demos"
    info = root / "meta" / "info.json"
    if not info.is_file():
        shutil.rmtree(root, ignore_errors=True)
        run_logged(
            [
                str(BIN / "msci-record-demos"),
                *record_args(task, budget),
                "--episodes",
                str(budget.demo_episodes),
                "--root",
                str(root),
                "--repo-id",
                f"local/{task}_bench",
            ],
            work / "record.log",
            threads=1,
        )
    if task == "tactile_place":
        recorded = json.loads(info.read_text())["features"][TACTILE_PLACE_FRONT_FEATURE]["shape"][:2]
        expected = [budget.observation_size or MsciTactilePlaceEnvConfig.observation_height] * 2
        if recorded != expected:
            raise SystemExit(
                f"{root}: {TACTILE_PLACE_FRONT_FEATURE} was recorded at height x width {recorded}, this "
                f"invocation asks for {expected} (--observation-size); use another --work-dir"
            )
    return root


def train(
    name: str,
    method: Method,
    seed: int,
    task: str,
    demos: Path,
    work: Path,
    budget: Budget,
    threads: int,
    reuse_changed: bool = False,
) -> dict:
    """Train one method and seed, or reuse the finished run of the same settings in the work dir. A finished
    run whose settings differ (see `run_differences`) is an error, unless ``reuse_changed``: then it is
    reused and its differences are returned under "differences" for the report to list."""
    run_dir = work / "train" / name / f"seed{seed}"
    size = DIFFUSION_SIZE if method.family == "diffusion" else MSCI_SIZE
    schedule = [f"--policy.consistency_schedule_steps={budget.steps}"] if method.family == "msci" else []
    cmd = [
        str(BIN / "lerobot-train"),
        f"--dataset.repo_id=local/{task}_bench",
        f"--dataset.root={demos}",
        *size,
        *method.train_args,
        *schedule,
        "--policy.push_to_hub=false",
        f"--policy.device={budget.device}",
        f"--policy.optimizer_lr={budget.lr}",
        f"--policy.scheduler_warmup_steps={budget.warmup}",
        f"--steps={budget.steps}",
        f"--batch_size={budget.batch_size}",
        f"--save_freq={budget.steps}",
        f"--log_freq={max(1, min(100, budget.steps // 2))}",
        f"--num_workers={budget.num_workers}",
        "--wandb.enable=false",
        f"--seed={seed}",
        f"--output_dir={run_dir}",
        *budget.extra_train_args,
    ]
    done = run_dir / "train_result.json"
    if done.is_file():
        differences = run_differences(cmd, run_dir)
        if differences and not reuse_changed:
            raise RuntimeError(
                f"{run_dir} is a finished run of other settings than this invocation asks for: "
                + "; ".join(differences)
                + ". Delete it, pass --fresh to retrain every run, or pass --reuse-changed "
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


def run_differences(cmd: list[str], run_dir: Path) -> list[str]:
    """How the finished run in ``run_dir`` differs from what the lerobot-train command ``cmd`` would train now:
    its data, budget and seed, and every policy setting, defaults included, so that a default changed since
    the run is caught. A setting the run's saved config lacks was added to the plugin after the run, and is
    not compared: this project adds options with the earlier behaviour as their default."""
    saved = json.loads((checkpoint_dir(run_dir) / "train_config.json").read_text())
    expected = draccus.encode(train_config(cmd[1:]))
    differences = [
        f"policy.{key} is {saved['policy'][key]!r} in the run, {value!r} now"
        for key, value in expected["policy"].items()
        if key not in NOT_COMPARED and key in saved["policy"] and saved["policy"][key] != value
    ]
    for key, saved_value, value in (
        ("steps", saved["steps"], expected["steps"]),
        ("batch_size", saved["batch_size"], expected["batch_size"]),
        ("seed", saved["seed"], expected["seed"]),
        ("dataset.root", saved["dataset"]["root"], expected["dataset"]["root"]),
    ):
        if saved_value != value:
            differences.append(f"{key} is {saved_value!r} in the run, {value!r} now")
    return differences


def evaluate(
    name: str, variant: EvalVariant, seed: int, task: str, work: Path, budget: Budget, threads: int
) -> dict:
    """Evaluate one checkpoint variant with lerobot-eval, or reuse the finished evaluation of the same
    lerobot-eval arguments (the episode count, length, variant and seed included; not the executable's path)."""
    out_dir = work / "eval" / name / variant.label.replace(" ", "_") / f"seed{seed}"
    cmd = [
        str(BIN / "lerobot-eval"),
        f"--policy.path={checkpoint_dir(work / 'train' / name / f'seed{seed}')}",
        *variant.args,
        *env_args(task, budget),
        f"--env.episode_length={episode_length(task, budget)}",
        f"--eval.n_episodes={budget.eval_episodes}",
        f"--eval.batch_size={budget.eval_batch_size}",
        f"--policy.device={budget.device}",
        f"--seed={100_000 + seed}",
        f"--output_dir={out_dir}",
    ]
    done = out_dir / "eval_result.json"
    if done.is_file():
        cached = json.loads(done.read_text())
        if cached["command"].partition(" ")[2] == " ".join(cmd[1:]):
            return cached
    shutil.rmtree(out_dir, ignore_errors=True)
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    seconds, _ = run_logged(cmd, out_dir.parent / f"seed{seed}.eval.log", threads)
    eval_info = json.loads((out_dir / "eval_info.json").read_text())
    result = {
        "eval_s": seconds,
        "n_episodes": eval_info["overall"]["n_episodes"],
        **task_metrics(task, eval_info),
        "command": " ".join(cmd),
    }
    done.write_text(json.dumps(result, indent=1))
    return result


def measure_latency(name: str, variant: EvalVariant, seed: int, work: Path, budget: Budget) -> dict:
    """`select_action` times of one checkpoint variant (see `checkpoint_latency`), or the finished measurement
    of the same number of chunks."""
    done = (
        work / "latency" / name / f"{variant.label.replace(' ', '_')}_seed{seed}_{budget.latency_chunks}.json"
    )
    if done.is_file():
        return json.loads(done.read_text())
    result = checkpoint_latency(
        checkpoint_dir(work / "train" / name / f"seed{seed}"), variant.args, budget.latency_chunks
    )
    done.parent.mkdir(parents=True, exist_ok=True)
    done.write_text(json.dumps(result))
    return result
