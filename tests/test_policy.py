"""MsciPolicy behaviour without the CLI: queues, losses, metrics and input errors."""

import math
from types import SimpleNamespace

import pytest
import torch
from lerobot.optim.factory import make_optimizer_and_scheduler
from msci_bench.tiny_policy import PAPER_TRAINING, msci_policy

from lerobot_policy_msci import MsciConfig

STATE, CAM = "observation.state", "observation.images.cam"
TACTILE_INPUTS = {STATE: (4,), CAM: (3, 32, 32), "observation.images.tactile": (3, 16, 16)}


def _policy(with_image=True, inputs=None, **overrides):
    """A tiny policy trained as in the paper (AGA, L_MC summed over j) with a small codebook and one PCGrad
    step before AGA's closed form, on a (4,) state and, ``with_image``, a 32 x 32 camera (or on ``inputs``),
    acting in 2 dimensions."""
    if inputs is None:
        inputs = {STATE: (4,), **({CAM: (3, 32, 32)} if with_image else {})}
    return msci_policy(inputs, 2, **{**PAPER_TRAINING, "codebook_size": 16, "aga_n_start": 1, **overrides})


def _train_batch(policy, batch_size=8):
    cfg = policy.config
    batch = {
        STATE: torch.randn(batch_size, cfg.n_obs_steps, 4),
        "action": torch.randn(batch_size, cfg.horizon, 2),
        "action_is_pad": torch.zeros(batch_size, cfg.horizon, dtype=torch.bool),
    }
    if CAM in cfg.input_features:
        batch[CAM] = torch.rand(batch_size, cfg.n_obs_steps, 3, 32, 32)
    return batch


def _frame(batch_size=1):
    return {STATE: torch.randn(batch_size, 4), CAM: torch.rand(batch_size, 3, 32, 32)}


def test_select_action_generates_a_chunk_every_n_action_steps():
    policy = _policy(n_action_steps=3).eval()
    calls = []
    original = policy.model.generate
    policy.model.generate = lambda *a, **k: calls.append(1) or original(*a, **k)
    actions = [policy.select_action(_frame(2)) for _ in range(7)]
    assert all(a.shape == (2, 2) for a in actions)
    assert len(calls) == 3  # calls 1, 4 and 7
    policy.reset()
    policy.select_action(_frame(2))
    assert len(calls) == 4


def test_one_step_inference_is_one_network_evaluation():
    policy = _policy().eval()
    evaluations = []
    policy.model.velocity.register_forward_hook(lambda *a: evaluations.append(1))
    policy.predict_action_chunk(_frame())
    assert len(evaluations) == 1
    policy.config.num_inference_steps = 4
    evaluations.clear()
    policy.predict_action_chunk(_frame())
    assert len(evaluations) == 4


def test_predict_action_chunk_accepts_histories_and_frames():
    policy = _policy().eval()
    history = {STATE: torch.randn(3, 2, 4), CAM: torch.rand(3, 2, 3, 32, 32)}
    assert policy.predict_action_chunk(history).shape == (3, policy.config.n_action_steps, 2)
    assert policy.predict_action_chunk(_frame(3)).shape == (3, policy.config.n_action_steps, 2)


def test_same_noise_same_actions_and_codebook_noise_by_default():
    policy = _policy().eval()
    with torch.no_grad():
        for p in policy.parameters():
            p.add_(0.05 * torch.randn_like(p))
    history = {STATE: torch.randn(2, 2, 4), CAM: torch.rand(2, 2, 3, 32, 32)}
    noise = torch.randn(2, 16, 2)
    torch.testing.assert_close(
        policy.predict_action_chunk(history, noise=noise), policy.predict_action_chunk(history, noise=noise)
    )
    torch.manual_seed(5)
    a = policy.predict_action_chunk(history)
    torch.manual_seed(5)
    torch.testing.assert_close(policy.predict_action_chunk(history), a)


def test_missing_feature_is_named():
    policy = _policy().eval()
    with pytest.raises(KeyError, match="observation.images.cam"):
        policy.select_action({STATE: torch.randn(1, 4)})


def test_wrong_image_shape_is_named():
    policy = _policy().eval()
    with pytest.raises(
        ValueError,
        match=r"observation.images.cam: expected one frame per batch item, shape \(B, 3, 32, 32\), got \(1, 3, 16, 16\)",
    ):
        policy.select_action({STATE: torch.randn(1, 4), CAM: torch.rand(1, 3, 16, 16)})


def test_nan_observation_is_rejected():
    policy = _policy().eval()
    frame = _frame()
    frame[STATE][0, 1] = float("nan")
    with pytest.raises(ValueError, match="observation.state: observation contains NaN or inf"):
        policy.select_action(frame)


def test_forward_returns_both_losses_and_aga_metrics_as_floats():
    policy = _policy().train()
    batch = _train_batch(policy)
    for _ in range(3):
        loss, info = policy(batch)
        loss.backward()
        assert all(isinstance(v, float) and math.isfinite(v) for v in info.values()), info
        assert {
            "loss_fm",
            "loss_mc",
            "alpha1",
            "alpha2",
            "aga_c",
            "grad_cos",
            "grad_norm_fm",
            "grad_norm_mc",
        } <= set(info)
        assert loss.item() == pytest.approx(info["loss_fm"] + info["loss_mc"], rel=1e-5)
    assert int(policy.training_step) == 3 and int(policy.aga.step) == 3


def test_forward_under_no_grad_does_not_touch_training_state():
    policy = _policy().train()
    with torch.no_grad():
        loss, info = policy(_train_batch(policy))
    assert "alpha1" not in info and math.isfinite(loss.item())
    assert int(policy.training_step) == 0 and int(policy.aga.step) == 0


def test_without_aga_the_losses_are_summed():
    policy = _policy(use_aga=False, consistency_schedule="2").train()
    assert policy.aga is None
    loss, info = policy(_train_batch(policy))
    assert "alpha1" not in info and info["consistency_steps"] == 2.0
    assert loss.item() == pytest.approx(info["loss_fm"] + info["loss_mc"], rel=1e-6)


def test_consistency_schedule_follows_the_training_step():
    policy = _policy(consistency_schedule="4-8-2", consistency_schedule_steps=3, use_aga=False).train()
    batch = _train_batch(policy)
    seen = [policy(batch)[1]["consistency_steps"] for _ in range(4)]
    assert seen == [4.0, 8.0, 2.0, 2.0]


def test_state_only_policy_and_padding_mask():
    policy = _policy(with_image=False, do_mask_loss_for_padding=True).train()
    batch = _train_batch(policy)
    batch["action_is_pad"][:, -4:] = True
    loss, _ = policy(batch)
    loss.backward()
    del batch["action_is_pad"]
    with pytest.raises(KeyError, match="action_is_pad"):
        policy(batch)


def test_training_batch_of_one_serves_both_losses():
    # LeRobot keeps an epoch's short last batch: one sample must train, not end the run.
    policy = _policy().train()
    loss, info = policy(_train_batch(policy, batch_size=1))
    loss.backward()
    assert torch.isfinite(loss) and info["loss_fm"] > 0 and "loss_mc" in info
    assert int(policy.training_step) == 1
    assert all(
        p.grad is not None and torch.isfinite(p.grad).all() for p in policy.model.velocity.parameters()
    )


def test_ema_targets_follow_the_online_network():
    policy = _policy(use_ema_targets=True, ema_decay=0.5)
    ema, online = policy.model.ema_velocity, policy.model.velocity
    assert all(not p.requires_grad for p in ema.parameters())
    assert not any(p is q for p in policy.get_optim_params() for q in ema.parameters())
    with torch.no_grad():
        online.output_proj.weight.fill_(1.0)
    policy.update()
    torch.testing.assert_close(ema.output_proj.weight, torch.full_like(ema.output_proj.weight, 0.5))
    assert "model.ema_velocity.output_proj.weight" in policy.state_dict()


def test_tactile_images_get_their_own_resnet():
    policy = msci_policy(TACTILE_INPUTS, 2).eval()
    encoder = policy.model.obs_encoder
    assert sorted(encoder.image_encoders) == ["tactile", "vision"]
    assert encoder.image_modalities == {CAM: "vision", "observation.images.tactile": "tactile"}
    frame = {**_frame(), "observation.images.tactile": torch.rand(1, 3, 16, 16)}
    assert policy.select_action(frame).shape == (1, 2)
    # An explicit list overrides the name rule.
    explicit = msci_policy(TACTILE_INPUTS, 2, tactile_feature_keys=[CAM])
    assert explicit.model.obs_encoder.image_modalities[CAM] == "tactile"
    with pytest.raises(
        ValueError, match=r"tactile_feature_keys \['observation.images.gelsight'\] are not image"
    ):
        msci_policy(TACTILE_INPUTS, 2, tactile_feature_keys=["observation.images.gelsight"])


@pytest.mark.parametrize("lr_backbone", [None, 2e-5])
def test_resnet_trunks_get_the_backbone_learning_rate_in_lerobots_optimizer(lr_backbone):
    policy = _policy(inputs=TACTILE_INPUTS, optimizer_lr=3e-4, optimizer_lr_backbone=lr_backbone)
    cfg = policy.config
    train_cfg = SimpleNamespace(
        use_policy_training_preset=True,
        optimizer=cfg.get_optimizer_preset(),
        scheduler=cfg.get_scheduler_preset(),
        steps=100,
    )
    optimizer, _ = make_optimizer_and_scheduler(train_cfg, policy)
    rest, trunks = optimizer.param_groups
    encoders = policy.model.obs_encoder.image_encoders
    trunk_ids = {id(p) for modality in ("vision", "tactile") for p in encoders[modality].trunk.parameters()}
    assert {id(p) for p in trunks["params"]} == trunk_ids
    assert not trunk_ids & {id(p) for p in rest["params"]}
    assert len(rest["params"]) + len(trunks["params"]) == len(list(policy.parameters()))
    assert rest["initial_lr"] == 3e-4
    assert trunks["initial_lr"] == (3e-4 if lr_backbone is None else lr_backbone)


def test_state_only_policy_has_one_parameter_group():
    groups = _policy(with_image=False, optimizer_lr_backbone=1e-5).get_optim_params()
    assert len(groups) == 1 and "lr" not in groups[0]


def test_flow_matching_objective_has_one_loss_and_samples_at_step_size_zero():
    policy = _policy(training_objective="flow_matching", use_aga=False)
    loss, info = policy.forward(_train_batch(policy))
    assert set(info) == {"loss_fm"} and loss.item() == pytest.approx(info["loss_fm"])
    loss.backward()
    assert policy.model.velocity.input_proj.weight.grad is not None
    step_sizes = []
    policy.model.velocity.register_forward_pre_hook(lambda module, args: step_sizes.append(args[2].clone()))
    policy.eval().config.num_inference_steps = 3
    policy.predict_action_chunk(_frame())
    assert len(step_sizes) == 3 and all(torch.all(d == 0) for d in step_sizes)


def test_msci_objective_conditions_each_euler_step_on_its_size():
    policy = _policy().eval()
    step_sizes = []
    policy.model.velocity.register_forward_pre_hook(lambda module, args: step_sizes.append(args[2].clone()))
    policy.config.num_inference_steps = 4
    policy.predict_action_chunk(_frame())
    assert [float(d[0]) for d in step_sizes] == [0.25] * 4


def test_consistency_loss_mean_is_the_sum_over_step_multiples_divided_by_their_count():
    losses = {}
    for reduction in ("sum", "mean"):
        torch.manual_seed(0)
        policy = _policy(
            with_image=False, consistency_schedule="4", use_aga=False, consistency_loss_reduction=reduction
        )
        # The zero-initialised output makes every velocity 0, and L_MC with it.
        for parameter in policy.model.velocity.parameters():
            torch.nn.init.normal_(parameter, std=0.2)
        _, info = policy.forward(_train_batch(policy))
        losses[reduction] = info["loss_mc"]
    assert losses["sum"] > 0
    assert losses["mean"] == pytest.approx(losses["sum"] / 3, rel=1e-5)


def test_weight_losses_by_batch_share_weighs_each_loss_by_its_samples():
    # Batch 8 at fraction 1/4: 2 consistency samples and 6 flow samples.
    torch.manual_seed(0)
    policy = _policy(
        with_image=False,
        consistency_schedule="4",
        use_aga=False,
        consistency_fraction=0.25,
        weight_losses_by_batch_share=True,
    )
    for parameter in policy.model.velocity.parameters():
        torch.nn.init.normal_(parameter, std=0.2)
    loss, info = policy.forward(_train_batch(policy, batch_size=8))
    assert info["loss_mc"] > 0
    assert loss.item() == pytest.approx(0.75 * info["loss_fm"] + 0.25 * info["loss_mc"], rel=1e-5)


@pytest.mark.parametrize("ground", [True, False])
def test_consistency_teacher_is_grounded_at_the_finest_step_size(ground):
    # num_step_levels 3 with k = 8: every consistency sample has d = 1/8, the finest level.
    policy = _policy(
        with_image=False, num_step_levels=3, consistency_schedule="8", ground_finest_teacher_step=ground
    )
    teacher_step_sizes = []
    policy.model.velocity.register_forward_pre_hook(
        lambda module, args: None if torch.is_grad_enabled() else teacher_step_sizes.append(args[2].clone())
    )
    policy.forward(_train_batch(policy))
    assert len(teacher_step_sizes) == 8
    expected = 0.0 if ground else 1 / 8
    assert all(torch.all(d == expected) for d in teacher_step_sizes)


def test_meanflow_objective_trains_the_average_velocity_and_samples_in_one_step():
    policy = _policy(training_objective="meanflow", use_aga=False)
    loss, info = policy.forward(_train_batch(policy))
    assert set(info) == {"loss_meanflow"} and math.isfinite(info["loss_meanflow"])
    loss.backward()
    assert policy.model.velocity.input_proj.weight.grad is not None
    assert policy.model.obs_encoder.parameters().__next__().grad is not None
    policy.eval()
    assert policy.predict_action_chunk(_frame()).shape == (1, policy.config.n_action_steps, 2)


def test_excluded_observation_features_are_not_inputs_and_are_ignored_at_inference():
    tactile = "observation.images.tactile_left"
    policy = _policy(
        inputs={STATE: (4,), CAM: (3, 32, 32), tactile: (3, 16, 16)}, excluded_observation_features=[tactile]
    ).eval()
    assert tactile not in policy.config.input_features and list(policy.model.obs_encoder.image_encoders) == [
        "vision"
    ]
    frame = {**_frame(), tactile: torch.rand(1, 3, 16, 16)}
    assert policy.select_action(frame).shape == (1, 2)
    # Only the excluded feature is ignored: another extra one is still refused.
    policy.reset()
    with pytest.raises(KeyError, match=r"extra \['observation.images.wrist'\]"):
        policy.select_action({**frame, "observation.images.wrist": torch.rand(1, 3, 32, 32)})
    with pytest.raises(ValueError, match="'action' is not an observation feature key"):
        _policy(excluded_observation_features=["action"])


def test_temporal_ensembling_averages_every_chunks_prediction_for_a_step():
    policy = _policy(n_action_steps=1, temporal_ensemble_coeff=0.0).eval()
    horizon, calls = policy.config.horizon, []

    def generate(
        observations, num_steps, noise=None, guidance=None
    ):  # chunk k predicts the constant k for every step
        calls.append(1)
        return torch.full((1, horizon, 2), float(len(calls)))

    policy.model.generate = generate
    executed = [float(policy.select_action(_frame())[0, 0]) for _ in range(3)]
    assert len(calls) == 3  # a new chunk at every step
    # Step i is predicted by chunks 1..i; with coeff 0 they weigh equally.
    assert executed == pytest.approx([1.0, 1.5, 2.0])
    policy.reset()
    assert float(policy.select_action(_frame())[0, 0]) == 4.0  # the ensemble restarts with the episode


def test_temporal_ensembling_needs_one_action_step():
    with pytest.raises(
        ValueError, match=r"MsciConfig.n_action_steps must be 1 with temporal_ensemble_coeff=0.01"
    ):
        MsciConfig(temporal_ensemble_coeff=0.01, n_action_steps=8)
