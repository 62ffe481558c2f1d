"""Configuration of the MSCI policy (Multi-Step Consistent Integration shortcut model)."""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

from lerobot.configs import FeatureType, NormalizationMode, PolicyFeature, PreTrainedConfig
from lerobot.optim import AdamWConfig
from lerobot.optim.schedulers import CosineAnnealingWithWarmupSchedulerConfig
from lerobot.policies.rtc.configuration_rtc import RTCConfig

from .aga import GRADIENT_MODES
from .meanflow import (
    DEFAULT_TIME_DISTRIBUTION as MEANFLOW_DEFAULT_TIME_DISTRIBUTION,
    TIME_DISTRIBUTIONS as MEANFLOW_TIME_DISTRIBUTIONS,
)
from .objectives import OBJECTIVE_BUILDERS
from .shortcut import CONSISTENCY_SCHEDULES
from .udit1d import check_udit1d_sizes

logger = logging.getLogger(__name__)

# "msci" is the method; the other two are the baselines it is compared with, on the same network.
TRAINING_OBJECTIVES = tuple(OBJECTIVE_BUILDERS)
CONSISTENCY_REDUCTIONS = ("sum", "mean")


@PreTrainedConfig.register_subclass("msci")
@dataclass
class MsciConfig(PreTrainedConfig):
    """Configuration class for MsciPolicy.

    MSCI is a shortcut flow-matching action model conditioned on the step size d. It is trained with
    a flow-matching loss (d = 0) plus a multi-step consistency loss whose targets are k small Euler
    steps of the model itself along one trajectory. The paper combines the two with Adaptive Gradient
    Allocation (AGA) and sums L_MC over its k − 1 step sizes; by default the losses are summed and L_MC is
    averaged over the step sizes instead (why: docs/findings.md). `use_aga=True,
    consistency_loss_reduction="sum"` is the paper's exact training. It samples an action chunk in
    `num_inference_steps` steps, 1 by default.

    Inputs: "observation.state" and/or "observation.environment_state", and any number of
    "observation.images.*" cameras. Output: "action".

    Args:
        n_obs_steps: Number of observation steps the policy sees (the current one and the ones before).
        horizon: Length of the generated action chunk, counted from the first observation step.
        n_action_steps: Actions of each chunk that are executed before a new chunk is generated. Must be
            <= horizon - n_obs_steps + 1.
        drop_n_last_frames: Frames at the end of each episode that are not used as training samples, to
            avoid chunks made mostly of padding (as Diffusion Policy does). Demos that stop the moment the
            task succeeds (a scripted expert's) need 0: their last frames are the ones that complete it.
        normalization_mapping: Normalization mode per feature type. Actions are scaled to [-1, 1] so that
            they live at the scale of the Gaussian prior.
        min_state_range: Smallest max - min that MIN_MAX normalization of "observation.state" and
            "observation.environment_state" divides by. A dimension the demos hardly move (an object no demo
            touches, whose recorded values are sensor noise) is widened about its centre to this range, so
            that its noise is not stretched over [-1, 1], where it tells every frame apart and the network
            can fit it instead of the task. In the features' own units (rad, m); 0 keeps the dataset's
            ranges. Diffusion Policy's normalizer leaves dimensions of range below 1e-4 unscaled.

        vision_backbone: Image backbone. Only "resnet18" (torchvision), as in the paper.
        pretrained_backbone_weights_path: Optional local path to a torchvision ResNet-18 state dict
            (for example resnet18-f37072fd.pth). None means random initialisation; nothing is downloaded.
        use_group_norm: Replace the ResNet's BatchNorm with GroupNorm (16 channels per group). Must be
            False when loading pretrained weights.
        crop_shape: Optional (H, W) crop applied to every camera image (not to tactile ones) before the
            ResNet; random while training when `crop_is_random`, centred at inference.
        crop_is_random: See `crop_shape`.
        spatial_softmax_num_keypoints: Keypoints extracted from each ResNet feature map.
        tactile_feature_keys: Image features that are tactile images (GelSight frames, simulated force
            maps); they get their own ResNet-18, separate from the cameras'. None means every image key
            whose name contains "tactile". `crop_shape` applies to the cameras only.
        excluded_observation_features: Observation features of the dataset and env that this policy does
            not use, for example the tactile images to train a vision-only policy on a vision+tactile
            dataset. They are removed from `input_features` and ignored at inference; any other extra
            observation feature at inference is still an error.
        tactile_min_size: Tactile images whose shorter side is below this (a 3x16x16 force map) are
            upsampled bilinearly to it before their ResNet-18, which divides the size by 32; larger ones
            (GelSight frames) are used as they are.
        center_trunk_gradients: While training, remove the batch mean from the gradient that reaches the
            ResNet-18 trunks (every modality; the forward pass is unchanged). Without it, early training
            can make a trunk map every image to the same features, from which it rarely recovers; see
            docs/findings.md. Needs batches of more than one observation.
        obs_token_dim: Width of the observation tokens and of the fusion transformer.
        fusion_num_layers: Layers of the transformer that fuses state and image tokens.
        fusion_num_heads: Attention heads of the fusion transformer.

        hidden_dim: Width of UDiT1d.
        num_heads: Attention heads of UDiT1d. hidden_dim / num_heads must be even (RoPE).
        num_encoder_layers: DiT blocks in each half of the U; the network has 2 * this + 1 blocks.
        mlp_ratio: MLP width of each DiT block, as a multiple of hidden_dim.
        actions_per_token: Consecutive actions of the chunk that share one UDiT1d token; the horizon must
            be a multiple of it. 1 (one token per action) as in the paper; p tokens fewer per chunk make the
            velocity network cheaper per sample.
        dropout: Dropout in UDiT1d and in the fusion transformer.

        training_objective: What the velocity network is trained on. "msci" (the method: flow matching
            plus the multi-step consistency loss), "flow_matching" (plain flow matching on the whole
            batch, sampled with d = 0 at every Euler step; the no-consistency baseline) or "meanflow"
            (MeanFlow's JVP-based average-velocity objective on the same network, with codebook noise;
            the concurrent one-step baseline). The baselines need use_aga=False (they have one loss);
            "meanflow" does not support do_mask_loss_for_padding.
        meanflow_adaptive_weight_power: MeanFlow's adaptive loss weight: each sample's squared error e is
            weighted by sg(1/(e + 1e-3)^p). MeanFlow uses p = 1; p = 0 is plain MSE.
        meanflow_time_distribution: The distribution MeanFlow's two times (t and the step's end t + d) are
            drawn from: "uniform" (the alternative in MeanFlow's ablation), which draws the long steps that
            one-step sampling asks for far more often, or "logit_normal" (lognorm(-0.4, 1.0), MeanFlow's
            choice).
        num_step_levels: Step sizes for the consistency targets are d = 2^-i for i up to this number
            (7 means d down to 1/128, as in the Shortcut model).
        consistency_fraction: Fraction of each batch that is used for the multi-step consistency loss;
            the rest gets the flow-matching loss. The paper uses 1/4 to 1/8; 1/8 is the Shortcut reference
            code's default (bootstrap_every = 8).
        consistency_schedule: Step count k of the consistency targets over training; one of
            "8", "4", "8-2", "4-2", "random", "4-8-2" (the paper's ablation), or "2" (Shortcut's target).
            The default "4-8-2" has the best average in the paper.
        consistency_schedule_steps: Number of training steps over which a multi-phase schedule is split
            into equal phases; after it the last phase continues. Set it to your `--steps`.
        consistency_loss_reduction: How L_MC combines its k − 1 terms (step sizes j·d, j = 2..k): "sum", as
            in the paper's equation, or "mean" (the default), which keeps the loss's weight independent of k
            (with "sum", the k = 8 phase weighs it 7x against L_FM).
        ground_finest_teacher_step: Ask the consistency teacher for the flow-matching velocity (d = 0)
            where it would be asked for the finest step size 2^-num_step_levels, which no loss trains
            (the Shortcut model's reference code does the same: its finest level is its flow-matching
            level). False conditions the teacher on that untrained step size, as the paper's
            Algorithm 1 reads literally.
        use_ema_weights: Keep an exponential moving average of the weights (encoder and velocity network),
            updated after every optimizer step, and generate actions with it at inference (lerobot-eval,
            lerobot-rollout, lerobot-train's periodic evaluation). It is saved in model.safetensors. As in
            Diffusion Policy, not in the MSCI paper.
        ema_weights_power: Warm-up power of the average's decay, 1 − (1 + step)^-power (Diffusion Policy's
            0.75).
        ema_weights_max_decay: Cap of that decay (Diffusion Policy's 0.9999).
        use_ema_targets: Compute the consistency targets with an exponential moving average of the
            velocity network instead of the online one. The paper uses the model itself (False).
        ema_decay: Decay of that moving average.

        use_aga: Combine the two losses' gradients with AGA, as the paper does. False (the default) sums
            the losses: one backward pass a step instead of one per loss. The Shortcut baseline uses False
            with the "2"-step targets of `consistency_schedule`.
        weight_losses_by_batch_share: With use_aga False, weigh each loss by the share of the batch it is
            computed on, (1 − f)·L_FM + f·L_MC for f the consistency share, so that every sample counts the
            same, as in the Shortcut reference code's one MSE over the whole batch. The plain sum (False)
            gives each of the few consistency samples the weight of (1 − f)/f flow samples. Must be False
            with use_aga True (AGA sets the weights).
        aga_c_init: Initial c, in (0, 1]. The paper's ablation finds 1.0 best.
        aga_gamma: γ of c_new = c·exp(γ(v2/v1 − 1)). Not given in the paper.
        aga_beta: β of the moving average c = βc + (1 − β)c_new, in [0, 1). Not given in the paper.
        aga_n_start: Steps of PCGrad before the closed-form allocation starts.
        aga_keep_gradient_scale: Rescale the closed-form update α1·g1 + α2·g2 to the norm of ½(g1 + g2),
            keeping its direction: when |g_FM| ≫ |g_MC| the closed form shrinks the update to about the
            smaller gradient's size. False follows the paper.
        aga_gradient_mode: How the AGA direction reaches lerobot-train's `backward`: "surrogate" (a loss
            Σ p·g whose gradient is the AGA direction; two backward passes per step in total) or
            "reweighted_loss" (α1·L_FM + α2·L_MC, which needs a third backward pass).

        codebook_size: Size of the Gaussian codebook prior that noise for the consistency targets and
            for inference is drawn from. 0 means plain Gaussian noise.
        codebook_seed: Seed of the codebook. The codebook itself is saved with the weights.
        num_inference_steps: Euler steps at inference, each conditioned on d = 1/N (on d = 0 for the
            "flow_matching" objective). 1 is one-step (1 NFE).
        temporal_ensemble_coeff: ACT's temporal ensembling (LeRobot's ACTTemporalEnsembler): a new chunk
            at every control step, and each executed action the mean of every chunk's prediction for that
            step, weighted exp(-coeff·i) with i = 0 the oldest (ACT uses 0.01). Needs n_action_steps = 1.
            None executes n_action_steps actions of each chunk.
        rtc_config: Real-Time Chunking (LeRobot's RTCConfig), set by `lerobot-rollout --inference.type=rtc`:
            each chunk is generated while the previous one is still executing, with its first actions guided
            toward the previous chunk's left-over ones. None (the default) generates chunks as they are.
            Needs n_obs_steps = 1: the RTC thread sees observations at its own rate, not once per control step.

        do_mask_loss_for_padding: Leave copy-padded actions past the episode end out of the losses.
        on_nonfinite_batch: What a training batch with NaN or inf (or non-finite losses) does: "raise" stops
            training with the feature named; "skip" returns a zero loss and leaves the AGA state and step
            counter untouched (LeRobot still steps the optimizer, so AdamW's momentum moves the weights).

        optimizer_lr: Peak learning rate of AdamW (the paper's 1e-4).
        optimizer_lr_backbone: Peak learning rate of the ResNet-18 trunks (vision and tactile), as ACT's
            option of the same name, so that the rest of the network can learn faster than the image
            trunks; None gives them optimizer_lr. Only used with lerobot-train's policy training preset
            (the default), which builds the optimizer from `get_optim_params`.
        optimizer_betas, optimizer_eps, optimizer_weight_decay: The other AdamW settings.
        optimizer_grad_clip_norm: lerobot-train clips the gradient's total norm to this.
        scheduler_warmup_steps: Linear warm-up steps of the cosine learning-rate schedule; it scales every
            parameter group's learning rate alike.
    """

    # Inputs / output structure.
    n_obs_steps: int = 2
    horizon: int = 16
    n_action_steps: int = 8
    drop_n_last_frames: int = 7  # horizon - n_action_steps - n_obs_steps + 1

    normalization_mapping: dict[str, NormalizationMode] = field(
        default_factory=lambda: {
            "VISUAL": NormalizationMode.MEAN_STD,
            "STATE": NormalizationMode.MIN_MAX,
            "ENV": NormalizationMode.MIN_MAX,
            "ACTION": NormalizationMode.MIN_MAX,
        }
    )
    min_state_range: float = 0.0

    # Observation encoders.
    vision_backbone: str = "resnet18"
    pretrained_backbone_weights_path: str | None = None
    use_group_norm: bool = True
    crop_shape: tuple[int, int] | None = None
    crop_is_random: bool = True
    spatial_softmax_num_keypoints: int = 32
    tactile_feature_keys: list[str] | None = None
    tactile_min_size: int = 64
    center_trunk_gradients: bool = True
    excluded_observation_features: list[str] = field(default_factory=list)
    obs_token_dim: int = 256
    fusion_num_layers: int = 2
    fusion_num_heads: int = 4

    # UDiT1d.
    hidden_dim: int = 256
    num_heads: int = 8
    num_encoder_layers: int = 2
    mlp_ratio: float = 4.0
    dropout: float = 0.0
    actions_per_token: int = 1

    # Shortcut schedule and multi-step consistency.
    training_objective: str = "msci"
    meanflow_adaptive_weight_power: float = 1.0
    meanflow_time_distribution: str = MEANFLOW_DEFAULT_TIME_DISTRIBUTION
    num_step_levels: int = 7
    consistency_fraction: float = 0.125
    consistency_schedule: str = "4-8-2"
    consistency_schedule_steps: int = 100_000
    consistency_loss_reduction: str = "mean"
    ground_finest_teacher_step: bool = True
    use_ema_weights: bool = False
    ema_weights_power: float = 0.75
    ema_weights_max_decay: float = 0.9999
    use_ema_targets: bool = False
    ema_decay: float = 0.999

    # Adaptive Gradient Allocation.
    use_aga: bool = False
    weight_losses_by_batch_share: bool = False
    aga_c_init: float = 1.0
    aga_gamma: float = 0.5
    aga_beta: float = 0.9
    aga_n_start: int = 500
    aga_keep_gradient_scale: bool = False
    aga_gradient_mode: str = "surrogate"

    # Codebook prior and inference.
    codebook_size: int = 1024
    codebook_seed: int = 0
    num_inference_steps: int = 1
    temporal_ensemble_coeff: float | None = None
    rtc_config: RTCConfig | None = None

    # Loss.
    do_mask_loss_for_padding: bool = False
    on_nonfinite_batch: str = "raise"

    # Training presets: AdamW at the paper's learning rate, cosine with warm-up.
    optimizer_lr: float = 1e-4
    optimizer_lr_backbone: float | None = None
    optimizer_betas: tuple[float, float] = (0.95, 0.999)
    optimizer_eps: float = 1e-8
    optimizer_weight_decay: float = 1e-6
    optimizer_grad_clip_norm: float = 10.0
    scheduler_warmup_steps: int = 500

    def __post_init__(self):
        super().__post_init__()
        _require(self.n_obs_steps >= 1, "n_obs_steps", ">= 1", self.n_obs_steps)
        _require(self.horizon >= 1, "horizon", ">= 1", self.horizon)
        _require(
            1 <= self.n_action_steps <= self.horizon - self.n_obs_steps + 1,
            "n_action_steps",
            f"in [1, horizon - n_obs_steps + 1] = [1, {self.horizon - self.n_obs_steps + 1}]",
            self.n_action_steps,
        )
        _require(self.min_state_range >= 0.0, "min_state_range", ">= 0", self.min_state_range)
        _require(self.drop_n_last_frames >= 0, "drop_n_last_frames", ">= 0", self.drop_n_last_frames)
        _require(self.vision_backbone == "resnet18", "vision_backbone", '"resnet18"', self.vision_backbone)
        _require(
            not (self.use_group_norm and self.pretrained_backbone_weights_path),
            "use_group_norm",
            "False when pretrained_backbone_weights_path is set (the weights were trained with BatchNorm)",
            self.use_group_norm,
        )
        if self.crop_shape is not None:
            _require(
                len(self.crop_shape) == 2 and all(int(s) > 0 for s in self.crop_shape),
                "crop_shape",
                "a pair of positive integers (H, W) or None",
                self.crop_shape,
            )
        _require(self.tactile_min_size >= 0, "tactile_min_size", ">= 0", self.tactile_min_size)
        for name in (
            "spatial_softmax_num_keypoints",
            "obs_token_dim",
            "fusion_num_layers",
            "fusion_num_heads",
            "hidden_dim",
            "num_heads",
            "num_encoder_layers",
        ):
            _require(getattr(self, name) >= 1, name, ">= 1", getattr(self, name))
        _require(
            self.obs_token_dim % self.fusion_num_heads == 0,
            "obs_token_dim",
            f"divisible by fusion_num_heads={self.fusion_num_heads}",
            self.obs_token_dim,
        )
        _require_valid(check_udit1d_sizes, self.hidden_dim, self.num_heads, self.actions_per_token)
        _require(self.mlp_ratio > 0, "mlp_ratio", "> 0", self.mlp_ratio)
        _require(
            self.horizon % self.actions_per_token == 0,
            "actions_per_token",
            f"a divisor of horizon={self.horizon}",
            self.actions_per_token,
        )
        _require(0.0 <= self.dropout < 1.0, "dropout", "in [0, 1)", self.dropout)

        _require(
            self.training_objective in TRAINING_OBJECTIVES,
            "training_objective",
            f"one of {list(TRAINING_OBJECTIVES)}",
            self.training_objective,
        )
        _require(
            self.training_objective == "msci" or not self.use_aga,
            "use_aga",
            f"False with training_objective={self.training_objective!r} (AGA combines two losses; it has one)",
            self.use_aga,
        )
        _require(
            not self.weight_losses_by_batch_share or (self.training_objective == "msci" and not self.use_aga),
            "weight_losses_by_batch_share",
            f"False with use_aga=True or a one-loss training_objective (got use_aga={self.use_aga}, "
            f"training_objective={self.training_objective!r})",
            self.weight_losses_by_batch_share,
        )
        _require(
            self.training_objective != "meanflow" or not self.do_mask_loss_for_padding,
            "do_mask_loss_for_padding",
            "False with training_objective='meanflow'",
            self.do_mask_loss_for_padding,
        )
        _require(
            self.meanflow_adaptive_weight_power >= 0.0,
            "meanflow_adaptive_weight_power",
            ">= 0",
            self.meanflow_adaptive_weight_power,
        )
        _require(
            self.meanflow_time_distribution in MEANFLOW_TIME_DISTRIBUTIONS,
            "meanflow_time_distribution",
            f"one of {list(MEANFLOW_TIME_DISTRIBUTIONS)}",
            self.meanflow_time_distribution,
        )
        _require(
            self.consistency_schedule in CONSISTENCY_SCHEDULES,
            "consistency_schedule",
            f"one of {list(CONSISTENCY_SCHEDULES)}",
            self.consistency_schedule,
        )
        max_k = max(CONSISTENCY_SCHEDULES[self.consistency_schedule])
        min_levels = (max_k - 1).bit_length()
        _require(
            self.num_step_levels >= min_levels,
            "num_step_levels",
            f">= {min_levels} so that {max_k} steps of the smallest size fit in [0, 1]",
            self.num_step_levels,
        )
        _require(
            self.consistency_loss_reduction in CONSISTENCY_REDUCTIONS,
            "consistency_loss_reduction",
            f"one of {list(CONSISTENCY_REDUCTIONS)}",
            self.consistency_loss_reduction,
        )
        _require(
            0.0 < self.consistency_fraction < 1.0,
            "consistency_fraction",
            "in (0, 1) (the paper uses 1/8 to 1/4)",
            self.consistency_fraction,
        )
        _require(
            self.consistency_schedule_steps >= 1,
            "consistency_schedule_steps",
            ">= 1",
            self.consistency_schedule_steps,
        )
        _require(0.0 < self.ema_decay < 1.0, "ema_decay", "in (0, 1)", self.ema_decay)
        _require(self.ema_weights_power > 0.0, "ema_weights_power", "> 0", self.ema_weights_power)
        _require(
            0.0 <= self.ema_weights_max_decay < 1.0,
            "ema_weights_max_decay",
            "in [0, 1)",
            self.ema_weights_max_decay,
        )

        _require(0.0 < self.aga_c_init <= 1.0, "aga_c_init", "in (0, 1]", self.aga_c_init)
        _require(self.aga_gamma >= 0.0, "aga_gamma", ">= 0", self.aga_gamma)
        _require(0.0 <= self.aga_beta < 1.0, "aga_beta", "in [0, 1)", self.aga_beta)
        _require(self.aga_n_start >= 0, "aga_n_start", ">= 0", self.aga_n_start)
        _require(
            self.aga_gradient_mode in GRADIENT_MODES,
            "aga_gradient_mode",
            f"one of {list(GRADIENT_MODES)}",
            self.aga_gradient_mode,
        )

        _require(
            self.codebook_size >= 0, "codebook_size", ">= 0 (0 disables the codebook)", self.codebook_size
        )
        _require(self.num_inference_steps >= 1, "num_inference_steps", ">= 1", self.num_inference_steps)
        _require(
            self.temporal_ensemble_coeff is None or self.n_action_steps == 1,
            "n_action_steps",
            f"1 with temporal_ensemble_coeff={self.temporal_ensemble_coeff} (a new chunk every step)",
            self.n_action_steps,
        )
        if self.rtc_config is not None and self.rtc_config.enabled:
            self.check_rtc_compatible()
        _require(
            self.on_nonfinite_batch in ("raise", "skip"),
            "on_nonfinite_batch",
            'one of ["raise", "skip"]',
            self.on_nonfinite_batch,
        )

        _require(self.optimizer_lr > 0.0, "optimizer_lr", "> 0", self.optimizer_lr)
        _require(
            self.optimizer_lr_backbone is None or self.optimizer_lr_backbone > 0.0,
            "optimizer_lr_backbone",
            "> 0, or None for optimizer_lr",
            self.optimizer_lr_backbone,
        )
        _require(
            self.optimizer_grad_clip_norm > 0.0,
            "optimizer_grad_clip_norm",
            "> 0",
            self.optimizer_grad_clip_norm,
        )
        _require(
            self.scheduler_warmup_steps >= 0, "scheduler_warmup_steps", ">= 0", self.scheduler_warmup_steps
        )

    def check_rtc_compatible(self) -> None:
        """Real-Time Chunking's requirements; checked again when lerobot-rollout enables RTC on a loaded policy."""
        _require(
            self.n_obs_steps == 1,
            "n_obs_steps",
            "1 for Real-Time Chunking (its thread sees observations at its own rate, so a history of "
            "several frames would not be one control step apart); train with --policy.n_obs_steps=1 or use "
            "--inference.type=sync",
            self.n_obs_steps,
        )
        _require(
            self.temporal_ensemble_coeff is None,
            "temporal_ensemble_coeff",
            "None with Real-Time Chunking (RTC blends the chunks itself)",
            self.temporal_ensemble_coeff,
        )
        if self.rtc_config is not None:
            # LeRobot's engine pads the left-over to execution_horizon actions, which must fit in one chunk.
            _require(
                self.rtc_config.execution_horizon <= self.horizon,
                "rtc_config.execution_horizon",
                f"at most horizon={self.horizon} (the actions of one chunk); set --inference.rtc.execution_horizon",
                self.rtc_config.execution_horizon,
            )

    def get_optimizer_preset(self) -> AdamWConfig:
        return AdamWConfig(
            lr=self.optimizer_lr,
            betas=self.optimizer_betas,
            eps=self.optimizer_eps,
            weight_decay=self.optimizer_weight_decay,
            grad_clip_norm=self.optimizer_grad_clip_norm,
        )

    def get_scheduler_preset(self) -> CosineAnnealingWithWarmupSchedulerConfig:
        return CosineAnnealingWithWarmupSchedulerConfig(num_warmup_steps=self.scheduler_warmup_steps)

    def validate_features(self) -> None:
        for key in self.excluded_observation_features:
            if not key.startswith("observation."):
                raise ValueError(f"excluded_observation_features: {key!r} is not an observation feature key")
            self.input_features.pop(key, None)
        if self.action_feature is None:
            raise ValueError(
                f"msci needs an 'action' output feature; got output features {list(self.output_features)}"
            )
        if len(self.action_feature.shape) != 1:
            raise ValueError(f"action: expected a 1-D action vector, got shape {self.action_feature.shape}")
        empty = [
            (key, tuple(ft.shape))
            for key, ft in {**self.input_features, **self.output_features}.items()
            if 0 in tuple(ft.shape)
        ]
        if empty:
            raise ValueError(
                f"{empty[0][0]}: expected a feature with at least one element, got shape {empty[0][1]}"
            )
        if not self.state_features and not self.image_features:
            raise ValueError(
                "msci needs at least one state ('observation.state' or 'observation.environment_state') or image "
                f"input; got input features {list(self.input_features)}"
            )
        unknown = sorted(set(self.tactile_feature_keys or []) - set(self.image_features))
        if unknown:
            raise ValueError(
                f"tactile_feature_keys {unknown} are not image input features; the image features "
                f"are {sorted(self.image_features)}"
            )
        for key, ft in self.image_features.items():
            if len(ft.shape) != 3:
                raise ValueError(f"{key}: expected an image feature of shape (C, H, W), got {ft.shape}")
            crop_too_big = self.crop_shape is not None and (
                self.crop_shape[0] > ft.shape[1] or self.crop_shape[1] > ft.shape[2]
            )
            if key not in self.tactile_features and crop_too_big:
                raise ValueError(f"crop_shape {tuple(self.crop_shape)} must fit in {key} of shape {ft.shape}")

    @property
    def tactile_features(self) -> dict[str, PolicyFeature]:
        """The image features that are tactile (see ``tactile_feature_keys``)."""
        if self.tactile_feature_keys is None:
            return {key: ft for key, ft in self.image_features.items() if "tactile" in key}
        return {key: self.image_features[key] for key in self.tactile_feature_keys}

    @property
    def state_features(self) -> dict[str, PolicyFeature]:
        """The state-like inputs (robot state and environment state), each encoded by its own MLP."""
        return {
            key: ft
            for key, ft in (self.input_features or {}).items()
            if ft.type in (FeatureType.STATE, FeatureType.ENV)
        }

    @property
    def observation_delta_indices(self) -> list | None:
        # None for one observation step: LeRobot then reads each sample's own frame instead of querying a
        # window per feature, which halves the data loader's time per sample on state datasets.
        return None if self.n_obs_steps == 1 else list(range(1 - self.n_obs_steps, 1))

    @property
    def action_delta_indices(self) -> list:
        return list(range(1 - self.n_obs_steps, 1 - self.n_obs_steps + self.horizon))

    @property
    def reward_delta_indices(self) -> None:
        return None


def _require(ok: bool, name: str, allowed: str, got) -> None:
    if not ok:
        _refuse(f"MsciConfig.{name} must be {allowed}; got {got!r}")


def _require_valid(check, *args) -> None:
    """Apply a network module's own check of its sizes, so that the rule lives in one place."""
    try:
        check(*args)
    except ValueError as error:
        problem = str(error)
    else:
        return
    _refuse(f"MsciConfig.{problem}")  # the check names the field first


def _refuse(message: str) -> None:
    # lerobot-train's parser (draccus) replaces this error with "Couldn't instantiate class MsciConfig"; the
    # log line is how the field reaches the user.
    logger.error(message)
    raise ValueError(message)
