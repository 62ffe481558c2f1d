"""Multi-process training (`accelerate launch`, DDP over gloo on CPU) and mixed precision."""

import contextlib
import json
import math
import os
import re
import signal
import socket
import subprocess
from pathlib import Path

import psutil
import pytest
import torch
from msci_bench.runs import BIN, run_cli
from msci_bench.tiny_policy import SIX_STEP_RUN_ARGS, SMALL_NETWORK_ARGS
from safetensors.torch import load_file
from test_policy import _policy, _train_batch
from test_train_cli import AGA_METRICS

HERE = Path(__file__).parent
HANG_TIMEOUT_S = 300  # a run takes 10-40 s on two loaded cores


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _accelerate_launch(args, cwd, env=None):
    """Two CPU processes: accelerate's multi-process launcher (torch.distributed.run underneath); with the
    policy on CPU, LeRobot's Accelerator(cpu=True) then trains with DDP over gloo."""
    cmd = [
        str(BIN / "accelerate"),
        "launch",
        "--multi_gpu",
        "--num_processes",
        "2",
        "--num_machines",
        "1",
        "--mixed_precision",
        "no",
        "--dynamo_backend",
        "no",
        "--main_process_port",
        str(_free_port()),
        *args,
    ]
    # PYTHONFAULTHANDLER: on SIGABRT every Python process of the run prints the stack of each of its threads.
    proc = subprocess.Popen(
        cmd,
        cwd=cwd,
        env=dict(os.environ, PYTHONFAULTHANDLER="1", **(env or {})),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        output, _ = proc.communicate(timeout=HANG_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        # A hang: have the launcher and the workers print where they are, then kill them all. The workers
        # run in sessions of their own (torch.distributed.run), so they are found as the launcher's
        # descendants; killing only the launcher would leave them blocked on its store, holding the pipe.
        launcher = psutil.Process(proc.pid)
        processes = [launcher, *launcher.children(recursive=True)]
        for process in processes:
            with contextlib.suppress(psutil.NoSuchProcess):
                process.send_signal(signal.SIGABRT)
        _, alive = psutil.wait_procs(processes, timeout=10)
        for process in alive:
            with contextlib.suppress(psutil.NoSuchProcess):
                process.kill()
        output, _ = proc.communicate()
        raise AssertionError(  # noqa: B904 - the hang, not the timeout, is the failure
            f"two-process run hung for {HANG_TIMEOUT_S} s; its output ended with:\n{output[-8000:]}"
        )
    assert proc.returncode == 0, output[-5000:]
    return output


def test_aga_under_ddp_matches_one_process_on_the_global_batch(tmp_path):
    _accelerate_launch([str(HERE / "distributed_aga_check.py"), str(tmp_path / "rank_RANK.json")], tmp_path)
    ranks = [json.loads((tmp_path / f"rank_{r}.json").read_text()) for r in (0, 1)]
    assert all(r["world"] == 2 for r in ranks)
    for rank in ranks:
        branches = set()
        for step in rank["steps"]:
            # DDP's synchronised gradient is the single-process gradient on the whole batch...
            assert step["grad_error"] < 1e-6, step
            # ...and α is the same on both processes and equal to the single-process α.
            # (Without the all-reduce they differ by about 1e-2; summation order may differ in the last bits.)
            (a0, c0), (a1, c1) = step["alphas_all_ranks"]
            assert a0 == pytest.approx(a1, abs=1e-9) and c0 == pytest.approx(c1, abs=1e-9), step
            assert step["alpha1"] == pytest.approx(step["ref_alpha1"], abs=1e-6)
            branches.add(step["branch_pcgrad"])
        assert branches == {0.0, 1.0}  # both PCGrad and the closed form were exercised


def test_lerobot_train_with_two_processes(state_image_dataset, tmp_path):
    out = tmp_path / "run"
    log = _accelerate_launch(
        [
            str(BIN / "lerobot-train"),
            f"--dataset.repo_id={state_image_dataset.repo_id}",
            f"--dataset.root={state_image_dataset.root}",
            "--policy.type=msci",
            "--policy.push_to_hub=false",
            "--policy.device=cpu",
            "--policy.use_aga=true",
            "--policy.aga_n_start=4",
            *SMALL_NETWORK_ARGS,
            "--steps=8",
            "--batch_size=4",
            "--save_freq=8",
            "--log_freq=4",
            "--num_workers=0",
            "--wandb.enable=false",
            f"--output_dir={out}",
        ],
        tmp_path,
        env={"HF_HUB_OFFLINE": "1", "HF_LEROBOT_HOME": str(tmp_path / "home")},
    )
    assert "Effective batch size: 4 x 2 = 8" in log
    for name in AGA_METRICS:
        assert re.search(rf"\b{name}:-?[0-9]", log), name
    weights = load_file(out / "checkpoints" / "000008" / "pretrained_model" / "model.safetensors")
    assert int(weights["aga.step"]) == 8 and int(weights["training_step"]) == 8


def test_bf16_autocast_keeps_aga_finite():
    policy = _policy(aga_n_start=1).train()
    optimizer = torch.optim.AdamW(policy.get_optim_params(), lr=1e-3)
    batch = _train_batch(policy)
    for _ in range(3):
        with torch.autocast("cpu", dtype=torch.bfloat16):
            loss, info = policy(batch)
        loss.backward()
        assert all(p.grad is None or torch.isfinite(p.grad).all() for p in policy.parameters())
        optimizer.step()
        optimizer.zero_grad()
        assert all(math.isfinite(v) for v in info.values()), info
    assert info["aga_pcgrad"] == 0.0
    assert all(torch.isfinite(v).all() for v in policy.aga.state_dict().values())


def test_lerobot_train_with_amp(state_image_dataset, tmp_path):
    log = run_cli(
        [
            str(BIN / "lerobot-train"),
            f"--dataset.repo_id={state_image_dataset.repo_id}",
            f"--dataset.root={state_image_dataset.root}",
            "--policy.type=msci",
            "--policy.push_to_hub=false",
            "--policy.device=cpu",
            "--policy.use_amp=true",
            "--policy.use_aga=true",
            "--policy.aga_n_start=2",
            *SMALL_NETWORK_ARGS,
            *SIX_STEP_RUN_ARGS,
            f"--output_dir={tmp_path / 'run'}",
        ],
        cwd=tmp_path,
        env={"HF_LEROBOT_HOME": str(tmp_path / "home")},
        timeout=600,
    ).output
    assert "'use_amp': True" in log
    for name in ("alpha1", "aga_c", "grad_norm_fm", "grad_norm_mc", "loss_fm", "loss_mc"):
        values = [float(v) for v in re.findall(rf"\b{name}:(-?[0-9.e+-]+|nan|inf)", log)]
        assert values and all(math.isfinite(v) for v in values), (name, values)
