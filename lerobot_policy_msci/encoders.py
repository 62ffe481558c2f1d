"""Observation encoders: state MLPs, ResNet-18 image encoders and a transformer that fuses them.

Every observation step contributes one token per state vector and one per image. A learned
embedding marks each token's source (which state, which camera) and another its observation
step. A transformer encoder runs over all tokens plus a learned read-out token, whose output is
the conditioning vector of the velocity network.

Images are grouped into modalities (for example "vision" and "tactile"); each modality has its
own ResNet-18, shared by the cameras of that modality. The ResNets are randomly initialised by
default, because nothing can be downloaded in many deployments, with GroupNorm in place of
BatchNorm as usual for diffusion-style policies (BatchNorm's batch statistics differ between
training and one-observation inference). Pretrained torchvision weights can be loaded from a
local file instead.
"""

from __future__ import annotations

from collections.abc import Mapping

import torch
import torch.nn.functional as F  # noqa: N812
import torchvision
from torch import Tensor, nn


class SpatialSoftmax(nn.Module):
    """Keypoints from a feature map: the expected (x, y) of a softmax over each of ``num_keypoints``
    learned channels (Levine et al. 2016), which keeps where things are in the image."""

    def __init__(self, in_channels: int, num_keypoints: int):
        super().__init__()
        self.keypoint_proj = nn.Conv2d(in_channels, num_keypoints, kernel_size=1)

    def forward(self, features: Tensor) -> Tensor:
        maps = self.keypoint_proj(features)
        b, k, h, w = maps.shape
        attention = F.softmax(maps.flatten(2), dim=-1)
        ys = torch.linspace(-1.0, 1.0, h, device=maps.device, dtype=attention.dtype)
        xs = torch.linspace(-1.0, 1.0, w, device=maps.device, dtype=attention.dtype)
        grid_y, grid_x = torch.meshgrid(ys, xs, indexing="ij")
        grid = torch.stack([grid_x.flatten(), grid_y.flatten()], dim=-1)  # (h*w, 2)
        return (attention @ grid).reshape(b, 2 * k)


def center_batch_gradient(x: Tensor) -> Tensor:
    """``x`` unchanged in the forward pass; in the backward pass its gradient less the gradient's mean over
    the batch (dim 0), so that what flows further back only tells the batch's items apart."""
    return x - (x - x.detach()).mean(dim=0, keepdim=True)


def make_resnet18_trunk(use_group_norm: bool, pretrained_weights_path: str | None) -> nn.Module:
    """ResNet-18 without its pooling and classifier: (B, 3, H, W) -> (B, 512, H/32, W/32)."""
    if use_group_norm and pretrained_weights_path:
        raise ValueError(
            "pretrained ResNet-18 weights were trained with BatchNorm: set use_group_norm=False to load them"
        )
    norm_layer = (lambda channels: nn.GroupNorm(channels // 16, channels)) if use_group_norm else None
    resnet = torchvision.models.resnet18(weights=None, norm_layer=norm_layer)
    if pretrained_weights_path:
        state = torch.load(pretrained_weights_path, map_location="cpu", weights_only=True)
        resnet.load_state_dict(state)
    return nn.Sequential(*list(resnet.children())[:-2])


class ImageEncoder(nn.Module):
    """ResNet-18, then spatial-softmax keypoints (where things are) next to the globally pooled
    features (what is there), and a linear layer to the token width. The pooled features matter for
    small images, whose feature map can be a single cell where keypoints carry nothing.

    An optional crop (random while training, centred at inference) is applied first. Images whose
    shorter side is below ``min_size`` (a 16x16 simulated force map) are first upsampled bilinearly to
    it, so that the feature map keeps a few cells for the keypoints instead of collapsing to one.

    With ``center_trunk_gradients`` the trunk's features pass through ``center_batch_gradient`` while
    training: the part of the gradient that is the same for every image (early on, the loss mostly wants
    one shift of the conditioning for all observations) is left to the layers after the trunk. Adam
    otherwise moves every trunk weight along it, and the trunk learns to map every image to the same
    features.
    """

    def __init__(
        self,
        in_channels: int,
        token_dim: int,
        num_keypoints: int,
        use_group_norm: bool,
        pretrained_weights_path: str | None,
        crop_shape: tuple[int, int] | None,
        crop_is_random: bool,
        min_size: int = 0,
        center_trunk_gradients: bool = True,
    ):
        super().__init__()
        self.in_channels = in_channels
        self.center_trunk_gradients = center_trunk_gradients
        self.trunk = make_resnet18_trunk(use_group_norm, pretrained_weights_path)
        if in_channels != 3:
            # ResNet's stem expects RGB; other channel counts (for example a 3-channel force map
            # is fine, a 1-channel depth map is not) get their own first convolution.
            self.trunk[0] = nn.Conv2d(in_channels, 64, kernel_size=7, stride=2, padding=3, bias=False)
        self.keypoints = SpatialSoftmax(512, num_keypoints)
        self.out = nn.Sequential(nn.Linear(2 * num_keypoints + 512, token_dim), nn.SiLU())
        self.crop_shape = tuple(crop_shape) if crop_shape else None
        self.crop_is_random = crop_is_random
        self.min_size = min_size

    def _crop(self, x: Tensor) -> Tensor:
        if self.crop_shape is None:
            return x
        if self.training and self.crop_is_random:
            return torchvision.transforms.RandomCrop(self.crop_shape)(x)
        return torchvision.transforms.CenterCrop(self.crop_shape)(x)

    def trunk_input(self, images: Tensor) -> Tensor:
        """The images as the trunk gets them: upsampled to ``min_size`` if smaller, then cropped."""
        shorter = min(images.shape[-2:])
        if shorter < self.min_size:
            scale = self.min_size / shorter
            images = F.interpolate(images, scale_factor=scale, mode="bilinear", align_corners=False)
        return self._crop(images)

    def forward(self, images: Tensor) -> Tensor:
        """(N, C, H, W) -> (N, token_dim)."""
        features = self.trunk(self.trunk_input(images))
        if self.center_trunk_gradients and features.requires_grad:
            features = center_batch_gradient(features)
        return self.out(torch.cat([self.keypoints(features), features.mean(dim=(2, 3))], dim=-1))


class ObservationEncoder(nn.Module):
    """Fuses state vectors and images over ``n_obs_steps`` into one conditioning vector.

    Args:
        state_dims: feature key -> dimension, for each state-like input (robot and environment state).
        image_shapes: feature key -> (C, H, W).
        image_modalities: feature key -> modality name; keys of one modality share a ResNet-18.
        crop_shape: applied to the "vision" modality only (a camera crop does not fit a tactile map).
        tactile_min_size: images of the "tactile" modality with a shorter side below this are upsampled
            to it before their ResNet-18 (see ``ImageEncoder``); GelSight-sized frames are left as they are.
        center_trunk_gradients: see ``ImageEncoder``.
    """

    def __init__(
        self,
        state_dims: Mapping[str, int],
        image_shapes: Mapping[str, tuple[int, int, int]],
        image_modalities: Mapping[str, str],
        n_obs_steps: int,
        token_dim: int,
        num_layers: int,
        num_heads: int,
        num_keypoints: int = 32,
        use_group_norm: bool = True,
        pretrained_weights_path: str | None = None,
        crop_shape: tuple[int, int] | None = None,
        crop_is_random: bool = True,
        dropout: float = 0.0,
        tactile_min_size: int = 64,
        center_trunk_gradients: bool = True,
    ):
        super().__init__()
        if not state_dims and not image_shapes:
            raise ValueError("ObservationEncoder needs at least one state or image input")
        if set(image_modalities) != set(image_shapes):
            raise ValueError(
                f"every image key needs a modality: image keys {sorted(image_shapes)}, "
                f"modality keys {sorted(image_modalities)}"
            )
        by_module_key: dict[str, list[str]] = {}
        for key in [*state_dims, *image_shapes]:
            by_module_key.setdefault(_module_key(key), []).append(key)
        collisions = [keys for keys in by_module_key.values() if len(keys) > 1]
        if collisions:
            raise ValueError(
                f"observation features {collisions[0]} would share one encoder (their names differ "
                "only by '.' against '__'); rename one with --rename_map"
            )
        self.state_keys = list(state_dims)
        self.image_keys = list(image_shapes)
        self.image_shapes = {key: tuple(shape) for key, shape in image_shapes.items()}
        self.image_modalities = dict(image_modalities)
        self.n_obs_steps = n_obs_steps

        self.state_mlps = nn.ModuleDict(
            {
                _module_key(key): nn.Sequential(
                    nn.Linear(dim, token_dim), nn.SiLU(), nn.Linear(token_dim, token_dim)
                )
                for key, dim in state_dims.items()
            }
        )
        modalities = sorted(set(self.image_modalities.values()))
        channels = {}
        for key, modality in self.image_modalities.items():
            c = self.image_shapes[key][0]
            if channels.setdefault(modality, c) != c:
                raise ValueError(
                    f"images of modality {modality!r} share a ResNet-18 and must have the same channel count: "
                    f"{key} has {c}, another has {channels[modality]}"
                )
        self.image_encoders = nn.ModuleDict(
            {
                modality: ImageEncoder(
                    channels[modality],
                    token_dim,
                    num_keypoints,
                    use_group_norm,
                    pretrained_weights_path,
                    crop_shape if modality == "vision" else None,
                    crop_is_random,
                    tactile_min_size if modality == "tactile" else 0,
                    center_trunk_gradients,
                )
                for modality in modalities
            }
        )
        num_sources = len(self.state_keys) + len(self.image_keys)
        self.source_embed = nn.Parameter(torch.randn(num_sources, token_dim) * 0.02)
        self.step_embed = nn.Parameter(torch.randn(n_obs_steps, token_dim) * 0.02)
        self.readout = nn.Parameter(torch.randn(1, 1, token_dim) * 0.02)
        layer = nn.TransformerEncoderLayer(
            token_dim,
            num_heads,
            dim_feedforward=4 * token_dim,
            dropout=dropout,
            activation="gelu",
            batch_first=True,
            norm_first=True,
        )
        self.fusion = nn.TransformerEncoder(layer, num_layers, enable_nested_tensor=False)
        self.final_norm = nn.LayerNorm(token_dim)
        self.output_dim = token_dim

    def backbone_parameters(self) -> list[nn.Parameter]:
        """The parameters of the ResNet-18 trunks (every modality), for a learning rate of their own."""
        return [p for encoder in self.image_encoders.values() for p in encoder.trunk.parameters()]

    def forward(self, observations: Mapping[str, Tensor]) -> Tensor:
        """``observations[key]`` is (B, n_obs_steps, dim) for states and (B, n_obs_steps, C, H, W)
        for images. Returns (B, token_dim)."""
        tokens = []
        for key in self.state_keys:
            x = observations[key]
            _check_obs_shape(key, x, self.n_obs_steps, 3)
            tokens.append(self.state_mlps[_module_key(key)](x))
        for key in self.image_keys:
            x = observations[key]
            _check_obs_shape(key, x, self.n_obs_steps, 5)
            if tuple(x.shape[2:]) != self.image_shapes[key]:
                raise ValueError(
                    f"{key}: expected images of shape (C, H, W) = {self.image_shapes[key]}, "
                    f"got {tuple(x.shape[2:])}"
                )
            b, s = x.shape[:2]
            features = self.image_encoders[self.image_modalities[key]](x.flatten(0, 1))
            tokens.append(features.reshape(b, s, -1))
        # (B, n_obs_steps, num_sources, D) with source and step embeddings added.
        h = torch.stack(tokens, dim=2) + self.source_embed[None, None] + self.step_embed[None, :, None]
        h = h.flatten(1, 2)
        h = torch.cat([self.readout.expand(h.shape[0], -1, -1), h], dim=1)
        return self.final_norm(self.fusion(h)[:, 0])


def _module_key(feature_key: str) -> str:
    # ModuleDict keys may not contain dots.
    return feature_key.replace(".", "__")


def _check_obs_shape(key: str, x: Tensor, n_obs_steps: int, ndim: int) -> None:
    if x.dim() != ndim or x.shape[1] != n_obs_steps:
        kind = "(B, n_obs_steps, dim)" if ndim == 3 else "(B, n_obs_steps, C, H, W)"
        raise ValueError(
            f"{key}: expected a tensor of shape {kind} with n_obs_steps={n_obs_steps}, "
            f"got shape {tuple(x.shape)}"
        )
