"""The real `lerobot-train` CLI trains msci, checkpoints it and resumes it."""

import re
import shutil

import pytest
from msci_bench.runs import BIN, run_cli
from msci_bench.tiny_policy import SMALL_NETWORK_ARGS
from safetensors.torch import load_file

AGA_METRICS = ["loss_fm", "loss_mc", "alpha1", "alpha2", "aga_c", "grad_cos", "grad_norm_fm", "grad_norm_mc"]


def _run(args, cwd, home):
    """lerobot-train's output; fails the test with its tail unless it exits 0."""
    return run_cli(
        [str(BIN / "lerobot-train"), *args],
        cwd=cwd,
        timeout=600,
        env={"HF_LEROBOT_HOME": str(home), "WANDB_MODE": "disabled"},
    ).output


def _last_metric(log, name):
    values = re.findall(rf"\b{name}:(-?[0-9.e+-]+)", log)
    assert values, f"{name} was never logged"
    return float(values[-1])


@pytest.fixture(scope="module")
def trained_run(state_image_dataset, tmp_path_factory):
    out = tmp_path_factory.mktemp("train") / "run"
    home = out.parent / "home"
    args = [
        f"--dataset.repo_id={state_image_dataset.repo_id}",
        f"--dataset.root={state_image_dataset.root}",
        "--policy.type=msci",
        "--policy.push_to_hub=false",
        "--policy.device=cpu",
        "--policy.use_aga=true",
        "--policy.aga_n_start=8",
        *SMALL_NETWORK_ARGS,
        "--steps=24",
        "--batch_size=4",
        "--save_freq=12",
        "--log_freq=4",
        "--num_workers=0",
        "--wandb.enable=false",
        f"--output_dir={out}",
    ]
    log = _run(args, out.parent, home)
    # Batch 4 divides the 92 usable frames (4 episodes x (30 - drop_n_last_frames 7)), so every batch is
    # full: LeRobot 0.6.1 places a resumed run's data by step x batch size, which is off by the short
    # batch that ends an epoch when it is not.
    # Keep the uninterrupted run's final checkpoint before the resumed run overwrites it.
    final = out.parent / "uninterrupted_final"
    shutil.copytree(out / "checkpoints" / "000024" / "pretrained_model", final)
    return out, home, log, final


def test_train_logs_aga_metrics_and_writes_checkpoints(trained_run):
    out, _, log, _ = trained_run
    for name in AGA_METRICS:
        _last_metric(log, name)
    # The PCGrad warm-up (8 steps) is over by the last log line, the closed form is in use.
    assert _last_metric(log, "aga_pcgrad") == 0.0
    for step in ("000012", "000024"):
        model_dir = out / "checkpoints" / step / "pretrained_model"
        for name in (
            "model.safetensors",
            "config.json",
            "train_config.json",
            "policy_preprocessor.json",
            "policy_postprocessor.json",
        ):
            assert (model_dir / name).is_file(), f"{step}/{name} missing"
        assert (out / "checkpoints" / step / "training_state" / "optimizer_state.safetensors").is_file()
    weights = load_file(out / "checkpoints" / "000024" / "pretrained_model" / "model.safetensors")
    assert int(weights["aga.step"]) == 24 and int(weights["training_step"]) == 24
    assert weights["model.codebook.entries"].shape == (64, 16, 2)


def test_resume_continues_from_saved_aga_state(trained_run):
    out, home, first_log, uninterrupted = trained_run
    mid = load_file(out / "checkpoints" / "000012" / "pretrained_model" / "model.safetensors")
    assert int(mid["aga.step"]) == 12 and int(mid["training_step"]) == 12
    config = out / "checkpoints" / "000012" / "pretrained_model" / "train_config.json"
    log = _run([f"--config_path={config}", "--resume=true"], out.parent, home)
    logged_steps = [int(s) for s in re.findall(r"\bstep:(\d+)\b", log)]
    assert logged_steps and min(logged_steps) > 12, logged_steps
    resumed = load_file(out / "checkpoints" / "000024" / "pretrained_model" / "model.safetensors")
    first = load_file(uninterrupted / "model.safetensors")
    # On CPU the resumed run is the uninterrupted run: every weight, the AGA state (c, last losses,
    # step), the schedule's step counter and the codebook are equal at step 24.
    assert set(resumed) == set(first)
    different = [k for k in first if not (resumed[k] == first[k]).all()]
    assert not different, different
    assert int(resumed["aga.step"]) == 24 and int(resumed["training_step"]) == 24
    assert (resumed["model.codebook.entries"] == mid["model.codebook.entries"]).all()

    # The loss curve continues where it left off: the same values at the same steps.
    def curve(text):
        return dict(re.findall(r"\bstep:(\d+) .*?\bloss:([0-9.]+)", text))

    resumed_curve, first_curve = curve(log), curve(first_log)
    assert resumed_curve and all(first_curve[step] == loss for step, loss in resumed_curve.items())
