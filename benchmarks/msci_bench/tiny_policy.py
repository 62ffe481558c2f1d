"""Small msci policies for the tests and the benchmarks' smoke runs: one builder of an `MsciConfig` (or an
`MsciPolicy`) on the CPU from feature shapes, and the `--policy.*` arguments of a small network for
lerobot-train runs."""

from __future__ import annotations

from collections.abc import Mapping

from lerobot.configs import FeatureType, PolicyFeature

from lerobot_policy_msci import MsciConfig, MsciPolicy

# A forward pass in milliseconds on a CPU.
TINY_NETWORK = {
    "hidden_dim": 32,
    "num_heads": 2,
    "num_encoder_layers": 1,
    "obs_token_dim": 32,
    "fusion_num_layers": 1,
    "fusion_num_heads": 2,
}
# MsciConfig's own sizes.
DEFAULT_NETWORK: dict = {}
# The paper's training (AGA, L_MC summed over j), which MsciConfig's defaults leave.
PAPER_TRAINING = {"use_aga": True, "consistency_loss_reduction": "sum"}
# A lerobot-train run of a few steps in seconds on a CPU.
SMALL_NETWORK_ARGS = (
    "--policy.hidden_dim=64",
    "--policy.num_heads=4",
    "--policy.num_encoder_layers=1",
    "--policy.obs_token_dim=64",
    "--policy.fusion_num_layers=1",
    "--policy.codebook_size=64",
)
# A six-step lerobot-train run at batch 4 that saves one checkpoint, in the main process, without wandb.
SIX_STEP_RUN_ARGS = (
    "--steps=6",
    "--batch_size=4",
    "--save_freq=6",
    "--log_freq=3",
    "--num_workers=0",
    "--wandb.enable=false",
)

Shapes = Mapping[str, tuple[int, ...] | PolicyFeature]


def msci_config(
    inputs: Shapes | None = None, action_dim: int | None = None, network: Mapping = TINY_NETWORK, **overrides
) -> MsciConfig:
    """An MsciConfig on the CPU with these input features and an action of ``action_dim``: a shape of three
    dimensions is an image (C, H, W), any other a state; a `PolicyFeature` is taken as it is. Without them,
    `make_policy` fills the features in from a dataset, as lerobot-train does. ``network``'s sizes, then
    ``overrides``, replace MsciConfig's defaults."""
    features = {
        key: shape
        if isinstance(shape, PolicyFeature)
        else PolicyFeature(FeatureType.VISUAL if len(shape) == 3 else FeatureType.STATE, tuple(shape))
        for key, shape in (inputs or {}).items()
    }
    action = {} if action_dim is None else {"action": PolicyFeature(FeatureType.ACTION, (action_dim,))}
    return MsciConfig(
        device="cpu", input_features=features, output_features=action, **{**network, **overrides}
    )


def msci_policy(inputs: Shapes, action_dim: int, network: Mapping = TINY_NETWORK, **overrides) -> MsciPolicy:
    """An MsciPolicy of ``msci_config(inputs, action_dim, network, **overrides)``."""
    return MsciPolicy(msci_config(inputs, action_dim, network, **overrides))
