"""The plugin is wired into LeRobot by name, with no patching."""

import importlib.metadata
import json
import logging
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
import torch
from lerobot.configs import PreTrainedConfig
from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata
from lerobot.policies.factory import (
    get_policy_class,
    make_policy,
    make_policy_config,
    make_pre_post_processors,
)
from msci_bench.tiny_policy import msci_config

import lerobot_policy_msci
from lerobot_policy_msci import MsciConfig, MsciPolicy, make_msci_pre_post_processors

ROOT = Path(__file__).parents[1]
NAME = "msci"


def test_distribution_name_carries_the_discovery_prefix():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert project["name"] == "lerobot_policy_msci"
    assert importlib.metadata.metadata("lerobot_policy_msci")["Name"] == "lerobot_policy_msci"
    assert importlib.metadata.metadata("lerobot_policy_msci")["Name"].startswith("lerobot_policy_")
    assert project["name"] == lerobot_policy_msci.__name__


def test_name_is_spelled_identically_everywhere():
    assert MsciConfig().type == NAME
    assert MsciPolicy.name == NAME
    assert MsciPolicy.config_class is MsciConfig
    assert make_msci_pre_post_processors.__name__ == f"make_{NAME}_pre_post_processors"
    assert MsciConfig.__name__.removesuffix("Config") + "Policy" == MsciPolicy.__name__
    assert MsciConfig.__module__.replace("configuration_", "modeling_") == MsciPolicy.__module__
    assert (
        MsciConfig.__module__.replace("configuration_", "processor_")
        == make_msci_pre_post_processors.__module__
    )


def test_factory_resolves_the_classes():
    assert NAME in PreTrainedConfig.get_known_choices()
    assert get_policy_class(NAME) is MsciPolicy
    assert isinstance(make_policy_config(NAME, device="cpu"), MsciConfig)


def test_lerobot_discovers_the_plugin_without_importing_it_first():
    script = (
        "import sys\n"
        "from lerobot.configs import PreTrainedConfig\n"
        "assert 'msci' not in PreTrainedConfig.get_known_choices()\n"
        "from lerobot.utils.import_utils import register_third_party_plugins\n"
        "register_third_party_plugins()\n"
        "assert 'lerobot_policy_msci' in sys.modules\n"
        "from lerobot.policies.factory import get_policy_class\n"
        "print(get_policy_class('msci').__name__)\n"
    )
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.strip().endswith("MsciPolicy")


def test_lerobot_s_torchcodec_traceback_is_shortened_to_one_line_once_the_plugin_is_imported(caplog):
    """LeRobot logs torchcodec's loading traceback when FFmpeg is missing; the plugin's filter (installed at
    import) keeps one line. The record is made here, so the test does not depend on this machine's FFmpeg."""
    from lerobot_policy_msci.torchcodec_warning import LEROBOT_LOGGER, SHORT_WARNING, TRACEBACK_MARKER

    traceback = f"Could not load libtorchcodec.\n{TRACEBACK_MARKER}\nFFmpeg version 8: OSError ...\n" * 3
    with caplog.at_level("WARNING", logger=LEROBOT_LOGGER):
        logging.getLogger(LEROBOT_LOGGER).warning("%s\nFalling back to 'pyav'.", traceback)
        logging.getLogger(LEROBOT_LOGGER).warning("another warning stays as it is")
    assert [r.getMessage() for r in caplog.records] == [SHORT_WARNING, "another warning stays as it is"]


def test_lerobot_train_lists_msci_as_a_policy_type():
    exe = Path(sys.executable).parent / "lerobot-train"
    out = subprocess.run([str(exe), "--help"], capture_output=True, text=True, timeout=120)
    assert "msci" in out.stdout


def test_save_pretrained_then_make_policy_gives_the_same_actions(state_image_dataset, tmp_path):
    meta = LeRobotDatasetMetadata(state_image_dataset.repo_id, root=state_image_dataset.root)
    cfg = msci_config(codebook_size=32)  # not the default size: it must travel with the checkpoint
    policy = make_policy(cfg, ds_meta=meta)
    # Non-zero output weights so that actions depend on the weights (the output layer starts at zero).
    torch.manual_seed(0)
    with torch.no_grad():
        for p in policy.parameters():
            p.add_(0.05 * torch.randn_like(p))
    policy.eval()
    save_dir = tmp_path / "pretrained"
    policy.save_pretrained(save_dir)
    assert json.loads((save_dir / "config.json").read_text())["type"] == NAME

    loaded_cfg = PreTrainedConfig.from_pretrained(save_dir)
    assert isinstance(loaded_cfg, MsciConfig) and loaded_cfg.codebook_size == 32
    loaded_cfg.pretrained_path = save_dir
    loaded = make_policy(loaded_cfg, ds_meta=meta)
    assert isinstance(loaded, MsciPolicy)

    batch = {"observation.state": torch.randn(3, 2, 4), "observation.images.cam": torch.rand(3, 2, 3, 32, 32)}
    noise = torch.randn(3, cfg.horizon, 2)
    expected = policy.predict_action_chunk(batch, noise=noise)
    got = loaded.predict_action_chunk(batch, noise=noise)
    assert expected.shape == (3, cfg.n_action_steps, 2)
    assert expected.abs().sum() > 0
    torch.testing.assert_close(got, expected)
    # The codebook travels with the weights: codebook draws also agree.
    torch.testing.assert_close(loaded.model.codebook.entries, policy.model.codebook.entries)


def test_processors_normalize_actions_to_unit_range(state_image_dataset):
    meta = LeRobotDatasetMetadata(state_image_dataset.repo_id, root=state_image_dataset.root)
    cfg = msci_config()
    make_policy(cfg, ds_meta=meta)
    pre, post = make_pre_post_processors(cfg, dataset_stats=meta.stats)
    stats = meta.stats["action"]
    frame = {
        "observation.state": torch.zeros(4),
        "observation.images.cam": torch.rand(3, 32, 32),
        "action": torch.as_tensor(stats["max"], dtype=torch.float32),
    }
    out = pre(frame)
    torch.testing.assert_close(out["action"], torch.ones(1, 2))
    torch.testing.assert_close(
        post(torch.ones(1, 2)), torch.as_tensor(stats["max"], dtype=torch.float32)[None]
    )


def test_narrow_state_ranges_are_widened_so_that_their_noise_stays_small():
    # A state of two joints: the first moves over [0, 2], the second is sensor noise about 0.3.
    stats = {
        "observation.state": {
            "min": torch.tensor([0.0, 0.2999]),
            "max": torch.tensor([2.0, 0.3001]),
            "mean": torch.tensor([1.0, 0.3]),
            "std": torch.tensor([0.5, 1e-4]),
        },
        "action": {"min": torch.tensor([-1.0]), "max": torch.tensor([1.0])},
    }
    frame = {"observation.state": torch.tensor([2.0, 0.3001]), "action": torch.tensor([0.5])}
    state = {"observation.state": (2,)}
    plain = make_msci_pre_post_processors(msci_config(state, action_dim=1), stats)[0](frame)
    torch.testing.assert_close(plain["observation.state"], torch.tensor([[1.0, 1.0]]))

    cfg = msci_config(state, action_dim=1, min_state_range=0.05)
    widened = make_msci_pre_post_processors(cfg, stats)[0](frame)
    # The moving joint keeps its range; the noise's 1e-4 is 1e-4 / 0.05 * 2 of the unit range, about its centre.
    torch.testing.assert_close(widened["observation.state"], torch.tensor([[1.0, 0.004]]))
    torch.testing.assert_close(widened["action"], plain["action"])
    # The dataset's stats are kept.
    assert stats["observation.state"]["max"][1].item() == pytest.approx(0.3001)
