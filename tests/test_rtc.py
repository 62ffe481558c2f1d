"""Real-Time Chunking: msci opts in as LeRobot's RTC engine checks, and its guidance pulls a chunk's first
actions toward the previous chunk's left-over ones."""

import pytest
import torch
from lerobot.configs import RTCAttentionSchedule
from lerobot.policies.rtc.configuration_rtc import RTCConfig
from lerobot.rollout.inference.rtc import supports_rtc_inference
from msci_bench.tiny_policy import msci_policy

STATE = "observation.state"


def _policy(**overrides):
    return msci_policy({STATE: (4,)}, 2, **{"n_obs_steps": 1, "codebook_size": 16, **overrides}).eval()


def _enable_rtc(policy, **rtc):
    # What lerobot-rollout --inference.type=rtc does to a loaded policy.
    policy.config.rtc_config = RTCConfig(**rtc)
    policy.init_rtc_processor()
    return policy


def _chunk(policy, noise, **rtc_args):
    policy.reset()
    return policy.predict_action_chunk({STATE: torch.zeros(1, 4)}, noise=noise, **rtc_args)


def test_policy_passes_lerobots_rtc_check():
    policy = _policy()
    assert policy.supports_rtc()
    assert supports_rtc_inference(policy)


def test_without_rtc_the_chunk_is_unchanged():
    torch.manual_seed(0)
    noise = torch.randn(1, 16, 2)
    policy = _policy()
    plain = _chunk(policy, noise)
    assert plain.shape == (1, policy.config.n_action_steps, 2)
    disabled = _enable_rtc(_policy(), enabled=False)
    disabled.load_state_dict(policy.state_dict())
    torch.testing.assert_close(_chunk(disabled, noise), plain, rtol=0, atol=0)
    # Enabled but with nothing left over: no guidance, the whole rest of the chunk.
    enabled = _enable_rtc(_policy())
    enabled.load_state_dict(policy.state_dict())
    whole = _chunk(enabled, noise, inference_delay=0, prev_chunk_left_over=None)
    assert whole.shape == (1, 16, 2)
    torch.testing.assert_close(whole[:, : plain.shape[1]], plain, rtol=0, atol=0)


@pytest.mark.parametrize("num_inference_steps", [1, 4])
def test_guidance_moves_the_prefix_to_the_left_over_actions(num_inference_steps):
    torch.manual_seed(1)
    noise = torch.randn(1, 16, 2)
    left_over = torch.full((10, 2), 0.5)
    policy = _policy(num_inference_steps=num_inference_steps)
    free = _chunk(policy, noise)
    guided_policy = _enable_rtc(
        _policy(num_inference_steps=num_inference_steps),
        prefix_attention_schedule=RTCAttentionSchedule.ONES,
        execution_horizon=10,
    )
    guided_policy.load_state_dict(policy.state_dict())
    guided = _chunk(guided_policy, noise, inference_delay=3, prev_chunk_left_over=left_over)
    free_whole = _chunk(_enable_rtc(policy), noise, inference_delay=0, prev_chunk_left_over=None)
    before = (free_whole[0, :10] - left_over).abs().mean()
    after = (guided[0, :10] - left_over).abs().mean()
    assert after < 0.5 * before
    if num_inference_steps == 1:
        # One Euler step with full weights and the guidance weight capped at 1 lands on the left-over actions.
        torch.testing.assert_close(guided[0, :10], left_over, rtol=0, atol=1e-5)
    # Past the execution horizon the weights are 0, but at more than one step the guided prefix changes what
    # the network sees, so only one step leaves the tail exactly as it was.
    if num_inference_steps == 1:
        torch.testing.assert_close(guided[0, 10:], free_whole[0, 10:], rtol=0, atol=1e-6)
    assert free.shape[1] == policy.config.n_action_steps


def test_rtc_refuses_an_observation_history():
    policy = msci_policy({STATE: (4,)}, 2, n_obs_steps=2)
    policy.config.rtc_config = RTCConfig()
    with pytest.raises(ValueError, match="n_obs_steps must be 1 for Real-Time Chunking.*got 2"):
        policy.init_rtc_processor()


def test_rtc_refuses_an_execution_horizon_longer_than_the_chunk():
    policy = _policy(horizon=8, n_action_steps=4)
    policy.config.rtc_config = RTCConfig(execution_horizon=10)
    with pytest.raises(ValueError, match=r"rtc_config.execution_horizon must be at most horizon=8.*got 10"):
        policy.init_rtc_processor()
