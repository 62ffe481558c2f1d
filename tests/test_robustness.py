"""Bad input fails loudly and early, with the feature, the expected and the actual value named."""

import json

import pytest
import torch
from lerobot.configs import FeatureType, PolicyFeature, PreTrainedConfig
from lerobot.policies.diffusion.configuration_diffusion import DiffusionConfig
from test_policy import CAM, STATE, _frame, _policy, _train_batch

from lerobot_policy_msci import MsciConfig, MsciPolicy


def test_extra_observation_key_at_inference_is_named():
    policy = _policy().eval()
    frame = _frame()
    frame["observation.images.wrist"] = torch.rand(1, 3, 32, 32)
    with pytest.raises(KeyError, match=r"extra \['observation.images.wrist'\]"):
        policy.select_action(frame)
    with pytest.raises(KeyError, match=r"extra \['observation.images.wrist'\]"):
        policy.predict_action_chunk(frame)


def test_extra_keys_in_a_training_batch_are_allowed():
    # A dataset carries every feature; input_features may be a deliberate subset of them.
    policy = _policy(with_image=False).train()
    batch = _train_batch(policy)
    batch[CAM] = torch.rand(8, 2, 3, 32, 32)
    batch["index"] = torch.arange(8)
    loss, _ = policy(batch)
    assert torch.isfinite(loss)


def test_state_dimension_that_does_not_match_the_checkpoint():
    policy = _policy().eval()
    with pytest.raises(
        ValueError,
        match=r"observation.state: expected one frame per batch item, shape \(B, 4\), got \(1, 6\)",
    ):
        policy.select_action({STATE: torch.randn(1, 6), CAM: torch.rand(1, 3, 32, 32)})


def test_wrong_channel_count_is_named():
    policy = _policy().eval()
    with pytest.raises(
        ValueError, match=r"observation.images.cam: expected .*\(B, 3, 32, 32\), got \(1, 1, 32, 32\)"
    ):
        policy.select_action({STATE: torch.randn(1, 4), CAM: torch.rand(1, 1, 32, 32)})


@pytest.mark.parametrize("value", [float("nan"), float("inf")])
def test_nonfinite_training_batch_raises_by_default(value):
    policy = _policy().train()
    batch = _train_batch(policy)
    batch["action"][0, 0, 0] = value
    with pytest.raises(ValueError, match=r"features \['action'\] of the training batch contain NaN or inf"):
        policy(batch)


def test_nonfinite_training_batch_can_be_skipped_without_touching_aga():
    policy = _policy(on_nonfinite_batch="skip").train()
    good = _train_batch(policy)
    loss, _ = policy(good)
    loss.backward()
    before = {k: v.clone() for k, v in policy.aga.state_dict().items()}
    bad = _train_batch(policy)
    bad[STATE][1, 0, 2] = float("nan")
    policy.zero_grad()
    loss, info = policy(bad)
    assert info == {"skipped_nonfinite_batch": 1.0} and loss.item() == 0.0
    loss.backward()
    assert all(p.grad is None or torch.equal(p.grad, torch.zeros_like(p)) for p in policy.parameters())
    for k, v in policy.aga.state_dict().items():
        assert torch.equal(v, before[k]), k
    assert int(policy.training_step) == 1
    # Training goes on normally after the skipped batch.
    loss, info = policy(good)
    assert "alpha1" in info and int(policy.aga.step) == 2


def test_checkpoint_of_another_policy_type_is_refused(tmp_path):
    cfg = DiffusionConfig(
        device="cpu",
        input_features={STATE: PolicyFeature(FeatureType.STATE, (4,))},
        output_features={"action": PolicyFeature(FeatureType.ACTION, (2,))},
    )
    cfg.save_pretrained(tmp_path)
    loaded = PreTrainedConfig.from_pretrained(tmp_path)
    with pytest.raises(TypeError, match="needs an MsciConfig .* got DiffusionConfig .*'diffusion'"):
        MsciPolicy(loaded)
    with pytest.raises(TypeError, match="another policy type"):
        MsciPolicy.from_pretrained(tmp_path)


@pytest.fixture
def saved_policy(tmp_path):
    policy = _policy()
    policy.save_pretrained(tmp_path)
    return tmp_path


def test_truncated_weights_are_refused(saved_policy):
    weights = saved_policy / "model.safetensors"
    weights.write_bytes(weights.read_bytes()[: weights.stat().st_size // 2])
    with pytest.raises(ValueError, match="model.safetensors is not a readable safetensors file"):
        MsciPolicy.from_pretrained(saved_policy)


def test_garbage_weights_are_refused(saved_policy):
    (saved_policy / "model.safetensors").write_bytes(b"\x00" * 64)
    with pytest.raises(ValueError, match="not a readable safetensors file"):
        MsciPolicy.from_pretrained(saved_policy)


def test_weights_of_another_configuration_are_refused(saved_policy):
    config = json.loads((saved_policy / "config.json").read_text())
    config["hidden_dim"] = 64
    (saved_policy / "config.json").write_text(json.dumps(config))
    with pytest.raises(ValueError, match="tensor .* has shape .* the configuration expects"):
        MsciPolicy.from_pretrained(saved_policy)


def test_missing_tensors_are_refused(saved_policy):
    config = json.loads((saved_policy / "config.json").read_text())
    config["use_ema_targets"] = True
    (saved_policy / "config.json").write_text(json.dumps(config))
    with pytest.raises(ValueError, match="missing tensors \\['model.ema_velocity"):
        MsciPolicy.from_pretrained(saved_policy)


def test_invalid_nonfinite_policy_value():
    with pytest.raises(ValueError, match="MsciConfig.on_nonfinite_batch must be one of"):
        MsciConfig(device="cpu", on_nonfinite_batch="ignore")


def test_same_seed_same_actions_across_fresh_policies():
    def actions():
        torch.manual_seed(123)
        policy = _policy().eval()
        with torch.no_grad():
            for p in policy.parameters():
                p.add_(0.05 * torch.randn_like(p))
        torch.manual_seed(7)
        return torch.stack([policy.select_action(_frame_seeded(i)) for i in range(10)])

    torch.testing.assert_close(actions(), actions(), rtol=0, atol=0)


def _frame_seeded(i):
    g = torch.Generator().manual_seed(i)
    return {STATE: torch.randn(1, 4, generator=g), CAM: torch.rand(1, 3, 32, 32, generator=g)}
