"""The moving average of the weights: its decay schedule, its update, and that inference and checkpoints use it."""

import pytest
import torch
from test_policy import _frame, _policy, _train_batch
from torch import nn

from lerobot_policy_msci.ema import WeightAverage, ema_decay


def test_decay_follows_diffusion_policys_warm_up_and_cap():
    # The first two updates copy; then 1 - n^-power after n updates.
    assert ema_decay(0, 0.75, 0.9999) == 0.0
    assert ema_decay(1, 0.75, 0.9999) == 0.0
    assert ema_decay(2, 0.75, 0.9999) == pytest.approx(1 - 2**-0.75)
    assert ema_decay(1001, 0.75, 0.9999) == pytest.approx(1 - 1001**-0.75)
    assert ema_decay(10**9, 0.75, 0.9999) == 0.9999
    decays = [ema_decay(n, 0.75, 0.9999) for n in range(2, 5000)]
    assert all(a < b for a, b in zip(decays, decays[1:], strict=False))


def test_average_moves_toward_the_online_weights_by_one_minus_decay():
    online = nn.Sequential(nn.Linear(3, 2), nn.BatchNorm1d(2))
    average = WeightAverage(online, power=0.75, max_decay=0.9999)
    assert all(not p.requires_grad for p in average.average.parameters())
    for _ in range(3):  # past the two copying updates
        with torch.no_grad():
            online[0].weight.add_(1.0)
        before = average.average[0].weight.clone()
        decay = ema_decay(int(average.updates_done), 0.75, 0.9999)
        assert average.update(online) == decay
        torch.testing.assert_close(average.average[0].weight, decay * before + (1 - decay) * online[0].weight)
    # Buffers (BatchNorm statistics here, the codebook in msci) are copied, not averaged.
    online[1].running_mean.fill_(7.0)
    average.update(online)
    torch.testing.assert_close(average.average[1].running_mean, online[1].running_mean)
    assert int(average.updates_done) == 4


def test_policy_updates_the_average_after_each_step_and_acts_with_it():
    policy = _policy(use_ema_weights=True)
    assert policy.inference_model is policy.ema.average
    assert not any(
        p is q
        for group in policy.get_optim_params()
        for p in group["params"]
        for q in policy.ema.parameters()
    )
    optimizer = torch.optim.AdamW(policy.get_optim_params(), lr=1e-2)
    for _ in range(4):
        loss, _ = policy(_train_batch(policy))
        loss.backward()
        optimizer.step()
        optimizer.zero_grad()
        policy.update()
    assert int(policy.ema.updates_done) == 4
    online, average = policy.model.velocity.output_proj.weight, policy.ema.average.velocity.output_proj.weight
    assert not torch.allclose(online, average)

    policy.eval()
    frame = _frame()
    noise = torch.randn(1, policy.config.horizon, 2)
    chunk = policy.predict_action_chunk(frame, noise=noise)
    policy.reset()
    history = {
        key: value[:, None].expand(-1, policy.config.n_obs_steps, *value.shape[1:])
        for key, value in frame.items()
    }
    expected = policy.ema.average.generate(history, 1, noise)[:, policy.config.n_obs_steps - 1 :][
        :, : chunk.shape[1]
    ]
    online_chunk = policy.model.generate(history, 1, noise)[:, policy.config.n_obs_steps - 1 :][
        :, : chunk.shape[1]
    ]
    torch.testing.assert_close(chunk, expected)
    assert not torch.allclose(chunk, online_chunk)


def test_average_is_saved_and_loaded_with_the_weights(tmp_path):
    policy = _policy(use_ema_weights=True)
    with torch.no_grad():
        for p in policy.ema.average.parameters():
            p.add_(torch.randn_like(p))
    policy.ema.updates_done.fill_(123)
    policy.save_pretrained(tmp_path)
    loaded = type(policy).from_pretrained(tmp_path)
    assert loaded.config.use_ema_weights
    assert int(loaded.ema.updates_done) == 123
    for (name, a), b in zip(policy.ema.state_dict().items(), loaded.ema.state_dict().values(), strict=True):
        assert torch.equal(a, b), name


def test_checkpoint_without_an_average_gets_a_clear_error(tmp_path):
    _policy().save_pretrained(tmp_path)
    with pytest.raises(ValueError, match="has no moving-average weights.*--policy.use_ema_weights=false"):
        type(_policy()).from_pretrained(tmp_path, config=_policy(use_ema_weights=True).config)


def test_average_checkpoint_loads_its_online_weights_when_the_average_is_off(tmp_path):
    policy = _policy(use_ema_weights=True)
    with torch.no_grad():
        for p in policy.ema.average.parameters():
            p.add_(torch.randn_like(p))
    policy.save_pretrained(tmp_path)
    config = type(policy.config).from_pretrained(tmp_path)
    config.use_ema_weights = False
    loaded = type(policy).from_pretrained(tmp_path, config=config)
    assert loaded.ema is None and loaded.inference_model is loaded.model
    for (name, a), b in zip(
        policy.model.state_dict().items(), loaded.model.state_dict().values(), strict=True
    ):
        assert torch.equal(a, b), name
