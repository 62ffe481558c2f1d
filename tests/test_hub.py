"""Push through the real lerobot-train CLI to a fake hub (HTTP layer patched), then pull the pushed
files back from a folder laid out as a hub snapshot, offline."""

import base64
import json
import sys
import textwrap
from pathlib import Path

import pytest
from fake_hub import FakeHub
from msci_bench.runs import run_cli
from msci_bench.tiny_policy import SMALL_NETWORK_ARGS

REPO_ID = "tester/msci_tiny"


@pytest.fixture(scope="module")
def pushed(state_image_dataset, tmp_path_factory):
    work = tmp_path_factory.mktemp("hub")
    capture = work / "capture.json"
    env = {
        "HF_HUB_OFFLINE": "0",
        "HF_TOKEN": "hf_fake_token_for_tests",
        "HF_LEROBOT_HOME": str(work / "home"),
        "HF_HUB_DISABLE_XET": "1",
        "WANDB_MODE": "disabled",
    }
    args = [
        sys.executable,
        str(Path(__file__).parent / "fake_hub.py"),
        "--capture",
        str(capture),
        f"--dataset.repo_id={state_image_dataset.repo_id}",
        f"--dataset.root={state_image_dataset.root}",
        "--policy.type=msci",
        "--policy.push_to_hub=true",
        f"--policy.repo_id={REPO_ID}",
        "--policy.device=cpu",
        *SMALL_NETWORK_ARGS,
        "--steps=4",
        "--batch_size=4",
        "--save_freq=4",
        "--log_freq=2",
        "--num_workers=0",
        "--wandb.enable=false",
        f"--output_dir={work / 'run'}",
    ]
    run_cli(args, cwd=work, env=env, timeout=600)
    captured = json.loads(capture.read_text())
    hub = FakeHub()
    hub.files = captured["files"]
    return hub, captured["requests"], work


def _text(hub, path):
    return base64.b64decode(hub.files[REPO_ID][path]).decode()


def test_push_uploads_weights_config_processors_and_card(pushed):
    hub, requests, _ = pushed
    assert "POST /api/repos/create" in requests
    files = set(hub.files[REPO_ID])
    expected = {
        "model.safetensors",
        "config.json",
        "train_config.json",
        "README.md",
        "policy_preprocessor.json",
        "policy_postprocessor.json",
    }
    assert expected <= files, files
    assert any(f.startswith("policy_preprocessor_step_") and f.endswith(".safetensors") for f in files)
    assert json.loads(_text(hub, "config.json"))["type"] == "msci"


def test_card_tells_readers_to_install_the_plugin(pushed):
    hub, _, _ = pushed
    card = _text(hub, "README.md")
    assert "pip install lerobot_policy_msci" in card
    assert f"--policy.path={REPO_ID}" in card
    assert '"consistency_schedule": "4-8-2"' in card
    assert "steps: 4" in card and "batch size: 4" in card
    assert card.startswith("---\nlibrary_name: lerobot")


def test_pull_from_hub_snapshot_loads_the_pushed_policy(pushed, state_image_dataset):
    hub, _, work = pushed
    cache = work / "hf_cache"
    hub.write_snapshot(cache, REPO_ID)
    script = textwrap.dedent(f"""
        import torch
        from safetensors.torch import load_file
        from huggingface_hub import hf_hub_download
        from lerobot.configs import PreTrainedConfig
        from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata
        from lerobot.policies.factory import make_policy, make_pre_post_processors
        from lerobot.utils.import_utils import register_third_party_plugins

        register_third_party_plugins()
        cfg = PreTrainedConfig.from_pretrained("{REPO_ID}")
        cfg.pretrained_path = "{REPO_ID}"
        meta = LeRobotDatasetMetadata("{state_image_dataset.repo_id}", root="{state_image_dataset.root}")
        policy = make_policy(cfg, ds_meta=meta)
        pre, post = make_pre_post_processors(cfg, pretrained_path="{REPO_ID}")
        pushed = load_file(hf_hub_download("{REPO_ID}", "model.safetensors"))
        state = policy.state_dict()
        assert set(pushed) <= set(state)
        assert all(torch.equal(pushed[k], state[k].cpu()) for k in pushed)
        frame = {{"observation.state": torch.randn(4), "observation.images.cam": torch.rand(3, 32, 32)}}
        action = post(policy.select_action(pre(frame)))
        assert action.shape == (1, 2), action.shape
        print("PULLED", type(policy).__name__, policy.name)
    """)
    env = {"HF_HUB_CACHE": str(cache), "HF_LEROBOT_HOME": str(work / "home")}
    output = run_cli([sys.executable, "-c", script], cwd=work, env=env, timeout=300).output
    assert "PULLED MsciPolicy msci" in output
