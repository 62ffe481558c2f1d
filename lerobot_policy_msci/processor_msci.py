"""Pre- and post-processing pipelines of the MSCI policy."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from lerobot.configs import FeatureType, NormalizationMode, PipelineFeatureType, PolicyFeature
from lerobot.processor import (
    ObservationProcessorStep,
    PolicyAction,
    PolicyActionProcessorStep,
    PolicyProcessorPipeline,
    ProcessorStepRegistry,
)
from lerobot.processor.factory import make_default_policy_processor_steps, make_policy_processor_pipelines
from torch import Tensor

from .configuration_msci import MsciConfig

# The statistics each normalization mode divides or shifts by.
STATS_USED = {
    NormalizationMode.MEAN_STD: ("mean", "std"),
    NormalizationMode.MIN_MAX: ("min", "max"),
    NormalizationMode.QUANTILES: ("q01", "q99"),
    NormalizationMode.QUANTILE10: ("q10", "q90"),
}


def make_msci_pre_post_processors(
    config: MsciConfig,
    dataset_stats: dict[str, dict[str, torch.Tensor]] | None = None,
    **kwargs: Any,
) -> tuple[
    PolicyProcessorPipeline[dict[str, Any], dict[str, Any]],
    PolicyProcessorPipeline[PolicyAction, PolicyAction],
]:
    """LeRobot's standard pipelines, as for Diffusion Policy, with msci's input and output checks.

    Pre-processing renames observations, checks them against the policy's features (shape, dtype; floating
    dtypes are cast to float32), adds a batch dimension, moves tensors to the policy's device and normalizes
    inputs and actions with ``dataset_stats`` (actions to [-1, 1], the scale of the Gaussian prior).
    Post-processing unnormalizes actions, refuses non-finite ones and moves them to the CPU. Extra keyword
    arguments that LeRobot passes (for example ``dataset_meta``) are not needed. State ranges narrower than
    ``config.min_state_range`` are widened first (``widen_narrow_state_ranges``).
    """
    if dataset_stats is not None:
        dataset_stats = widen_narrow_state_ranges(config, dataset_stats)
    steps = make_default_policy_processor_steps(config, dataset_stats, normalizer_device=config.device)
    check_observations = MsciObservationCheckStep(features=dict(config.input_features))
    return make_policy_processor_pipelines(
        input_steps=[
            steps.rename_observations,
            check_observations,
            steps.add_batch_dim,
            steps.to_device,
            steps.normalize,
        ],
        output_steps=[steps.unnormalize, MsciFiniteActionStep(), steps.to_cpu],
    )


def normalization_mode(config: MsciConfig, feature: PolicyFeature) -> NormalizationMode:
    """How ``config`` normalizes a feature of this type (IDENTITY where the mapping does not name it)."""
    return NormalizationMode(config.normalization_mapping.get(feature.type.value, NormalizationMode.IDENTITY))


def widen_narrow_state_ranges(
    config: MsciConfig, dataset_stats: dict[str, dict[str, Any]]
) -> dict[str, dict[str, Any]]:
    """A copy of ``dataset_stats`` in which the min and max of every MIN_MAX-normalized state input
    (observation.state, observation.environment_state) are moved apart, about their centre, to at least
    ``config.min_state_range``; other features and statistics are the same objects."""
    if config.min_state_range <= 0:
        return dataset_stats
    widened = dict(dataset_stats)
    for key, feature in config.input_features.items():
        stats = dataset_stats.get(key, {})
        if (
            feature.type not in (FeatureType.STATE, FeatureType.ENV)
            or normalization_mode(config, feature) != NormalizationMode.MIN_MAX
            or "min" not in stats
            or "max" not in stats
        ):
            continue
        low, high = (torch.as_tensor(stats[s], dtype=torch.float64) for s in ("min", "max"))
        centre, half = (low + high) / 2, torch.clamp((high - low) / 2, min=config.min_state_range / 2)
        widened[key] = {**stats, "min": (centre - half).float(), "max": (centre + half).float()}
    return widened


def check_stats_are_finite(config: MsciConfig, dataset_stats: dict[str, dict[str, Any]]) -> None:
    """Refuse normalization statistics with NaN or inf (one NaN frame in a dataset makes them so, and every
    normalized batch would then be NaN), naming the feature, the statistic and the dimensions. Called by
    MsciPolicy's constructor, to which make_policy passes the dataset's stats for new and fine-tuned runs alike
    (a fine-tuned run's processors are loaded, not built here)."""
    features = {**config.input_features, **config.output_features}
    for key, feature in features.items():
        for stat in STATS_USED.get(normalization_mode(config, feature), ()):
            value = dataset_stats.get(key, {}).get(stat)
            if value is None:
                continue
            values = np.asarray(
                value.cpu() if isinstance(value, Tensor) else value, dtype=np.float64
            ).reshape(-1)
            bad = np.flatnonzero(~np.isfinite(values))
            if bad.size:
                raise ValueError(
                    f"{key}: the dataset statistic {stat!r} is not finite at dimension(s) {bad[:10].tolist()} "
                    f"(values {values[bad[:3]].tolist()}); the dataset has NaN or inf in this feature. Fix or drop "
                    "those frames and recompute the dataset's stats before training"
                )


@ProcessorStepRegistry.register(name="msci_observation_check")
@dataclass
class MsciObservationCheckStep(ObservationProcessorStep):
    """Check raw observations against the policy's features before they are batched and normalized, so that
    a wrong size, an HWC image or an integer image gets an error that names the feature, instead of a
    broadcasting error (or a silent broadcast) inside the normalizer. Floating dtypes are cast to float32.

    Accepted per feature of shape S: S, (B, *S) and (B, T, *S); for S = (1,) also (B,) and (B, T), which is
    how LeRobot's datasets return size-1 features.
    """

    features: dict[str, PolicyFeature] = field(default_factory=dict)

    def __post_init__(self):
        # Saved pipelines hold the features as JSON dicts.
        self.features = {
            key: ft
            if isinstance(ft, PolicyFeature)
            else PolicyFeature(type=FeatureType(ft["type"]), shape=tuple(ft["shape"]))
            for key, ft in self.features.items()
        }

    def observation(self, observation: dict[str, Any]) -> dict[str, Any]:
        for key, feature in self.features.items():
            if key in observation:
                observation[key] = checked_observation(key, observation[key], feature)
        return observation

    def get_config(self) -> dict[str, Any]:
        return {
            "features": {
                key: {"type": ft.type.value, "shape": list(ft.shape)} for key, ft in self.features.items()
            }
        }

    def transform_features(
        self, features: dict[PipelineFeatureType, dict[str, PolicyFeature]]
    ) -> dict[PipelineFeatureType, dict[str, PolicyFeature]]:
        return features


def checked_observation(key: str, value: Any, feature: PolicyFeature) -> Tensor:
    """``value`` as a float32 tensor, or a ValueError that names ``key``, the expected and the actual value."""
    x = torch.as_tensor(value) if isinstance(value, np.ndarray) else value
    if not isinstance(x, Tensor):
        raise TypeError(f"{key}: expected a tensor, got {type(value).__name__}")
    shape = tuple(feature.shape)
    is_image = feature.type == FeatureType.VISUAL
    if is_image and not x.is_floating_point():
        raise ValueError(
            f"{key}: expected a floating-point image in [0, 1] (channel-first, as LeRobot's "
            f"preprocess_observation gives), got dtype {x.dtype}"
        )
    if x.is_complex():
        raise ValueError(f"{key}: expected a real-valued tensor, got dtype {x.dtype}")
    size_one = shape == (1,) and x.dim() in (1, 2)
    if not size_one and (
        x.dim() < len(shape) or x.dim() > len(shape) + 2 or tuple(x.shape[-len(shape) :]) != shape
    ):
        hint = ""
        if is_image and x.dim() >= 3 and tuple(x.shape[-3:]) == (shape[1], shape[2], shape[0]):
            hint = " (this looks like a channel-last HWC image; LeRobot's policies take CHW)"
        raise ValueError(
            f"{key}: expected shape {shape}, optionally with batch and observation-step dimensions "
            f"before it, got {tuple(x.shape)}{hint}"
        )
    return x.to(torch.float32)


@ProcessorStepRegistry.register(name="msci_finite_action")
@dataclass
class MsciFiniteActionStep(PolicyActionProcessorStep):
    """Refuse a non-finite action before it leaves the policy: on a robot it would be a motor command."""

    def action(self, action: PolicyAction) -> PolicyAction:
        if not torch.isfinite(action).all():
            dims = (
                torch.nonzero(~torch.isfinite(action.reshape(-1, action.shape[-1])).any(0)).flatten().tolist()
            )
            raise ValueError(
                f"action: not finite after unnormalization at dimension(s) {dims}; the policy's "
                "output was finite, so the action statistics saved in policy_postprocessor are not"
            )
        return action

    def transform_features(
        self, features: dict[PipelineFeatureType, dict[str, PolicyFeature]]
    ) -> dict[PipelineFeatureType, dict[str, PolicyFeature]]:
        return features
