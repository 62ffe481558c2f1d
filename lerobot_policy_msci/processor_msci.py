"""Pre- and post-processing pipelines of the MSCI policy."""

from __future__ import annotations

from typing import Any

import torch

from lerobot.processor import PolicyAction, PolicyProcessorPipeline, make_default_pre_post_processors

from .configuration_msci import MsciConfig


def make_msci_pre_post_processors(
    config: MsciConfig,
    dataset_stats: dict[str, dict[str, torch.Tensor]] | None = None,
    **kwargs: Any,
) -> tuple[
    PolicyProcessorPipeline[dict[str, Any], dict[str, Any]],
    PolicyProcessorPipeline[PolicyAction, PolicyAction],
]:
    """LeRobot's standard pipelines, as for Diffusion Policy.

    Pre-processing renames observations, adds a batch dimension, moves tensors to the policy's device
    and normalizes inputs and actions with ``dataset_stats`` (actions to [-1, 1], the scale of the
    Gaussian prior). Post-processing unnormalizes actions and moves them to the CPU. Extra keyword
    arguments that LeRobot passes (for example ``dataset_meta``) are not needed.
    """
    return make_default_pre_post_processors(config, dataset_stats, normalizer_device=config.device)
