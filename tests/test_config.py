"""MsciConfig validation: every bad value names the field and the allowed range."""

import pytest
from lerobot.configs import FeatureType, PolicyFeature

from lerobot_policy_msci import MsciConfig
from lerobot_policy_msci.shortcut import CONSISTENCY_SCHEDULES


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        (
            "n_action_steps",
            16,
            "n_action_steps must be in \\[1, horizon - n_obs_steps \\+ 1\\] = \\[1, 15\\]; got 16",
        ),
        ("n_obs_steps", 0, "n_obs_steps must be >= 1"),
        ("min_state_range", -0.1, "min_state_range must be >= 0; got -0.1"),
        ("consistency_fraction", 0.0, "consistency_fraction must be in \\(0, 1\\)"),
        ("consistency_fraction", 1.0, "consistency_fraction"),
        ("aga_c_init", 0.0, "aga_c_init must be in \\(0, 1\\]; got 0.0"),
        ("aga_c_init", 1.5, "aga_c_init must be in \\(0, 1\\]"),
        ("aga_beta", 1.0, "aga_beta must be in \\[0, 1\\)"),
        ("aga_gradient_mode", "magic", "aga_gradient_mode must be one of"),
        ("consistency_schedule", "16-2", "consistency_schedule must be one of"),
        (
            "consistency_loss_reduction",
            "max",
            "consistency_loss_reduction must be one of \\['sum', 'mean'\\]; got 'max'",
        ),
        ("num_step_levels", 2, "num_step_levels must be >= 3"),
        ("codebook_size", -1, "codebook_size must be >= 0"),
        ("num_inference_steps", 0, "num_inference_steps must be >= 1"),
        ("vision_backbone", "resnet50", "vision_backbone must be"),
        ("hidden_dim", 100, "hidden_dim=100 must split over num_heads=8 into heads of an even size"),
        ("crop_shape", (0, 10), "crop_shape must be a pair of positive integers"),
        ("ema_decay", 1.0, "ema_decay must be in \\(0, 1\\)"),
        ("ema_weights_power", 0.0, "ema_weights_power must be > 0; got 0.0"),
        ("ema_weights_max_decay", 1.0, "ema_weights_max_decay must be in \\[0, 1\\); got 1.0"),
        ("actions_per_token", 3, "actions_per_token must be a divisor of horizon=16; got 3"),
        ("actions_per_token", 0, "actions_per_token must be >= 1, got 0"),
        ("training_objective", "ddpm", "training_objective must be one of"),
        ("meanflow_adaptive_weight_power", -1.0, "meanflow_adaptive_weight_power must be >= 0"),
        ("meanflow_time_distribution", "beta", "meanflow_time_distribution must be one of"),
        ("optimizer_lr", 0.0, "optimizer_lr must be > 0; got 0.0"),
        (
            "optimizer_lr_backbone",
            -1e-5,
            "optimizer_lr_backbone must be > 0, or None for optimizer_lr; got -1e-05",
        ),
        ("optimizer_grad_clip_norm", 0.0, "optimizer_grad_clip_norm must be > 0"),
        ("scheduler_warmup_steps", -1, "scheduler_warmup_steps must be >= 0"),
    ],
)
def test_invalid_values_are_rejected_with_the_field_name(field, value, message):
    with pytest.raises(ValueError, match=f"MsciConfig.{message}"):
        MsciConfig(device="cpu", **{field: value})


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (
            {"use_aga": True, "training_objective": "flow_matching"},
            "use_aga must be False with training_objective='flow_matching'",
        ),
        (
            {"use_aga": True, "training_objective": "meanflow"},
            "use_aga must be False with training_objective='meanflow'",
        ),
        (
            {"use_aga": True, "weight_losses_by_batch_share": True},
            "weight_losses_by_batch_share must be False with use_aga=True or a one-loss training_objective",
        ),
        (
            {"training_objective": "meanflow", "weight_losses_by_batch_share": True},
            "weight_losses_by_batch_share must be False with use_aga=True or a one-loss training_objective",
        ),
    ],
)
def test_settings_that_do_not_combine_are_rejected_with_the_field_name(overrides, message):
    with pytest.raises(ValueError, match=f"MsciConfig.{message}"):
        MsciConfig(device="cpu", **overrides)


def test_pretrained_weights_need_batchnorm():
    with pytest.raises(ValueError, match="use_group_norm"):
        MsciConfig(device="cpu", pretrained_backbone_weights_path="/tmp/w.pth", use_group_norm=True)


def test_defaults_follow_the_paper_but_aga_and_the_reduction_over_j():
    cfg = MsciConfig(device="cpu")
    assert cfg.num_inference_steps == 1
    # The two measured departures (docs/findings.md); AGA's own settings stay the paper's.
    assert not cfg.use_aga and cfg.consistency_loss_reduction == "mean"
    assert cfg.aga_c_init == 1.0
    assert cfg.consistency_schedule == "4-8-2"
    assert 1 / 8 <= cfg.consistency_fraction <= 1 / 4
    assert cfg.optimizer_lr == 1e-4
    assert cfg.get_optimizer_preset().type == "adamw"
    assert cfg.get_scheduler_preset().type == "cosine_annealing_with_warmup"
    assert set(CONSISTENCY_SCHEDULES) >= {"8", "4", "8-2", "4-2", "random", "4-8-2"}


def test_features_are_validated():
    cfg = MsciConfig(
        device="cpu", input_features={}, output_features={"action": PolicyFeature(FeatureType.ACTION, (2,))}
    )
    with pytest.raises(ValueError, match="at least one state"):
        cfg.validate_features()
    cfg = MsciConfig(
        device="cpu", input_features={"observation.state": PolicyFeature(FeatureType.STATE, (3,))}
    )
    with pytest.raises(ValueError, match="'action' output feature"):
        cfg.validate_features()
    cfg = MsciConfig(
        device="cpu",
        crop_shape=(64, 64),
        input_features={"observation.images.top": PolicyFeature(FeatureType.VISUAL, (3, 32, 32))},
        output_features={"action": PolicyFeature(FeatureType.ACTION, (2,))},
    )
    with pytest.raises(ValueError, match="crop_shape \\(64, 64\\) must fit in observation.images.top"):
        cfg.validate_features()


def test_delta_indices_match_the_chunk():
    cfg = MsciConfig(device="cpu", n_obs_steps=2, horizon=16)
    assert cfg.observation_delta_indices == [-1, 0]
    assert cfg.action_delta_indices == list(range(-1, 15))
    assert cfg.reward_delta_indices is None
    # One observation step: no window to query, LeRobot gives each sample its own frame.
    one = MsciConfig(device="cpu", n_obs_steps=1, horizon=16)
    assert one.observation_delta_indices is None
    assert one.action_delta_indices == list(range(0, 16))
