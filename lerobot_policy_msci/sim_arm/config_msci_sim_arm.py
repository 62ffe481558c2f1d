"""Configs of the simulated arm (a LeRobot Robot) and of its scripted leader (a LeRobot Teleoperator).

Both are registered when ``lerobot_policy_msci`` is imported, which LeRobot's plugin discovery does
for every CLI, so ``--robot.type=msci_sim_arm`` and ``--teleop.type=msci_scripted_leader`` work in
``lerobot-record``, ``lerobot-replay``, ``lerobot-teleoperate`` and ``lerobot-rollout``. LeRobot finds
the device classes by name: ``MsciSimArmConfig`` -> ``MsciSimArm`` in ``msci_sim_arm.py``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from lerobot.cameras.configs import CameraConfig
from lerobot.robots.config import RobotConfig
from lerobot.teleoperators.config import TeleoperatorConfig

from .scene import CAMERAS


@CameraConfig.register_subclass("msci_mujoco")
@dataclass
class MujocoCameraConfig(CameraConfig):
    """A camera of the simulated scene, rendered by MuJoCo. ``name`` is the camera in the scene
    ("front" or "wrist"); None means the key it is given under in ``cameras``."""

    name: str | None = None

    def __post_init__(self):
        for attr in ("fps", "width", "height"):
            if getattr(self, attr) is None or getattr(self, attr) <= 0:
                raise ValueError(
                    f"MujocoCameraConfig.{attr} must be a positive integer; got {getattr(self, attr)!r}"
                )
        if self.name is not None and self.name not in CAMERAS:
            raise ValueError(f"MujocoCameraConfig.name must be one of {list(CAMERAS)}; got {self.name!r}")


def _default_cameras() -> dict[str, CameraConfig]:
    return {"front": MujocoCameraConfig(fps=30, width=128, height=96)}


@RobotConfig.register_subclass("msci_sim_arm")
@dataclass
class MsciSimArmConfig(RobotConfig):
    """A MuJoCo arm with SO-101's joints (degrees; the gripper 0 = open to 100 = closed) and cameras.

    Args:
        cameras: name -> MujocoCameraConfig; each becomes an image observation of that name.
        max_relative_target: As on real LeRobot arms: the largest change of a joint target per action, in
            degrees (a float for all joints, or one per joint name); None for no limit.
        control_period_s: Simulated time per ``send_action`` (1 / the recording fps).
        seed: Seed of the cube's start position, which changes at every ``connect`` and reset.
        cube_range_m: Half-width of the square the cube starts in, around (0.25, 0) m.
        action_log_path: If set, every action the arm executes is appended to this file as a JSON line
            (to see afterwards what a policy or a replay did).
    """

    cameras: dict[str, CameraConfig] = field(default_factory=_default_cameras)
    max_relative_target: float | dict[str, float] | None = None
    control_period_s: float = 1.0 / 30.0
    seed: int = 0
    cube_range_m: float = 0.05
    action_log_path: str | None = None

    def __post_init__(self):
        super().__post_init__()
        for key, camera in self.cameras.items():
            if not isinstance(camera, MujocoCameraConfig):
                raise ValueError(
                    f"msci_sim_arm camera {key!r} must be of type msci_mujoco, got {camera.type!r}"
                )
            if (camera.name or key) not in CAMERAS:
                raise ValueError(
                    f"msci_sim_arm camera {key!r}: the scene has cameras {list(CAMERAS)}; "
                    f"set name= to one of them"
                )
        if self.control_period_s <= 0:
            raise ValueError(f"MsciSimArmConfig.control_period_s must be > 0; got {self.control_period_s}")
        if self.cube_range_m < 0:
            raise ValueError(f"MsciSimArmConfig.cube_range_m must be >= 0; got {self.cube_range_m}")


@TeleoperatorConfig.register_subclass("msci_scripted_leader")
@dataclass
class MsciScriptedLeaderConfig(TeleoperatorConfig):
    """A stand-in for a leader arm: it "moves" through seeded random reach-and-grasp waypoints.

    Args:
        seed: Seed of the waypoints.
        steps_per_waypoint: Actions between two waypoints (the leader moves smoothly between them).
    """

    seed: int = 0
    steps_per_waypoint: int = 20

    def __post_init__(self):
        if self.steps_per_waypoint < 1:
            raise ValueError(
                f"MsciScriptedLeaderConfig.steps_per_waypoint must be >= 1; got {self.steps_per_waypoint}"
            )
