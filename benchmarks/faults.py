"""Faults a hostile user can cause, each tried through the path a user takes, and what each now gets.

    python benchmarks/faults.py     # ten short lerobot-train runs and the inference cases; writes benchmarks/results/faults/

Every case builds its own small dataset or checkpoint (nothing is downloaded) and runs the stock CLIs
(`lerobot-train`) or LeRobot's own loading path (`make_policy`, the saved pre- and post-processors,
`select_action`, as `lerobot-eval` and `lerobot-rollout` call them). A case "holds" when the run works, or
fails with an error that names what is wrong; the test suite (tests/test_faults.py) asserts each case.
"""

from __future__ import annotations

import argparse
import re
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import torch
from msci_bench.results import command_line, header_lines, write_results
from msci_bench.runs import BIN, cli_env, run_cli
from msci_bench.tiny_policy import DEFAULT_NETWORK, SMALL_NETWORK_ARGS, msci_policy
from msci_bench.toy_dataset import make_state_image_dataset
from safetensors.torch import load_file, save_file
from tqdm import tqdm

OUT = Path(__file__).parent / "results" / "faults" / "faults.md"
STATE, CAM = "observation.state", "observation.images.cam"


@dataclass
class Outcome:
    worked: bool
    detail: str  # the error the user now sees, or what worked


@dataclass(frozen=True)
class Case:
    fault: str
    tried_through: str
    run: Callable[[Path], Outcome]
    expect: str  # a regular expression the outcome's detail must match: the names the user needs
    should_work: bool = False  # else it must fail with that error

    def holds(self, outcome: Outcome) -> bool:
        return outcome.worked == self.should_work and re.search(self.expect, outcome.detail) is not None


# ----------------------------------------------------------------------------- helpers


def work_env(work: Path) -> dict[str, str]:
    """What each lerobot-train run adds to the CLI environment: a LeRobot home of the work dir's own, no wandb."""
    return {"HF_LEROBOT_HOME": str(work / "hf_home"), "WANDB_MODE": "disabled"}


def train_args(dataset, out: Path, steps: int, batch_size: int, save_freq: int, *extra: str) -> list[str]:
    return [
        f"--dataset.repo_id={dataset.repo_id}",
        f"--dataset.root={dataset.root}",
        "--policy.type=msci",
        "--policy.push_to_hub=false",
        "--policy.device=cpu",
        *SMALL_NETWORK_ARGS,
        f"--steps={steps}",
        f"--batch_size={batch_size}",
        f"--save_freq={save_freq}",
        "--log_freq=4",
        "--num_workers=0",
        "--wandb.enable=false",
        f"--output_dir={out}",
        *extra,
    ]


def lerobot_train(args: list[str], work: Path) -> tuple[int, str]:
    """lerobot-train's exit code and output, one thread, in the work dir."""
    run = run_cli(
        [str(BIN / "lerobot-train"), *args], threads=1, env=work_env(work), cwd=work, timeout=900, check=False
    )
    return run.returncode, run.output


def error_line(log: str) -> str:
    """The error a user reads at the end of a failed run: preferably the plugin's own."""
    lines = [line.strip() for line in log.splitlines()]
    errors = [
        line for line in lines if re.search(r"\b\w*(Error|Exception)\b:", line) or "MsciConfig." in line
    ]
    own = [line for line in errors if re.search(r"msci|MsciConfig|observation\.|action", line, re.IGNORECASE)]
    return (own or errors or lines or ["(no output)"])[-1]


def failed_run(returncode: int, log: str) -> Outcome:
    return Outcome(False, f"lerobot-train exited {returncode}: {error_line(log)}")


def dataset(work: Path, name: str, **kwargs):
    """A toy dataset (4 episodes of 30 frames, 92 usable with horizon 16), made once per work dir."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root = work / "datasets" / name
    repo_id = f"local/faults_{name}"
    if (root / "meta" / "info.json").is_file():
        return LeRobotDataset(repo_id, root=root)
    shutil.rmtree(root, ignore_errors=True)
    return make_state_image_dataset(root, repo_id=repo_id, **kwargs)


def checkpoint(work: Path) -> Path:
    """The last checkpoint of the epoch-end run (state + image), made once per work dir."""
    model = work / "epoch_end" / "checkpoints" / "000016" / "pretrained_model"
    if not (model / "policy_postprocessor.json").is_file():
        outcome = epoch_end_batch_of_one(work)
        if not outcome.worked:
            raise RuntimeError(f"the checkpoint the inference cases use was not trained: {outcome.detail}")
    return model


def load_for_inference(model_dir: Path):
    """The policy and its saved processors, loaded as lerobot-eval and lerobot-rollout load them."""
    from lerobot.configs import PreTrainedConfig
    from lerobot.policies.factory import get_policy_class, make_pre_post_processors
    from lerobot.utils.import_utils import register_third_party_plugins

    register_third_party_plugins()  # as every LeRobot CLI does: imports lerobot_policy_msci
    cfg = PreTrainedConfig.from_pretrained(model_dir)
    cfg.pretrained_path = str(model_dir)
    policy = get_policy_class(cfg.type).from_pretrained(model_dir, config=cfg).eval()
    pre, post = make_pre_post_processors(policy_cfg=cfg, pretrained_path=str(model_dir))
    return policy, pre, post


def act(model_dir: Path, frame: dict) -> Outcome:
    """One control step as lerobot-eval takes it: pre-processor, select_action, post-processor."""
    policy, pre, post = load_for_inference(model_dir)
    try:
        action = post(policy.select_action(pre(frame)))
    except (ValueError, KeyError, TypeError) as error:
        return Outcome(False, f"{type(error).__name__}: {error}")
    return Outcome(
        True,
        f"action of shape {tuple(action.shape)}, dtype {action.dtype}, finite: "
        f"{bool(torch.isfinite(action).all())}",
    )


def env_frame(**replace) -> dict:
    """An observation as LeRobot's env and robot paths hand it to the pre-processor."""
    frame = {STATE: torch.randn(1, 4), CAM: torch.rand(1, 3, 32, 32)}
    frame.update(replace)
    return frame


def copy_checkpoint(work: Path, name: str) -> Path:
    target = work / "altered" / name
    shutil.rmtree(target, ignore_errors=True)
    shutil.copytree(checkpoint(work), target)
    return target


def tensors_equal(a: Path, b: Path) -> tuple[bool, int]:
    first, second = load_file(a), load_file(b)
    same = first.keys() == second.keys() and all(torch.equal(first[k], second[k]) for k in first)
    return same, len(first)


# ----------------------------------------------------------------------------- the cases


def epoch_end_batch_of_one(work: Path) -> Outcome:
    # 92 usable frames = 13 batches of 7 + 1: step 14 gets a one-sample batch. The resumed run (from step 8)
    # reaches it again.
    data = dataset(work, "state_image")
    out = work / "epoch_end"
    shutil.rmtree(out, ignore_errors=True)
    code, log = lerobot_train(train_args(data, out, 16, 7, 8), work)
    if code:
        return failed_run(code, log)
    config = out / "checkpoints" / "000008" / "pretrained_model" / "train_config.json"
    code, log = lerobot_train([f"--config_path={config}", "--resume=true"], work)
    if code:
        return failed_run(code, f"resumed run: {log}")
    return Outcome(
        True,
        "trained 16 steps through the one-sample batch at step 14, and resumed from step 8 through it again",
    )


def nan_weight(work: Path) -> Outcome:
    model = copy_checkpoint(work, "nan_weight")
    weights = load_file(model / "model.safetensors")
    name = next(k for k in weights if k.startswith("model.velocity") and weights[k].is_floating_point())
    weights[name].view(-1)[0] = float("nan")
    save_file(weights, model / "model.safetensors")
    return act(model, env_frame())


def nan_action_statistics(work: Path) -> Outcome:
    model = copy_checkpoint(work, "nan_action_stats")
    stats_file = next(model.glob("policy_postprocessor_step_*unnormalizer*.safetensors"))
    stats = load_file(stats_file)
    for key in stats:
        if key.startswith("action."):
            stats[key] = torch.full_like(stats[key], float("nan"))
    save_file(stats, stats_file)
    return act(model, env_frame())


def nan_frame(work: Path, *extra: str) -> Outcome:
    data = dataset(work, "nan_frame", with_image=False, nan_state_frame=45)
    out = work / f"nan_frame{len(extra)}"
    shutil.rmtree(out, ignore_errors=True)
    code, log = lerobot_train(train_args(data, out, 8, 4, 8, *extra), work)
    return failed_run(code, log) if code else Outcome(True, "trained (on NaN statistics)")


def skipped_share(work: Path) -> Outcome:
    """Non-finite batches with finite statistics, skipped one after another, as lerobot-train's loop calls
    forward: training must stop once they are more than a small share."""
    policy, pre, _ = load_for_inference(checkpoint(work))
    policy.config.on_nonfinite_batch = "skip"
    policy.train()
    cfg = policy.config
    batch = {
        STATE: torch.full((4, cfg.n_obs_steps, 4), float("nan")),
        CAM: torch.rand(4, cfg.n_obs_steps, 3, 32, 32),
        "action": torch.zeros(4, cfg.horizon, 2),
        "action_is_pad": torch.zeros(4, cfg.horizon, dtype=torch.bool),
    }
    for step in range(1, 101):
        try:
            policy.forward(pre(batch))
        except ValueError as error:
            return Outcome(False, f"ValueError at batch {step}: {error}")
    return Outcome(True, "100 non-finite batches skipped without stopping")


def size_one_features(work: Path) -> Outcome:
    data = dataset(work, "size_one", with_image=False, state_dim=1, action_dim=1)
    out = work / "size_one"
    shutil.rmtree(out, ignore_errors=True)
    code, log = lerobot_train(train_args(data, out, 8, 4, 8), work)
    if code:
        return failed_run(code, log)
    outcome = act(out / "checkpoints" / "000008" / "pretrained_model", {STATE: torch.randn(1, 1)})
    return Outcome(
        outcome.worked, f"trained 8 steps on a (1,) state and a (1,) action; then {outcome.detail}"
    )


def colliding_keys(work: Path) -> Outcome:
    try:
        msci_policy({"observation.a.b": (3,), "observation.a__b": (3,)}, 2, DEFAULT_NETWORK)
    except ValueError as error:
        return Outcome(False, f"ValueError: {error}")
    return Outcome(True, "built a policy")


def empty_action(work: Path) -> Outcome:
    try:  # LeRobot refuses to write such a dataset; a config built by hand still reaches the policy.
        dataset(work, "empty_action", with_image=False, action_dim=0)
        recorded = "LeRobot wrote the dataset"
    except ValueError as error:
        recorded = f"LeRobot refuses to record it ({error})"
    try:
        msci_policy({STATE: (4,)}, 0, DEFAULT_NETWORK)
    except ValueError as error:
        return Outcome(False, f"{recorded}; a policy built by hand: ValueError: {error}")
    return Outcome(True, f"{recorded}; a policy was built")


def config_error(work: Path, *override: str) -> Outcome:
    data = dataset(work, "state_image")
    code, log = lerobot_train(train_args(data, work / "config_error", 8, 4, 8, *override), work)
    return failed_run(code, log) if code else Outcome(True, "trained")


def kill_during_checkpoint_write(work: Path) -> Outcome:
    """kill -9 while checkpoint 16 is being written, resume: step 24 must equal an uninterrupted run's."""
    data = dataset(work, "state_only", with_image=False)  # batch 4 divides its 92 usable frames
    runs = {name: work / "kill" / name for name in ("uninterrupted", "killed")}
    for out in runs.values():
        shutil.rmtree(out, ignore_errors=True)
    code, log = lerobot_train(train_args(data, runs["uninterrupted"], 24, 4, 8), work)
    if code:
        return failed_run(code, log)
    partial = runs["killed"] / "checkpoints" / "000016"
    # Popen, not run_cli: the run is killed from here mid-write.
    proc = subprocess.Popen(
        [str(BIN / "lerobot-train"), *train_args(data, runs["killed"], 24, 4, 8)],
        cwd=work,
        env=cli_env(1, work_env(work)),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    # Kill as soon as the checkpoint's first file appears: mid-write.
    while proc.poll() is None and not (partial.exists() and any(p.is_file() for p in partial.rglob("*"))):
        time.sleep(0.0005)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    last = (runs["killed"] / "checkpoints" / "last").resolve().name
    written = sorted(p.relative_to(partial).as_posix() for p in partial.rglob("*") if p.is_file())
    if last != "000008":
        return Outcome(
            False, f"the kill came after checkpoint 16 was complete (last -> {last}); not a mid-write kill"
        )
    config = runs["killed"] / "checkpoints" / "last" / "pretrained_model" / "train_config.json"
    code, log = lerobot_train([f"--config_path={config}", "--resume=true"], work)
    if code:
        return failed_run(code, f"resumed run: {log}")
    same, count = tensors_equal(
        runs["killed"] / "checkpoints" / "000024" / "pretrained_model" / "model.safetensors",
        runs["uninterrupted"] / "checkpoints" / "000024" / "pretrained_model" / "model.safetensors",
    )
    detail = (
        f"killed with {len(written)} file(s) of checkpoint 16 written ({', '.join(written) or 'none'}); "
        f"'last' still named 000008; resumed from it: the {count} tensors at step 24 are "
        f"{'bit-identical to' if same else 'DIFFERENT from'} the uninterrupted run's"
    )
    return Outcome(same, detail)


def frame_case(**replace) -> Callable[[Path], Outcome]:
    return lambda work: act(checkpoint(work), env_frame(**replace))


CASES = {
    "epoch_end_batch_of_one": Case(
        "the last batch of an epoch holds one sample (92 usable frames, --batch_size=7), in a run and its resume",
        "lerobot-train, then lerobot-train --resume",
        epoch_end_batch_of_one,
        r"^trained 16 steps",
        should_work=True,
    ),
    "nan_weight": Case(
        "a checkpoint with one NaN weight",
        "make_policy path + pre-processor + select_action",
        nan_weight,
        r"weights are: 1 tensor\(s\) hold NaN or inf, e.g. \['model.velocity",
    ),
    # Finite but absurd observations are not refused (a dimension that was constant in the training data makes
    # large normalized values legitimate); only what makes the actions non-finite is.
    "huge_observation_1e13": Case(
        "a finite state of 1e13",
        "pre-processor + select_action",
        frame_case(**{STATE: torch.full((1, 4), 1e13)}),
        r"finite: True",
        should_work=True,
    ),
    "huge_observation_1e25": Case(
        "a finite state of 1e25",
        "pre-processor + select_action",
        frame_case(**{STATE: torch.full((1, 4), 1e25)}),
        r"not finite; the weights are finite; the largest normalized observation is .* in "
        r"observation.state",
    ),
    "nan_action_statistics": Case(
        "NaN action statistics in the saved post-processor",
        "pre-processor + select_action + post-processor",
        nan_action_statistics,
        r"action: not finite after unnormalization at dimension\(s\) \[0, 1\]",
    ),
    "nan_frame": Case(
        "one NaN frame in the dataset (NaN statistics)",
        "lerobot-train",
        nan_frame,
        r"observation.state: the dataset statistic 'min' is not finite at dimension\(s\) \[0, 1, 2, 3\]",
    ),
    "nan_frame_skip": Case(
        "one NaN frame in the dataset, with --policy.on_nonfinite_batch=skip",
        "lerobot-train",
        lambda work: nan_frame(work, "--policy.on_nonfinite_batch=skip"),
        r"observation.state: the dataset statistic 'min' is not finite",
    ),
    "skipped_share": Case(
        "every training batch non-finite under on_nonfinite_batch=skip (statistics finite)",
        "pre-processor + forward, as lerobot-train's loop",
        skipped_share,
        r"at batch 11: msci: 11 of 11 training batches were skipped",
    ),
    "wrong_state_size": Case(
        "a 6-dim state for a 4-dim policy",
        "pre-processor + select_action",
        frame_case(**{STATE: torch.randn(1, 6)}),
        r"observation.state: expected shape \(4,\).*got \(1, 6\)",
    ),
    "hwc_image": Case(
        "a channel-last (HWC) image",
        "pre-processor + select_action",
        frame_case(**{CAM: torch.rand(1, 32, 32, 3)}),
        r"observation.images.cam: expected shape \(3, 32, 32\).*got \(1, 32, 32, 3\) \(this looks like "
        r"a channel-last HWC image",
    ),
    "one_channel_image": Case(
        "a 1-channel image for a 3-channel policy",
        "pre-processor + select_action",
        frame_case(**{CAM: torch.rand(1, 1, 32, 32)}),
        r"observation.images.cam: expected shape \(3, 32, 32\).*got \(1, 1, 32, 32\)",
    ),
    "uint8_image": Case(
        "a uint8 image (0-255)",
        "pre-processor + select_action",
        frame_case(**{CAM: torch.randint(0, 255, (1, 3, 32, 32), dtype=torch.uint8)}),
        r"observation.images.cam: expected a floating-point image in \[0, 1\].*got dtype torch.uint8",
    ),
    "float64_state": Case(
        "a float64 state (numpy's default)",
        "pre-processor + select_action",
        frame_case(**{STATE: torch.randn(1, 4, dtype=torch.float64)}),
        r"^action of shape \(1, 2\), dtype torch.float32, finite: True",
        should_work=True,
    ),
    "missing_feature": Case(
        "no image in the observation",
        "pre-processor + select_action",
        lambda work: act(checkpoint(work), {STATE: torch.randn(1, 4)}),
        r"missing \['observation.images.cam'\]",
    ),
    "size_one_features": Case(
        "a state and an action of shape (1,)",
        "dataset creation + lerobot-train + pre-processor + select_action",
        size_one_features,
        r"^trained 8 steps.*action of shape \(1, 1\)",
        should_work=True,
    ),
    "colliding_keys": Case(
        "features observation.a.b and observation.a__b",
        "policy creation (as make_policy)",
        colliding_keys,
        r"\['observation.a.b', 'observation.a__b'\] would share one encoder",
    ),
    "empty_action": Case(
        "an action of shape (0,)",
        "dataset creation; policy creation",
        empty_action,
        r"action: expected a feature with at least one element, got shape \(0,\)",
    ),
    "config_horizon": Case(
        "--policy.horizon=0",
        "lerobot-train",
        lambda work: config_error(work, "--policy.horizon=0"),
        r"MsciConfig.horizon must be >= 1; got 0",
    ),
    "config_aga_c": Case(
        "--policy.aga_c_init=2",
        "lerobot-train",
        lambda work: config_error(work, "--policy.aga_c_init=2"),
        r"MsciConfig.aga_c_init must be in \(0, 1\]; got 2",
    ),
    "kill_during_checkpoint": Case(
        "kill -9 while a checkpoint is being written, then resume",
        "lerobot-train, kill -9, lerobot-train --resume",
        kill_during_checkpoint_write,
        r"bit-identical",
        should_work=True,
    ),
}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--cases", nargs="+", default=list(CASES), choices=list(CASES))
    parser.add_argument("--work-dir", type=Path, default=Path("outputs/faults"))
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args(argv)
    args.work_dir.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(1)
    rows, raw = [], {}
    for name in tqdm(args.cases, desc="fault cases"):
        case = CASES[name]
        start = time.perf_counter()
        outcome = case.run(args.work_dir.resolve())
        held = case.holds(outcome)
        raw[name] = {
            "fault": case.fault,
            "tried_through": case.tried_through,
            "worked": outcome.worked,
            "detail": outcome.detail,
            "as_expected": held,
            "seconds": round(time.perf_counter() - start, 1),
        }
        detail = outcome.detail.replace("|", "\\|").replace("\n", " ")
        rows.append(
            f"| {name} | {case.fault} | {case.tried_through} | {'works' if outcome.worked else 'error'}: "
            f"{detail} | {'yes' if held else '**no**'} |"
        )
    lines = header_lines(
        "Faults tried as a hostile user would, and what each now gets",
        False,
        command_line(__file__, argv),
        [
            "each case builds its own toy dataset or checkpoint; lerobot-train runs use a small "
            "network (" + " ".join(SMALL_NETWORK_ARGS) + ")"
        ],
    )
    lines += [
        "| case | fault | tried through | what the user now gets | holds |",
        "|---|---|---|---|---|",
        *rows,
    ]
    write_results(args.out, lines, raw)
    return 0 if all(r["as_expected"] for r in raw.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
