"""LeRobot env types of the plugin's simulated tasks."""

from __future__ import annotations

from dataclasses import dataclass, field

from lerobot.configs import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_IMAGES, OBS_STATE

from . import KITCHEN_GYM_ID, TACTILE_PLACE_GYM_ID
from .kitchen import ACTION_MODES, DEFAULT_ACTION_MODE, SUBTASKS


@EnvConfig.register_subclass("msci_kitchen")
@dataclass
class MsciKitchenEnvConfig(EnvConfig):
    """Franka Kitchen with state observations: microwave, kettle, light switch and slide cabinet.

    ``lerobot-eval --env.type=msci_kitchen`` reports the success rate of ``num_subtasks`` subtasks (all
    four by default); each episode's return is its number of completed subtasks, from which
    ``kitchen_metrics`` gives Diffusion Policy's p1..p4.

    Args:
        episode_length: Steps per episode; a full four-subtask chain takes the expert about 350.
        start_noise_rad: Uniform noise on the arm's start joints (the env has none of its own).
        num_subtasks: Subtasks (any of the four) after which an episode succeeds and ends; 4 is Diffusion
            Policy's benchmark, fewer make a shorter task (its demos must be recorded with the same count).
        render_width, render_height: Size of the frames ``render()`` returns (lerobot-eval's videos).
        action_mode: ``joint_velocity`` (the env's own actions, Diffusion Policy's) or ``joint_position``
            (the servos' joint targets, as a position-controlled arm); the policy must have been trained on
            demos recorded with the same mode (``msci-record-demos --action-mode``).
    """

    task: str | None = "Kitchen-v0"
    fps: int = 12  # the env's control period is 0.08 s
    episode_length: int = 450
    start_noise_rad: float = 0.03
    num_subtasks: int = len(SUBTASKS)
    render_width: int = 224
    render_height: int = 224
    action_mode: str = DEFAULT_ACTION_MODE
    features: dict[str, PolicyFeature] = field(
        default_factory=lambda: {
            ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(9,)),
            "agent_pos": PolicyFeature(type=FeatureType.STATE, shape=(9,)),
            "environment_state": PolicyFeature(type=FeatureType.ENV, shape=(21,)),
        }
    )
    features_map: dict[str, str] = field(
        default_factory=lambda: {
            ACTION: ACTION,
            "agent_pos": OBS_STATE,
            "environment_state": OBS_ENV_STATE,
        }
    )

    def __post_init__(self):
        if self.episode_length < 1:
            raise ValueError(f"MsciKitchenEnvConfig.episode_length must be >= 1; got {self.episode_length}")
        if self.start_noise_rad < 0:
            raise ValueError(f"MsciKitchenEnvConfig.start_noise_rad must be >= 0; got {self.start_noise_rad}")
        if not 1 <= self.num_subtasks <= len(SUBTASKS):
            raise ValueError(
                f"MsciKitchenEnvConfig.num_subtasks must be in 1..{len(SUBTASKS)}; got {self.num_subtasks}"
            )
        if self.action_mode not in ACTION_MODES:
            raise ValueError(
                f"MsciKitchenEnvConfig.action_mode must be one of {ACTION_MODES}; got {self.action_mode!r}"
            )

    @property
    def package_name(self) -> str:
        return "lerobot_policy_msci.envs"

    @property
    def gym_id(self) -> str:
        return KITCHEN_GYM_ID

    @property
    def gym_kwargs(self) -> dict:
        return {
            "max_episode_steps": self.episode_length,
            "start_noise_rad": self.start_noise_rad,
            "num_subtasks": self.num_subtasks,
            "action_mode": self.action_mode,
            "render_width": self.render_width,
            "render_height": self.render_height,
        }


# The tactile place env's images (its `pixels` keys) and the policy features they arrive as.
TACTILE_PLACE_CAMERAS = ("front", "tactile_left", "tactile_right")
TACTILE_PLACE_FRONT_FEATURE = f"{OBS_IMAGES}.front"
TACTILE_PLACE_TACTILE_FEATURES = tuple(f"{OBS_IMAGES}.{name}" for name in TACTILE_PLACE_CAMERAS[1:])


@EnvConfig.register_subclass("msci_tactile_place")
@dataclass
class MsciTactilePlaceEnvConfig(EnvConfig):
    """Tactile pick-and-place: a two-finger gripper with 16 x 16 touch-grid pads puts a box on one of two
    targets; the box's size, mass and friction are hidden, and where it sits in the grasp shows best in
    the tactile images (see ``lerobot_policy_msci.envs.tactile_place``).

    The policy gets ``observation.state`` (hand x, y, z and finger opening), ``observation.images.front``
    and ``observation.images.tactile_left`` / ``..._right`` (16 x 16 force maps: |normal|, 2 shear).
    All three arrive from the env as uint8 H x W x 3 under ``pixels``, so LeRobot's
    ``preprocess_observation`` makes them float C x H x W in [0, 1], like a dataset's image features;
    msci sends the "tactile" keys to its tactile ResNet-18.

    Args:
        episode_length: Steps per episode (20 per second); the scripted expert needs about 50.
        observation_width, observation_height: Size of the front camera image the policy sees.
        render_width, render_height: Size of the frames ``render()`` returns (lerobot-eval's videos).
        success_tolerance: How far (m, along x and y) the box's centre may lie from a target's centre.
        tactile_full_scale_n: Force (N) on one taxel that maps to 255 in the normal channel, and to 0 and
            255 in the shear channels; larger forces are clipped. The expert's grasp puts about 0.1 N on
            a touched taxel.
    """

    task: str | None = "TactilePlace-v0"
    fps: int = 20  # the env's control period is 0.05 s
    episode_length: int = 200
    observation_width: int = 96
    observation_height: int = 96
    render_width: int = 256
    render_height: int = 256
    success_tolerance: float = 0.005
    tactile_full_scale_n: float = 0.3
    features: dict[str, PolicyFeature] = field(default_factory=dict)
    features_map: dict[str, str] = field(
        default_factory=lambda: {
            ACTION: ACTION,
            "agent_pos": OBS_STATE,
            **{f"pixels/{name}": f"{OBS_IMAGES}.{name}" for name in TACTILE_PLACE_CAMERAS},
        }
    )

    def __post_init__(self):
        if self.episode_length < 1:
            raise ValueError(
                f"MsciTactilePlaceEnvConfig.episode_length must be >= 1; got {self.episode_length}"
            )
        for name in ("observation_width", "observation_height", "render_width", "render_height"):
            if not 16 <= getattr(self, name) <= 512:
                raise ValueError(
                    f"MsciTactilePlaceEnvConfig.{name} must be in [16, 512] (the scene's offscreen "
                    f"buffer); got {getattr(self, name)}"
                )
        if self.success_tolerance <= 0:
            raise ValueError(
                f"MsciTactilePlaceEnvConfig.success_tolerance must be > 0; got {self.success_tolerance}"
            )
        if self.tactile_full_scale_n <= 0:
            raise ValueError(
                f"MsciTactilePlaceEnvConfig.tactile_full_scale_n must be > 0; got {self.tactile_full_scale_n}"
            )
        from .tactile_place import TAXELS

        self.features = {
            ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(4,)),
            "agent_pos": PolicyFeature(type=FeatureType.STATE, shape=(4,)),
            "pixels/front": PolicyFeature(
                type=FeatureType.VISUAL, shape=(self.observation_height, self.observation_width, 3)
            ),
            **{
                f"pixels/{name}": PolicyFeature(type=FeatureType.VISUAL, shape=(TAXELS, TAXELS, 3))
                for name in TACTILE_PLACE_CAMERAS[1:]
            },
        }

    @property
    def package_name(self) -> str:
        return "lerobot_policy_msci.envs"

    @property
    def gym_id(self) -> str:
        return TACTILE_PLACE_GYM_ID

    @property
    def gym_kwargs(self) -> dict:
        return {
            "max_episode_steps": self.episode_length,
            "observation_width": self.observation_width,
            "observation_height": self.observation_height,
            "render_width": self.render_width,
            "render_height": self.render_height,
            "success_tolerance": self.success_tolerance,
            "tactile_full_scale_n": self.tactile_full_scale_n,
        }
