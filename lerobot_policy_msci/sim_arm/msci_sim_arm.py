"""The simulated arm (a LeRobot ``Robot``) and its scripted leader (a LeRobot ``Teleoperator``).

With them the real-arm workflow, ``lerobot-record`` -> ``lerobot-replay`` -> ``lerobot-train`` ->
``lerobot-rollout``, runs on a machine without hardware; only ``--robot.type`` and ``--teleop.type``
differ from the SO-101 commands. MuJoCo is imported on ``connect``.
"""

from __future__ import annotations

import json
import math
from functools import cached_property
from typing import Any

import numpy as np
from lerobot.robots.robot import Robot
from lerobot.robots.utils import ensure_safe_goal_position
from lerobot.teleoperators.teleoperator import Teleoperator

from .config_msci_sim_arm import MsciScriptedLeaderConfig, MsciSimArmConfig
from .scene import GRIPPER_OPENING_M, HOME, JOINT_RANGES, JOINTS, SCENE_XML


def _motor_features() -> dict[str, type]:
    return {f"{joint}.pos": float for joint in JOINTS}


class MsciSimArm(Robot):
    config_class = MsciSimArmConfig
    name = "msci_sim_arm"

    def __init__(self, config: MsciSimArmConfig):
        super().__init__(config)
        self.config = config
        self.cameras = dict(config.cameras)  # LeRobot's record loop sizes its image writers from this
        self._model = None
        self._data = None
        self._renderers: dict[str, Any] = {}
        self._rng = np.random.default_rng(config.seed)

    @cached_property
    def observation_features(self) -> dict:
        return {**_motor_features(), **{key: (cam.height, cam.width, 3) for key, cam in self.cameras.items()}}

    @cached_property
    def action_features(self) -> dict:
        return _motor_features()

    @property
    def is_connected(self) -> bool:
        return self._model is not None

    @property
    def is_calibrated(self) -> bool:
        # A simulated arm reports calibrated positions by construction.
        return True

    def connect(self, calibrate: bool = True) -> None:
        if self.is_connected:
            raise RuntimeError(f"{self} is already connected")
        import mujoco

        self._model = mujoco.MjModel.from_xml_string(SCENE_XML)
        self._data = mujoco.MjData(self._model)
        for key, cam in self.cameras.items():
            self._renderers[key] = (mujoco.Renderer(self._model, cam.height, cam.width), cam.name or key)
        self.reset()

    def calibrate(self) -> None:
        """Nothing to calibrate in simulation."""

    def configure(self) -> None:
        """Nothing to configure in simulation."""

    def reset(self) -> None:
        """Arm at home, the cube at a new seeded position."""
        import mujoco

        mujoco.mj_resetData(self._model, self._data)
        self._write_joint_targets(HOME, set_state=True)
        cube = self._model.joint("cube").qposadr[0]
        dx, dy = self._rng.uniform(-self.config.cube_range_m, self.config.cube_range_m, size=2)
        self._data.qpos[cube : cube + 3] = (0.25 + dx, dy, 0.02)
        mujoco.mj_forward(self._model, self._data)

    def get_observation(self) -> dict[str, Any]:
        self._require_connection()
        obs = self._joint_positions()
        for key, (renderer, camera) in self._renderers.items():
            renderer.update_scene(self._data, camera=camera)
            obs[key] = renderer.render().copy()
        return obs

    def send_action(self, action: dict[str, Any]) -> dict[str, Any]:
        self._require_connection()
        expected = set(self.action_features)
        if set(action) != expected:
            raise ValueError(
                f"{self}: action keys must be {sorted(expected)}; missing {sorted(expected - set(action))}, "
                f"extra {sorted(set(action) - expected)}"
            )
        goal = {key.removesuffix(".pos"): float(value) for key, value in action.items()}
        if self.config.max_relative_target is not None:
            present = self._joint_positions()
            cap = self.config.max_relative_target
            if isinstance(cap, dict):
                cap = {f"{k.removesuffix('.pos')}.pos": v for k, v in cap.items()}
            safe = ensure_safe_goal_position({f"{j}.pos": (goal[j], present[f"{j}.pos"]) for j in goal}, cap)
            goal = {key.removesuffix(".pos"): value for key, value in safe.items()}
        goal = {j: float(np.clip(v, *JOINT_RANGES[j])) for j, v in goal.items()}
        self._write_joint_targets(goal)
        import mujoco

        for _ in range(max(1, round(self.config.control_period_s / self._model.opt.timestep))):
            mujoco.mj_step(self._model, self._data)
        sent = {f"{j}.pos": v for j, v in goal.items()}
        if self.config.action_log_path:
            with open(self.config.action_log_path, "a") as log:
                log.write(json.dumps(sent) + "\n")
        return sent

    def disconnect(self) -> None:
        self._require_connection()
        for renderer, _ in self._renderers.values():
            renderer.close()
        self._renderers = {}
        self._model = self._data = None

    def _require_connection(self) -> None:
        if not self.is_connected:
            raise RuntimeError(f"{self} is not connected; call connect() first")

    def _joint_positions(self) -> dict[str, float]:
        positions = {}
        for joint in JOINTS[:-1]:
            positions[f"{joint}.pos"] = math.degrees(
                float(self._data.qpos[self._model.joint(joint).qposadr[0]])
            )
        finger = float(self._data.qpos[self._model.joint("finger_left").qposadr[0]])
        positions["gripper.pos"] = 100.0 * finger / GRIPPER_OPENING_M
        return positions

    def _write_joint_targets(self, goal: dict[str, float], set_state: bool = False) -> None:
        for joint in JOINTS[:-1]:
            self._data.ctrl[self._model.actuator(joint).id] = math.radians(goal[joint])
            if set_state:
                self._data.qpos[self._model.joint(joint).qposadr[0]] = math.radians(goal[joint])
        finger = goal["gripper"] / 100.0 * GRIPPER_OPENING_M
        self._data.ctrl[self._model.actuator("gripper").id] = finger
        if set_state:
            for name in ("finger_left", "finger_right"):
                self._data.qpos[self._model.joint(name).qposadr[0]] = finger


class MsciScriptedLeader(Teleoperator):
    """Moves smoothly (cosine easing) through seeded random waypoints around a reach-and-grasp pose."""

    config_class = MsciScriptedLeaderConfig
    name = "msci_scripted_leader"

    def __init__(self, config: MsciScriptedLeaderConfig):
        super().__init__(config)
        self.config = config
        self._connected = False
        self._rng = np.random.default_rng(config.seed)
        self._step = 0
        self._previous = dict(HOME)
        self._next = dict(HOME)

    @cached_property
    def action_features(self) -> dict:
        return _motor_features()

    @cached_property
    def feedback_features(self) -> dict:
        return {}

    @property
    def is_connected(self) -> bool:
        return self._connected

    @property
    def is_calibrated(self) -> bool:
        return True

    def connect(self, calibrate: bool = True) -> None:
        self._connected = True

    def calibrate(self) -> None:
        """Nothing to calibrate."""

    def configure(self) -> None:
        """Nothing to configure."""

    def get_action(self) -> dict[str, float]:
        if not self._connected:
            raise RuntimeError(f"{self} is not connected; call connect() first")
        phase = self._step % self.config.steps_per_waypoint
        if phase == 0:
            self._previous, self._next = self._next, self._random_waypoint()
        self._step += 1
        blend = 0.5 - 0.5 * math.cos(math.pi * (phase + 1) / self.config.steps_per_waypoint)
        return {f"{j}.pos": (1 - blend) * self._previous[j] + blend * self._next[j] for j in JOINTS}

    def send_feedback(self, feedback: dict[str, Any]) -> None:
        """The scripted leader has no motors to drive."""

    def disconnect(self) -> None:
        self._connected = False

    def _random_waypoint(self) -> dict[str, float]:
        offsets = {
            "shoulder_pan": 30.0,
            "shoulder_lift": 25.0,
            "elbow_flex": 25.0,
            "wrist_flex": 25.0,
            "wrist_roll": 40.0,
        }
        waypoint = {j: HOME[j] + self._rng.uniform(-o, o) for j, o in offsets.items()}
        waypoint["gripper"] = float(self._rng.choice([0.0, 90.0]))
        return waypoint
