"""LeRobot env types of the plugin's simulated tasks."""

from __future__ import annotations

from dataclasses import dataclass, field

from lerobot.configs import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_STATE

from . import KITCHEN_GYM_ID


@EnvConfig.register_subclass("msci_kitchen")
@dataclass
class MsciKitchenEnvConfig(EnvConfig):
    """Franka Kitchen with state observations: microwave, kettle, light switch and slide cabinet.

    ``lerobot-eval --env.type=msci_kitchen`` reports the success rate of all four subtasks; each
    episode's return is its number of completed subtasks, from which ``kitchen_metrics`` gives
    Diffusion Policy's p1..p4.

    Args:
        episode_length: Steps per episode; a full four-subtask chain takes the expert about 350.
        start_noise_rad: Uniform noise on the arm's start joints (the env has none of its own).
        render_width, render_height: Size of the frames ``render()`` returns (lerobot-eval's videos).
    """

    task: str | None = "Kitchen-v0"
    fps: int = 12  # the env's control period is 0.08 s
    episode_length: int = 450
    start_noise_rad: float = 0.03
    render_width: int = 224
    render_height: int = 224
    features: dict[str, PolicyFeature] = field(default_factory=lambda: {
        ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(9,)),
        "agent_pos": PolicyFeature(type=FeatureType.STATE, shape=(9,)),
        "environment_state": PolicyFeature(type=FeatureType.ENV, shape=(21,)),
    })
    features_map: dict[str, str] = field(default_factory=lambda: {
        ACTION: ACTION, "agent_pos": OBS_STATE, "environment_state": OBS_ENV_STATE,
    })

    def __post_init__(self):
        if self.episode_length < 1:
            raise ValueError(f"MsciKitchenEnvConfig.episode_length must be >= 1; got {self.episode_length}")
        if self.start_noise_rad < 0:
            raise ValueError(f"MsciKitchenEnvConfig.start_noise_rad must be >= 0; got {self.start_noise_rad}")

    @property
    def package_name(self) -> str:
        return "lerobot_policy_msci.envs"

    @property
    def gym_id(self) -> str:
        return KITCHEN_GYM_ID

    @property
    def gym_kwargs(self) -> dict:
        return {"max_episode_steps": self.episode_length, "start_noise_rad": self.start_noise_rad,
                "render_width": self.render_width, "render_height": self.render_height}
