"""UDiT1d and the observation encoders, without LeRobot."""

import pytest
import torch

from lerobot_policy_msci.encoders import ImageEncoder, ObservationEncoder, center_batch_gradient
from lerobot_policy_msci.udit1d import UDiT1d, apply_rotary, rotary_tables


def _udit(**kw):
    args = {"action_dim": 3, "cond_dim": 8, "hidden_dim": 32, "num_heads": 4, "num_encoder_layers": 2}
    args.update(kw)
    return UDiT1d(**args)


def test_udit_output_shape_and_zero_init():
    net = _udit()
    x, t, d, c = torch.randn(5, 16, 3), torch.rand(5), torch.rand(5), torch.randn(5, 8)
    out = net(x, t, d, c)
    assert out.shape == (5, 16, 3)
    # Zero-initialised output projection: training starts at v = 0.
    assert torch.equal(out, torch.zeros_like(out))


def test_udit_depends_on_t_d_obs_and_position():
    torch.manual_seed(0)
    net = _udit()
    with torch.no_grad():
        for p in net.parameters():
            p.add_(0.1 * torch.randn_like(p))
    x, t, d, c = torch.randn(2, 8, 3), torch.rand(2), torch.rand(2), torch.randn(2, 8)
    base = net(x, t, d, c)
    assert not torch.allclose(base, net(x, t + 0.1, d, c))
    assert not torch.allclose(base, net(x, t, d * 0.5, c))
    assert not torch.allclose(base, net(x, t, d, c + 1))
    # Without a position encoding self-attention is permutation-equivariant; RoPE breaks that.
    assert not torch.allclose(net(x.flip(1), t, d, c), base.flip(1), atol=1e-5)


def test_udit_has_long_skips_between_halves():
    net = _udit(num_encoder_layers=3)
    assert len(net.encoder) == len(net.decoder) == len(net.skip_fuse) == 3
    assert net.skip_fuse[0].in_features == 2 * 32


def test_rotary_preserves_norm_and_encodes_relative_position():
    cos, sin = rotary_tables(10, 8, torch.device("cpu"))
    q = torch.randn(1, 1, 1, 8).expand(1, 1, 10, 8)
    k = torch.randn(1, 1, 1, 8).expand(1, 1, 10, 8)
    rq, rk = apply_rotary(q, cos, sin), apply_rotary(k, cos, sin)
    torch.testing.assert_close(rq.norm(dim=-1), q.norm(dim=-1))
    scores = rq[0, 0] @ rk[0, 0].T
    # Same offset, same score.
    torch.testing.assert_close(scores[2, 5], scores[4, 7])


def test_udit_rejects_bad_shapes():
    with pytest.raises(ValueError, match="must split over num_heads=.* into heads of an even size"):
        _udit(hidden_dim=30)
    with pytest.raises(ValueError, match="expects x of shape"):
        _udit()(torch.randn(2, 8, 4), torch.rand(2), torch.rand(2), torch.randn(2, 8))


def _encoder(n_obs_steps=2, cameras=("observation.images.a",), channels=3, size=32):
    return ObservationEncoder(
        state_dims={"observation.state": 4},
        image_shapes=dict.fromkeys(cameras, (channels, size, size)),
        image_modalities=dict.fromkeys(cameras, "vision"),
        n_obs_steps=n_obs_steps,
        token_dim=32,
        num_layers=1,
        num_heads=4,
        num_keypoints=8,
    )


@pytest.mark.parametrize("n_obs_steps", [1, 2])
@pytest.mark.parametrize(
    "cameras", [("observation.images.a",), ("observation.images.a", "observation.images.b")]
)
def test_encoder_shapes(n_obs_steps, cameras):
    enc = _encoder(n_obs_steps, cameras)
    obs = {"observation.state": torch.randn(3, n_obs_steps, 4)}
    obs.update({k: torch.rand(3, n_obs_steps, 3, 32, 32) for k in cameras})
    assert enc(obs).shape == (3, 32)
    # Cameras share one ResNet-18 per modality.
    assert list(enc.image_encoders) == ["vision"]


def test_encoder_uses_group_norm_and_sees_the_image():
    enc = _encoder().eval()
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in enc.modules())
    obs = {"observation.state": torch.zeros(2, 2, 4), "observation.images.a": torch.zeros(2, 2, 3, 32, 32)}
    a = enc(obs)
    obs["observation.images.a"] = torch.rand(2, 2, 3, 32, 32)
    assert not torch.allclose(a, enc(obs))


def test_encoder_errors_name_the_feature():
    enc = _encoder()
    with pytest.raises(
        ValueError,
        match="observation.images.a: expected images of shape \\(C, H, W\\) = \\(3, 32, 32\\), got \\(3, 24, 24\\)",
    ):
        enc({"observation.state": torch.randn(1, 2, 4), "observation.images.a": torch.rand(1, 2, 3, 24, 24)})
    with pytest.raises(
        ValueError,
        match="observation.state: expected a tensor of shape \\(B, n_obs_steps, dim\\) with n_obs_steps=2",
    ):
        enc({"observation.state": torch.randn(1, 3, 4), "observation.images.a": torch.rand(1, 2, 3, 32, 32)})


def test_encoder_handles_non_rgb_images():
    enc = _encoder(channels=1)
    obs = {"observation.state": torch.randn(2, 2, 4), "observation.images.a": torch.rand(2, 2, 1, 32, 32)}
    assert enc(obs).shape == (2, 32)


def _visuotactile_encoder(n_obs_steps, cameras, tactile, crop_shape=None):
    keys = {**dict.fromkeys(cameras, (3, 32, 32)), **dict.fromkeys(tactile, (3, 16, 16))}
    return ObservationEncoder(
        state_dims={"observation.state": 4},
        image_shapes=keys,
        image_modalities={k: "tactile" if k in tactile else "vision" for k in keys},
        n_obs_steps=n_obs_steps,
        token_dim=32,
        num_layers=1,
        num_heads=4,
        num_keypoints=8,
        crop_shape=crop_shape,
    )


@pytest.mark.parametrize("n_obs_steps", [1, 2])
@pytest.mark.parametrize(
    ("cameras", "tactile"),
    [
        (("observation.images.front",), ("observation.images.tactile_left",)),
        (
            ("observation.images.front", "observation.images.wrist"),
            ("observation.images.tactile_left", "observation.images.tactile_right"),
        ),
    ],
)
def test_visuotactile_fusion_shapes_one_token_per_source_and_step(n_obs_steps, cameras, tactile):
    enc = _visuotactile_encoder(n_obs_steps, cameras, tactile, crop_shape=(28, 28))
    assert sorted(enc.image_encoders) == ["tactile", "vision"]
    # The camera crop is not applied to 16x16 tactile maps, which are upsampled to 64 instead.
    assert (
        enc.image_encoders["vision"].crop_shape == (28, 28)
        and enc.image_encoders["tactile"].crop_shape is None
    )
    fused_lengths = []
    enc.fusion.register_forward_pre_hook(lambda module, args: fused_lengths.append(args[0].shape[1]))
    obs = {"observation.state": torch.randn(3, n_obs_steps, 4)}
    obs.update({k: torch.rand(3, n_obs_steps, 3, 32, 32) for k in cameras})
    obs.update({k: torch.rand(3, n_obs_steps, 3, 16, 16) for k in tactile})
    assert enc(obs).shape == (3, 32)
    assert fused_lengths == [1 + n_obs_steps * (1 + len(cameras) + len(tactile))]  # read-out + tokens


def test_small_tactile_maps_are_upsampled_so_keypoints_see_where_the_contact_is():
    enc = _visuotactile_encoder(1, ("observation.images.front",), ("observation.images.tactile_left",)).eval()
    tactile = enc.image_encoders["tactile"]
    feature_sizes = []
    tactile.keypoints.register_forward_pre_hook(
        lambda module, args: feature_sizes.append(tuple(args[0].shape[-2:]))
    )
    left, right = torch.zeros(1, 3, 16, 16), torch.zeros(1, 3, 16, 16)
    left[..., 4:8, 2:6], right[..., 4:8, 10:14] = 1.0, 1.0
    assert not torch.allclose(tactile(left), tactile(right))
    assert feature_sizes[0] == (2, 2)  # 16 -> 64 -> 2x2 cells, not a single one
    gelsight = ImageEncoder(3, 32, 8, True, None, None, True, min_size=64)
    sizes = []
    gelsight.keypoints.register_forward_pre_hook(lambda module, args: sizes.append(tuple(args[0].shape[-2:])))
    gelsight(torch.rand(1, 3, 96, 128))
    assert sizes == [(3, 4)]  # large frames are not resized


def test_center_batch_gradient_keeps_values_and_removes_the_gradients_batch_mean():
    x = torch.randn(4, 3, requires_grad=True)
    weights = torch.randn(4, 3)
    y = center_batch_gradient(x)
    assert torch.equal(y, x)
    (y * weights).sum().backward()
    assert torch.allclose(x.grad, weights - weights.mean(dim=0, keepdim=True))


@pytest.mark.parametrize("centered", [False, True])
def test_image_encoder_centres_only_the_trunks_gradient_when_asked(centered):
    torch.manual_seed(0)
    encoder = ImageEncoder(3, 16, 4, True, None, None, True, center_trunk_gradients=centered)
    trunk_outputs = []

    def keep_output(module, args, out):
        out.retain_grad()
        trunk_outputs.append(out)

    encoder.trunk.register_forward_hook(keep_output)
    tokens = encoder(torch.rand(5, 3, 32, 32))
    (tokens * torch.randn(16)).sum().backward()
    batch_mean_of_grad = trunk_outputs[0].grad.mean(dim=0).abs().max()
    assert (batch_mean_of_grad < 1e-7) == centered
    assert encoder.out[0].weight.grad.abs().max() > 0


def test_udit_with_several_actions_per_token_groups_consecutive_actions():
    torch.manual_seed(0)
    net = _udit(actions_per_token=2)
    with torch.no_grad():
        for p in net.parameters():
            p.add_(0.1 * torch.randn_like(p))
    x, t, d, c = torch.randn(2, 8, 3), torch.rand(2), torch.rand(2), torch.randn(2, 8)
    base = net(x, t, d, c)
    assert base.shape == (2, 8, 3)
    assert net.input_proj.in_features == 6 and net.output_proj.out_features == 6
    # Half as many tokens: attention runs over 4 positions.
    seen = []
    net.encoder[0].attn.register_forward_hook(lambda _m, inputs, _o: seen.append(inputs[0].shape[1]))
    net(x, t, d, c)
    assert seen == [4]
    # Swapping the two actions inside a token changes the output (they are not pooled).
    swapped = x.clone()
    swapped[:, [0, 1]] = x[:, [1, 0]]
    assert not torch.allclose(net(swapped, t, d, c), base)
    with pytest.raises(ValueError, match="horizon 7 is not a multiple of actions_per_token=2"):
        net(torch.randn(2, 7, 3), t, d, c)
