"""`--policy.<field>=<value>` arguments read as LeRobot's CLIs read them: by draccus, into the config class that
`--policy.type` names (lerobot-train), or onto a checkpoint's saved config (lerobot-eval). What comes back is
what the policy gets: `--policy.use_aga=false` is False, not the string "false"."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import draccus
from lerobot.configs.parser import get_cli_overrides
from lerobot.configs.policies import PreTrainedConfig
from lerobot.configs.train import TrainPipelineConfig

import lerobot_policy_msci  # noqa: F401  (registers --policy.type=msci, as the CLIs' plugin discovery does)


@dataclass
class _PolicyArguments:
    """The --policy.* part of a lerobot-train command line."""

    policy: PreTrainedConfig


def policy_config(args: Sequence[str]) -> PreTrainedConfig:
    """The policy config lerobot-train builds from the --policy.* arguments among ``args``: --policy.type picks
    the class, and of a field given twice the later value wins. The other arguments are left out."""
    return draccus.parse(_PolicyArguments, args=[arg for arg in args if arg.startswith("--policy.")]).policy


def train_config(args: Sequence[str]) -> TrainPipelineConfig:
    """The config lerobot-train reads from its arguments ``args``, before it validates it against the dataset."""
    return draccus.parse(TrainPipelineConfig, args=list(args))


def pretrained_policy_config(checkpoint: Path, args: Sequence[str]) -> PreTrainedConfig:
    """A checkpoint's saved policy config with the --policy.* arguments among ``args`` applied, as lerobot-eval
    applies them."""
    return PreTrainedConfig.from_pretrained(checkpoint, cli_overrides=get_cli_overrides("policy", list(args)))
