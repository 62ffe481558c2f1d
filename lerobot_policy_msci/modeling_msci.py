"""MSCI policy: "Imitation Learning Policy based on Multi-Step Consistent Integration Shortcut Model".

A shortcut flow-matching model v(a_t, t, d | o) over action chunks, trained with a flow-matching
loss and a multi-step consistency loss combined by Adaptive Gradient Allocation, and sampled in
one step by default.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import logging
from collections import deque

import torch
from huggingface_hub import ModelCard
from lerobot.policies.act.modeling_act import ACTTemporalEnsembler
from lerobot.policies.pretrained import PreTrainedPolicy
from lerobot.policies.rtc.modeling_rtc import RTCProcessor
from lerobot.policies.utils import populate_queues
from lerobot.utils.constants import ACTION, OBS_PREFIX
from lerobot.utils.device_utils import resolve_safetensors_device
from safetensors import SafetensorError
from safetensors.torch import load_file as load_safetensors_file
from torch import Tensor, nn

from .aga import AdaptiveGradientAllocation
from .codebook import GaussianCodebook
from .configuration_msci import MsciConfig
from .distributed import on_any_process, process_rank
from .ema import WeightAverage
from .encoders import ObservationEncoder
from .objectives import make_objective
from .processor_msci import check_stats_are_finite
from .shortcut import VelocityFn, euler_sample
from .udit1d import UDiT1d

logger = logging.getLogger(__name__)

ACTION_IS_PAD = "action_is_pad"
# With on_nonfinite_batch="skip", training stops once more than this share of its batches (after the first
# few) were skipped: then the data or its normalization statistics are broken, not one batch.
MAX_SKIPPED_BATCH_SHARE = 0.05
SKIPS_ALLOWED_ANYWAY = 10


class MsciPolicy(PreTrainedPolicy):
    """LeRobot policy wrapper: observation queues, action queue, training losses and AGA."""

    config_class = MsciConfig
    name = "msci"

    def __init__(self, config: MsciConfig, dataset_stats=None, dataset_meta=None, **kwargs):
        """``dataset_stats`` and ``dataset_meta`` are passed by ``make_policy``; normalization happens in
        the processor pipeline, but non-finite statistics are refused here, before any training."""
        if not isinstance(config, MsciConfig):
            raise TypeError(
                f"MsciPolicy needs an MsciConfig (policy type 'msci'), got {type(config).__name__} "
                f"(policy type {getattr(config, 'type', '?')!r}): this checkpoint belongs to another policy type"
            )
        super().__init__(config)
        config.validate_features()
        if dataset_stats is not None:
            check_stats_are_finite(config, dataset_stats)
        self.config = config
        self.model = MsciModel(config)
        # The moving average of the weights that inference uses; training updates the online model.
        self.ema = (
            WeightAverage(self.model, config.ema_weights_power, config.ema_weights_max_decay)
            if config.use_ema_weights
            else None
        )
        self.aga = (
            AdaptiveGradientAllocation(
                config.aga_c_init,
                config.aga_gamma,
                config.aga_beta,
                config.aga_n_start,
                config.aga_gradient_mode,
                config.aga_keep_gradient_scale,
            )
            if config.use_aga
            else None
        )
        # Counts training forward passes; drives the consistency step-count schedule and is saved
        # with the weights so that a resumed run continues the schedule.
        self.register_buffer("training_step", torch.tensor(0, dtype=torch.int64))
        # Training noise comes from a generator re-seeded at every step from this seed, the step and the
        # process rank, not from the global RNG, whose use by LeRobot's data loading differs between an
        # uninterrupted and a resumed run. Drawn from the global RNG (seeded by lerobot-train's --seed)
        # and saved with the weights, so a resumed run draws exactly the noise it would have drawn.
        self.register_buffer("noise_seed", torch.randint(0, 2**62, (), dtype=torch.int64))
        self._queues: dict[str, deque] = {}
        self._training_batches = 0
        self._skipped_batches = 0
        self.temporal_ensembler = (
            ACTTemporalEnsembler(config.temporal_ensemble_coeff, config.horizon - config.n_obs_steps + 1)
            if config.temporal_ensemble_coeff is not None
            else None
        )
        self.rtc_processor: RTCProcessor | None = None
        self.init_rtc_processor()
        self.reset()

    @classmethod
    def _load_as_safetensor(
        cls, model: MsciPolicy, model_file: str, map_location: str, strict: bool
    ) -> MsciPolicy:
        """Load weights strictly: a checkpoint that lacks a tensor or has extra ones is refused, because
        LeRobot's default (strict=False) would leave those weights at their random initial values."""
        try:
            state = load_safetensors_file(model_file, device=resolve_safetensors_device(map_location))
        except (SafetensorError, OSError) as error:
            raise ValueError(
                f"{model_file} is not a readable safetensors file (truncated or corrupted?): {error}"
            ) from error
        expected = model.state_dict()
        if not model.config.use_ema_weights and any(key.startswith("ema.") for key in state):
            # A moving-average checkpoint loaded with --policy.use_ema_weights=false acts with its online weights.
            logger.info(
                "%s: use_ema_weights=false, so the moving average of the weights is left out", model_file
            )
            state = {key: value for key, value in state.items() if not key.startswith("ema.")}
        missing = sorted(set(expected) - set(state))
        unexpected = sorted(set(state) - set(expected))
        if missing and all(key.startswith("ema.") for key in missing):
            raise ValueError(
                f"{model_file} has no moving-average weights, but this configuration asks for them "
                "(use_ema_weights=True): load it with --policy.use_ema_weights=false (a checkpoint "
                "trained without the average, or by a plugin version without it)"
            )
        if missing or unexpected:
            raise ValueError(
                f"{model_file} does not match this msci configuration: missing tensors {missing[:10]}"
                f"{' ...' if len(missing) > 10 else ''}, unexpected tensors {unexpected[:10]}"
                f"{' ...' if len(unexpected) > 10 else ''}"
            )
        wrong = [
            (k, tuple(state[k].shape), tuple(v.shape))
            for k, v in expected.items()
            if state[k].shape != v.shape
        ]
        if wrong:
            key, got, want = wrong[0]
            raise ValueError(f"{model_file}: tensor {key} has shape {got}, the configuration expects {want}")
        model.load_state_dict(state, strict=True)
        return model

    @property
    def observation_keys(self) -> list[str]:
        return list(self.config.state_features) + list(self.config.image_features)

    def trainable_parameters(self) -> list[nn.Parameter]:
        return [p for p in self.parameters() if p.requires_grad]

    def get_optim_params(self) -> list[dict]:
        """lerobot-train's parameter groups: everything but the ResNet-18 trunks (at the optimizer's lr), then
        the trunks, with `optimizer_lr_backbone` when it is set."""
        backbone_ids = {id(p) for p in self.model.obs_encoder.backbone_parameters()}
        trainable = self.trainable_parameters()
        groups = [{"params": [p for p in trainable if id(p) not in backbone_ids]}]
        backbone = [p for p in trainable if id(p) in backbone_ids]
        if backbone:
            groups.append({"params": backbone})
            if self.config.optimizer_lr_backbone is not None:
                groups[-1]["lr"] = self.config.optimizer_lr_backbone
        return groups

    def reset(self):
        """Clear the observation history and the action queue; call on every env reset."""
        self._queues = {key: deque(maxlen=self.config.n_obs_steps) for key in self.observation_keys}
        self._queues[ACTION] = deque(maxlen=self.config.n_action_steps)
        if self.temporal_ensembler is not None:
            self.temporal_ensembler.reset()

    # ----------------------------------------------------------------------------- inference

    def supports_rtc(self) -> bool:
        return True

    def init_rtc_processor(self) -> None:
        """Build the Real-Time Chunking guidance from ``config.rtc_config`` (lerobot-rollout calls this after
        setting it for ``--inference.type=rtc``)."""
        rtc = self.config.rtc_config
        if rtc is None or not rtc.enabled:
            self.rtc_processor = None
            return
        self.config.check_rtc_compatible()
        # Each Euler step of size 1/N moves the prefix by weight/N of its distance to the left-over actions, so
        # a weight above N overshoots them (LeRobot's default of 10 suits pi0's 10 steps, not one step).
        steps = self.config.num_inference_steps
        if rtc.max_guidance_weight > steps:
            logger.info(
                "msci RTC: max_guidance_weight %s lowered to num_inference_steps=%d",
                rtc.max_guidance_weight,
                steps,
            )
            rtc = dataclasses.replace(rtc, max_guidance_weight=float(steps))
        self.rtc_processor = RTCProcessor(rtc)

    @torch.no_grad()
    def predict_action_chunk(
        self,
        batch: dict[str, Tensor],
        noise: Tensor | None = None,
        inference_delay: int | None = None,
        prev_chunk_left_over: Tensor | None = None,
        execution_horizon: int | None = None,
    ) -> Tensor:
        """Actions starting at the current observation: (B, n_action_steps, action_dim), or under Real-Time
        Chunking the whole rest of the chunk, its first actions guided toward ``prev_chunk_left_over`` (the
        previous chunk's unexecuted normalized actions; ``inference_delay`` of them execute while this one is
        generated).

        ``batch`` holds either single frames, (B, ...) per feature, which are appended to the observation
        history (the first frame fills it), or whole histories, (B, n_obs_steps, ...). ``noise`` of shape
        (B, horizon, action_dim) replaces the draw from the codebook.
        """
        if self._is_single_frame(batch):
            self._observe(batch)
            observations = self._history()
        else:
            observations = self._stacked_observations(batch, allow_extra=False)
        if self.rtc_processor is None:
            return self._chunk(observations, noise)
        guidance = self._rtc_guidance(prev_chunk_left_over, inference_delay or 0, execution_horizon)
        return self._chunk(observations, noise, self.config.horizon, guidance)

    def _rtc_guidance(
        self, prev_chunk_left_over: Tensor | None, inference_delay: int, execution_horizon: int | None
    ):
        """Wrap a velocity function in LeRobot's RTC guidance, which runs time the other way (noise at 1,
        velocity toward the noise). RTC needs n_obs_steps = 1, so the chunk starts at the current step."""
        processor = self.rtc_processor

        def guide(velocity_fn: VelocityFn) -> VelocityFn:
            def guided(x: Tensor, t: Tensor, d: Tensor) -> Tensor:
                return -processor.denoise_step(
                    x,
                    prev_chunk_left_over,
                    inference_delay,
                    1.0 - float(t[0]),
                    lambda xt: -velocity_fn(xt, t, d),
                    execution_horizon,
                )

            return guided

        return guide

    @torch.no_grad()
    def select_action(self, batch: dict[str, Tensor], noise: Tensor | None = None) -> Tensor:
        """One action per call; a new chunk is generated every ``n_action_steps`` calls (every call, ensembled
        with the earlier chunks, under temporal ensembling)."""
        self._observe(batch)
        if self.temporal_ensembler is not None:
            return self.temporal_ensembler.update(self._chunk(self._history(), noise, self.config.horizon))
        if len(self._queues[ACTION]) == 0:
            actions = self._chunk(self._history(), noise)
            self._queues[ACTION].extend(actions.transpose(0, 1))
        return self._queues[ACTION].popleft()

    @property
    def inference_model(self) -> MsciModel:
        """The network that generates actions: the moving average of the weights when it is enabled."""
        return self.model if self.ema is None else self.ema.average

    def _chunk(
        self, observations: dict[str, Tensor], noise: Tensor | None, length: int | None = None, guidance=None
    ) -> Tensor:
        """Up to ``length`` (default n_action_steps) actions from the current observation on."""
        actions = self.inference_model.generate(
            observations, self.config.num_inference_steps, noise, guidance
        )
        if not torch.isfinite(actions).all():
            raise ValueError(
                f"msci: the generated actions are not finite; {self._nonfinite_cause(observations)}"
            )
        start = self.config.n_obs_steps - 1
        return actions[:, start : start + (length or self.config.n_action_steps)]

    def _nonfinite_cause(self, observations: dict[str, Tensor]) -> str:
        """Why a chunk came out NaN or inf: broken weights, or an observation far outside the training range."""
        prefix = "model." if self.ema is None else "ema.average."  # the names in model.safetensors
        broken = [
            prefix + name
            for name, tensor in self.inference_model.state_dict().items()
            if tensor.is_floating_point() and not torch.isfinite(tensor).all()
        ]
        if broken:
            return (
                f"the checkpoint's weights are: {len(broken)} tensor(s) hold NaN or inf, e.g. {broken[:5]}. "
                "Use an earlier checkpoint"
            )
        key, x = max(observations.items(), key=lambda item: float(item[1].abs().max()))
        return (
            f"the weights are finite; the largest normalized observation is {float(x.abs().max()):.3g}, in {key} "
            "(the training data's are of order 1 after normalization). Check that sensor and its units"
        )

    def _is_single_frame(self, batch: dict[str, Tensor]) -> bool:
        self._check_keys(batch, allow_extra=False)
        key = self.observation_keys[0]
        return batch[key].dim() == len(self._feature_shape(key)) + 1

    def _observe(self, batch: dict[str, Tensor]) -> None:
        self._check_keys(batch, allow_extra=False)
        frames = {}
        for key in self.observation_keys:
            x = batch[key]
            expected = self._feature_shape(key)
            if x.dim() != len(expected) + 1 or tuple(x.shape[1:]) != expected:
                raise ValueError(
                    f"{key}: expected one frame per batch item, shape (B, {', '.join(map(str, expected))}),"
                    f" got {tuple(x.shape)}"
                )
            if not torch.isfinite(x).all():
                raise ValueError(f"{key}: observation contains NaN or inf")
            frames[key] = x
        self._queues = populate_queues(self._queues, frames)

    def _history(self) -> dict[str, Tensor]:
        return {key: torch.stack(list(self._queues[key]), dim=1) for key in self.observation_keys}

    def _stacked_observations(self, batch: dict[str, Tensor], allow_extra: bool) -> dict[str, Tensor]:
        """Observations of shape (B, n_obs_steps, ...); with n_obs_steps = 1, (B, ...) is accepted too.

        Training batches carry every feature of the dataset, and ``input_features`` may be a deliberate
        subset of them, so extra features are allowed there; at inference they mean a mismatch.
        """
        self._check_keys(batch, allow_extra)
        observations = {}
        for key in self.observation_keys:
            x = _with_feature_dim(batch[key], self._feature_shape(key))
            n_feature_dims = len(self._feature_shape(key))
            if self.config.n_obs_steps == 1 and x.dim() == n_feature_dims + 1:
                x = x.unsqueeze(1)
            if x.dim() != n_feature_dims + 2 or x.shape[1] != self.config.n_obs_steps:
                raise ValueError(
                    f"{key}: expected shape (B, n_obs_steps={self.config.n_obs_steps}, "
                    f"{', '.join(map(str, self._feature_shape(key)))}), got {tuple(x.shape)}"
                )
            observations[key] = x
        return observations

    def _feature_shape(self, key: str) -> tuple[int, ...]:
        return tuple(self.config.input_features[key].shape)

    def _check_keys(self, batch: dict[str, Tensor], allow_extra: bool = True) -> None:
        present = sorted(k for k in batch if isinstance(k, str) and k.startswith(OBS_PREFIX))
        missing = [key for key in self.observation_keys if key not in batch]
        ignored = set(self.config.excluded_observation_features)
        extra = [key for key in present if key not in self.observation_keys and key not in ignored]
        if missing or (extra and not allow_extra):
            raise KeyError(
                f"msci: observation features do not match the policy's: missing {missing}, extra {extra}; "
                f"expected {self.observation_keys}, got {present}. Rename features with --rename_map, or train "
                "a policy on the features this robot or env provides."
            )

    # ----------------------------------------------------------------------------- training

    def forward(self, batch: dict[str, Tensor]) -> tuple[Tensor, dict]:
        """Training loss: L_FM and L_MC, combined by AGA (or summed when ``use_aga`` is False); or the
        single loss of a baseline ``training_objective``."""
        observations = self._stacked_observations(batch, allow_extra=True)
        if ACTION not in batch:
            raise KeyError("msci: the training batch has no 'action'")
        actions = batch[ACTION]
        if self.config.action_feature.shape == (1,) and actions.dim() == 2:
            actions = actions.unsqueeze(-1)  # LeRobot's datasets return a size-1 action as (B, horizon)
        expected = (self.config.horizon, self.config.action_feature.shape[0])
        if actions.dim() != 3 or tuple(actions.shape[1:]) != expected:
            raise ValueError(
                f"action: expected shape (B, horizon, action_dim) = (B, {expected[0]}, {expected[1]}), "
                f"got {tuple(actions.shape)}"
            )
        action_is_pad = batch.get(ACTION_IS_PAD) if self.config.do_mask_loss_for_padding else None
        if self.config.do_mask_loss_for_padding and action_is_pad is None:
            raise KeyError("msci: do_mask_loss_for_padding=True needs 'action_is_pad' in the batch")
        training = torch.is_grad_enabled() and self.training
        if training:
            self._training_batches += 1
        nonfinite = [
            key for key, x in {**observations, ACTION: actions}.items() if not torch.isfinite(x).all()
        ]
        # Every process must take the same path, or the others would wait forever in AGA's all-reduce.
        if on_any_process(bool(nonfinite), actions.device):
            return self._nonfinite_batch(
                f"features {nonfinite} of the training batch contain NaN or inf"
                if nonfinite
                else "another process's training batch contains NaN or inf"
            )

        repeats = -(-self.model.objective.min_batch_size // actions.shape[0])
        if repeats > 1:
            # LeRobot keeps an epoch's short last batch; a one-sample batch serves both of msci's losses.
            observations = {key: x.repeat_interleave(repeats, dim=0) for key, x in observations.items()}
            actions = actions.repeat_interleave(repeats, dim=0)
            action_is_pad = None if action_is_pad is None else action_is_pad.repeat_interleave(repeats, dim=0)
        losses, extra = self.model.compute_losses(
            observations, actions, int(self.training_step), action_is_pad, self._training_generator()
        )
        if on_any_process(not all(bool(torch.isfinite(value)) for value in losses.values()), actions.device):
            values = ", ".join(f"{name}={value.item()}" for name, value in losses.items())
            return self._nonfinite_batch(f"the losses are not finite on at least one process (here {values})")
        info = {name: value.item() for name, value in losses.items()} | extra
        if self.aga is not None and training:
            loss, aga_stats = self.aga(losses["loss_fm"], losses["loss_mc"], self.trainable_parameters())
            info.update(aga_stats)
        else:
            loss = self.model.objective.total_loss(losses, actions.shape[0])
        if training:
            self.training_step += 1
        return loss, info

    def _training_generator(self) -> torch.Generator:
        """A CPU generator for this step's noise, distinct per step and per process."""
        mixed = (
            int(self.noise_seed) * 6364136223846793005
            + int(self.training_step) * 1442695040888963407
            + process_rank()
        ) % 2**63
        return torch.Generator().manual_seed(mixed)

    def _nonfinite_batch(self, problem: str) -> tuple[Tensor, dict]:
        """Raise, or with ``on_nonfinite_batch="skip"`` return a zero loss that leaves every training state
        (AGA, step counter) untouched."""
        if self.config.on_nonfinite_batch == "raise":
            raise ValueError(f"msci: {problem}. Set --policy.on_nonfinite_batch=skip to skip such batches.")
        self._skipped_batches += 1
        if self._skipped_batches > max(
            SKIPS_ALLOWED_ANYWAY, MAX_SKIPPED_BATCH_SHARE * self._training_batches
        ):
            raise ValueError(
                f"msci: {self._skipped_batches} of {self._training_batches} training batches were "
                f"skipped (latest: {problem}); more than {MAX_SKIPPED_BATCH_SHARE:.0%} means the "
                "dataset or its normalization statistics are broken, not one batch"
            )
        params = self.trainable_parameters()
        # Zero gradients for every parameter; LeRobot's loop still calls optimizer.step().
        zero = sum((p * 0.0).sum() for p in params)
        return zero, {"skipped_nonfinite_batch": 1.0}

    def update(self) -> None:
        """Called by lerobot-train after each optimizer step: advance the moving averages (the consistency
        targets' network and the weights used for inference)."""
        if self.model.ema_velocity is not None:
            self.model.update_ema(self.config.ema_decay)
        if self.ema is not None:
            self.ema.update(self.model)

    # ----------------------------------------------------------------------------- hub

    def generate_model_card(
        self,
        dataset_repo_id: str,
        model_type: str,
        license: str | None,
        tags: list[str] | None,
        cfg=None,
        dataset_meta=None,
    ) -> ModelCard:
        """A card that tells readers to install the plugin; LeRobot's generic card does not."""
        return ModelCard(msci_model_card(self, dataset_repo_id, license, tags, cfg, dataset_meta))


class MsciModel(nn.Module):
    """The observation encoder, the UDiT1d velocity network and the codebook prior."""

    def __init__(self, config: MsciConfig):
        super().__init__()
        self.config = config
        action_dim = config.action_feature.shape[0]
        self.obs_encoder = ObservationEncoder(
            state_dims={key: ft.shape[0] for key, ft in config.state_features.items()},
            image_shapes={key: tuple(ft.shape) for key, ft in config.image_features.items()},
            image_modalities={
                key: "tactile" if key in config.tactile_features else "vision"
                for key in config.image_features
            },
            n_obs_steps=config.n_obs_steps,
            token_dim=config.obs_token_dim,
            num_layers=config.fusion_num_layers,
            num_heads=config.fusion_num_heads,
            num_keypoints=config.spatial_softmax_num_keypoints,
            use_group_norm=config.use_group_norm,
            pretrained_weights_path=config.pretrained_backbone_weights_path,
            crop_shape=config.crop_shape,
            crop_is_random=config.crop_is_random,
            dropout=config.dropout,
            tactile_min_size=config.tactile_min_size,
            center_trunk_gradients=config.center_trunk_gradients,
        )
        self.velocity = UDiT1d(
            action_dim,
            self.obs_encoder.output_dim,
            config.hidden_dim,
            config.num_heads,
            config.num_encoder_layers,
            config.mlp_ratio,
            config.dropout,
            config.actions_per_token,
        )
        self.ema_velocity = None
        if config.use_ema_targets:
            self.ema_velocity = copy.deepcopy(self.velocity).requires_grad_(False)
        self.codebook = GaussianCodebook(
            config.codebook_size, (config.horizon, action_dim), config.codebook_seed
        )
        self.objective = make_objective(config)

    @property
    def teacher(self) -> nn.Module:
        """The network of the consistency targets: the moving average of ``velocity`` when it is kept."""
        return self.velocity if self.ema_velocity is None else self.ema_velocity

    @torch.no_grad()
    def update_ema(self, decay: float) -> None:
        for ema, online in zip(self.ema_velocity.parameters(), self.velocity.parameters(), strict=True):
            ema.lerp_(online, 1.0 - decay)

    def generate(
        self, observations: dict[str, Tensor], num_steps: int, noise: Tensor | None = None, guidance=None
    ) -> Tensor:
        """Sample (B, horizon, action_dim) normalized actions in ``num_steps`` Euler steps; ``guidance`` wraps
        the sampler's velocity function (Real-Time Chunking)."""
        cond = self.obs_encoder(observations)
        batch_size = cond.shape[0]
        if noise is None:
            noise = self.codebook.sample(batch_size)
        expected = (batch_size, *self.codebook.sample_shape)
        if tuple(noise.shape) != expected:
            raise ValueError(f"noise: expected shape {expected}, got {tuple(noise.shape)}")
        velocity_fn = self.objective.sampling_velocity(self, cond)
        if guidance is not None:
            velocity_fn = guidance(velocity_fn)
        return euler_sample(velocity_fn, noise.to(cond.dtype), num_steps)

    def compute_losses(
        self,
        observations: dict[str, Tensor],
        actions: Tensor,
        training_step: int,
        action_is_pad: Tensor | None,
        generator: torch.Generator | None = None,
    ) -> tuple[dict[str, Tensor], dict[str, float]]:
        """The named training losses of the objective, and extra values to log. All noise is drawn from
        ``generator`` (a CPU generator) when one is given."""
        valid = None if action_is_pad is None else (~action_is_pad).to(actions.dtype)[..., None]
        cond = self.obs_encoder(observations)
        return self.objective.losses(self, cond, actions, valid, generator, training_step)


def _with_feature_dim(x: Tensor, shape: tuple[int, ...]) -> Tensor:
    """LeRobot's datasets return a feature of shape (1,) without that dimension: (B,) or (B, T)."""
    if shape == (1,) and (x.dim() == 1 or (x.dim() == 2 and x.shape[-1] != 1)):
        return x.unsqueeze(-1)
    return x


def msci_model_card(
    policy: MsciPolicy,
    dataset_repo_id: str | None,
    license: str | None,
    tags: list[str] | None,
    cfg=None,
    dataset_meta=None,
) -> str:
    """The README.md of a pushed msci policy."""
    from . import __version__

    config = policy.config
    repo_id = config.repo_id or "<user>/<policy>"
    all_tags = sorted(set(tags or []) | {"robotics", "lerobot", "msci", "lerobot_policy_msci"})
    n_params = sum(p.numel() for p in policy.parameters())
    keys = [
        "training_objective",
        "n_obs_steps",
        "horizon",
        "n_action_steps",
        "num_inference_steps",
        "consistency_schedule",
        "num_step_levels",
        "consistency_fraction",
        "consistency_loss_reduction",
        "ground_finest_teacher_step",
        "use_aga",
        "aga_c_init",
        "aga_n_start",
        "aga_keep_gradient_scale",
        "codebook_size",
        "hidden_dim",
        "num_encoder_layers",
        "actions_per_token",
        "use_ema_weights",
        "temporal_ensemble_coeff",
    ]
    summary = json.dumps({k: getattr(config, k) for k in keys}, indent=2)
    training = "Training details were not recorded."
    if cfg is not None:
        training = (
            f"- steps: {cfg.steps}\n- batch size: {cfg.batch_size}\n- seed: {cfg.seed}\n"
            f"- optimizer: {getattr(cfg.optimizer, 'type', None)}, lr {getattr(cfg.optimizer, 'lr', None)}"
        )
    dataset = f"`{dataset_repo_id}`" if dataset_repo_id else "unknown"
    if dataset_meta is not None:
        dataset += f" ({dataset_meta.total_episodes} episodes, {dataset_meta.total_frames} frames, {dataset_meta.fps} fps)"
    aga = (
        "off"
        if policy.aga is None
        else f"on, c = {float(policy.aga.c):.4f} after {int(policy.aga.step)} steps"
    )
    front_matter = "\n".join(
        [
            "---",
            "library_name: lerobot",
            "pipeline_tag: robotics",
            f"license: {license or 'apache-2.0'}",
            "tags:",
        ]
        + [f"- {t}" for t in all_tags]
        + ([f"datasets: {dataset_repo_id}"] if dataset_repo_id else [])
        + ["---"]
    )
    return f"""{front_matter}

# MSCI policy

An MSCI (Multi-Step Consistent Integration shortcut model) policy for LeRobot: a shortcut
flow-matching model that generates an action chunk in {config.num_inference_steps} step(s).

## Install the plugin first

This policy type is not built into LeRobot. Install the plugin (version {__version__} wrote this card)
in the same environment as LeRobot 0.6.x:

```bash
pip install lerobot_policy_msci
```

LeRobot then discovers the `msci` policy type by itself.

## Use

```bash
lerobot-eval --policy.path={repo_id} --env.type=<env> --eval.n_episodes=50
lerobot-rollout --policy.path={repo_id} --robot.type=<robot> ...
```

## Training

- dataset: {dataset}
- parameters: {n_params:,}
- AGA: {aga}
{training}

Evaluation numbers are not part of this card unless added by the author.

## Config (excerpt)

```json
{summary}
```
"""
