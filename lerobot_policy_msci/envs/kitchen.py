"""Franka Kitchen (gymnasium-robotics FrankaKitchen-v1) as a LeRobot env type, with state observations.

Every episode asks for the same four subtasks as Diffusion Policy's Kitchen benchmark: microwave,
kettle, light switch and slide cabinet, in any order. The env itself has no start randomisation, so
the robot's start joints get uniform noise, which makes demos and evaluation episodes differ.
``num_subtasks`` < 4 makes a shorter task: the episode succeeds and ends once that many of the four
(any of them) are done.

Observations (LeRobot names after `preprocess_observation`):
- ``agent_pos`` -> ``observation.state``: the 9 robot joint positions (7 arm, 2 fingers);
- ``environment_state`` -> ``observation.environment_state``: the 21 object joint positions.
These are the robot and object positions of the env's 59-dimensional observation (its velocities are
left out, as in Diffusion Policy's low-dimensional Kitchen setup).

Actions (``action_mode``):
- ``joint_velocity`` (the env's own, Diffusion Policy's): 9 values in [-1, 1]; the env's position servos
  then aim at ``q_obs + 2 * a * dt``, ``q_obs`` being the last observed (noisy) robot joints.
- ``joint_position``: the 9 servo targets themselves, as a position-controlled real arm is commanded. The
  env turns them into the velocity action that aims there, clipped to [-1, 1]: the same servos, speed limit
  and physics.

The reward of a step is the number of subtasks completed at that step, so an episode's return is its
number of completed subtasks; ``info["is_success"]`` is True once ``num_subtasks`` (all four by
default) are done. Diffusion Policy's metric p1..p4 (the fraction of episodes that complete at least
1..4 subtasks) follows from the per-episode returns that ``lerobot-eval`` writes (see
``kitchen_metrics``).
"""

from __future__ import annotations

from collections.abc import Sequence

import gymnasium as gym
import numpy as np

SUBTASKS = ("microwave", "kettle", "light switch", "slide cabinet")
TASK_DESCRIPTION = "open the microwave, move the kettle, turn on the light and open the slide cabinet"
ROBOT_QPOS = slice(0, 9)
OBJECT_QPOS = slice(18, 39)
ACTION_MODES = ("joint_velocity", "joint_position")
DEFAULT_ACTION_MODE = ACTION_MODES[0]  # what make demo and every benchmark record and command


def check_action_mode(action_mode: str) -> str:
    """``action_mode`` if it is one of ``ACTION_MODES``, else a ValueError."""
    if action_mode not in ACTION_MODES:
        raise ValueError(f"action_mode must be one of {ACTION_MODES}, got {action_mode!r}")
    return action_mode


def velocity_action(joint_target: np.ndarray, observed_joints: np.ndarray, dt: float) -> np.ndarray:
    """The env's velocity action whose servo target ``observed_joints + 2 * a * dt`` is ``joint_target``,
    clipped to the action range [-1, 1]."""
    return np.clip((joint_target - observed_joints) / (2.0 * dt), -1.0, 1.0)


def check_subtask_order(subtasks: Sequence[str], num_subtasks: int) -> list[str]:
    """``subtasks`` as a list if they are distinct names from ``SUBTASKS``, at least ``num_subtasks`` of them
    (an order for an expert to follow), else a ValueError."""
    unknown = [task for task in subtasks if task not in SUBTASKS]
    if unknown:
        raise ValueError(f"subtasks must be names from {SUBTASKS}, got {unknown}")
    if len(set(subtasks)) != len(subtasks):
        raise ValueError(f"subtasks must not repeat, got {list(subtasks)}")
    if len(subtasks) < num_subtasks:
        raise ValueError(
            f"subtasks must name at least num_subtasks={num_subtasks} subtasks, got {len(subtasks)}: "
            f"{list(subtasks)}"
        )
    return list(subtasks)


def check_num_subtasks(num_subtasks: int) -> int:
    """``num_subtasks`` if it is a valid count of subtasks per episode (1..4), else a ValueError."""
    if not 1 <= num_subtasks <= len(SUBTASKS):
        raise ValueError(f"num_subtasks must be in 1..{len(SUBTASKS)}, got {num_subtasks}")
    return num_subtasks


class MsciKitchenEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 12}
    # lerobot-eval asks every env for these (a failed call shuts down an async vector env's worker).
    task = "Kitchen-v0"
    task_description = TASK_DESCRIPTION

    def __init__(
        self,
        start_noise_rad: float = 0.03,
        render_width: int = 224,
        render_height: int = 224,
        render_mode: str = "rgb_array",
        num_subtasks: int = len(SUBTASKS),
        action_mode: str = DEFAULT_ACTION_MODE,
    ):
        """The episode length is the TimeLimit that ``gym.make("msci/Kitchen-v0", max_episode_steps=...)``
        puts around this env (450 by default)."""
        import gymnasium_robotics

        gym.register_envs(gymnasium_robotics)
        if start_noise_rad < 0:
            raise ValueError(f"start_noise_rad must be >= 0, got {start_noise_rad}")
        self.num_subtasks = check_num_subtasks(num_subtasks)
        self.action_mode = check_action_mode(action_mode)
        self.render_mode = render_mode
        self.start_noise_rad = start_noise_rad
        # The bare env, without its own TimeLimit: the one of this env's registration applies.
        self.kitchen = gym.make(
            "FrankaKitchen-v1",
            tasks_to_complete=list(SUBTASKS),
            render_mode=render_mode,
            width=render_width,
            height=render_height,
        ).unwrapped
        # Software (llvmpipe) rendering of this scene is slow; lerobot-eval renders 10 episodes to video.
        # Measured per 96x96 frame: 321 ms as shipped; 24 ms (31 ms at 224x224) with shadows off, the 4x
        # multisampled 2560x1920 offscreen buffer shrunk to the frame without multisampling, no reflections.
        model = self.kitchen.model
        model.light_castshadow[:] = 0
        model.vis.global_.offwidth, model.vis.global_.offheight = render_width, render_height
        model.vis.quality.offsamples = 0
        model.mat_reflectance[:] = 0
        self.observation_space = gym.spaces.Dict(
            {
                "agent_pos": gym.spaces.Box(
                    -np.inf, np.inf, (ROBOT_QPOS.stop - ROBOT_QPOS.start,), np.float32
                ),
                "environment_state": gym.spaces.Box(
                    -np.inf, np.inf, (OBJECT_QPOS.stop - OBJECT_QPOS.start,), np.float32
                ),
            }
        )
        if self.action_mode == "joint_position":
            joint_range = model.jnt_range[ROBOT_QPOS].astype(np.float32)
            self.action_space = gym.spaces.Box(joint_range[:, 0], joint_range[:, 1], dtype=np.float32)
        else:
            self.action_space = gym.spaces.Box(-1.0, 1.0, (9,), np.float32)
        self.completed: list[str] = []

    @staticmethod
    def split_observation(observation: np.ndarray) -> dict[str, np.ndarray]:
        """The env's 59-dim observation -> this env type's observation dict (also used by converters)."""
        return {
            "agent_pos": np.asarray(observation[ROBOT_QPOS], np.float32),
            "environment_state": np.asarray(observation[OBJECT_QPOS], np.float32),
        }

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        obs, info = self.kitchen.reset(seed=seed)
        if self.start_noise_rad > 0:
            obs = self._perturb_start()
        self.completed = []
        return self.split_observation(obs["observation"]), {"is_success": False, "n_completed": 0}

    def _perturb_start(self) -> dict:
        """Uniform noise on the 7 arm joints' start positions (the fingers keep their opening), at rest,
        with the position servos' targets moved along so that the arm holds the new pose."""
        import mujoco

        model, data = self.kitchen.model, self.kitchen.data
        low, high = model.jnt_range[:7, 0], model.jnt_range[:7, 1]
        noise = self.np_random.uniform(-self.start_noise_rad, self.start_noise_rad, size=7)
        data.qpos[:7] = np.clip(data.qpos[:7] + noise, low, high)
        data.qvel[:] = 0.0
        data.ctrl[:7] = data.qpos[:7]
        mujoco.mj_forward(model, data)
        # Refreshing the observation also refreshes the robot's cached joints, the base of its next target.
        return self.kitchen._get_obs(self.kitchen.robot_env._get_obs())

    def step(self, action: np.ndarray):
        action = np.asarray(action, dtype=np.float64)
        if self.action_mode == "joint_position":
            robot = self.kitchen.robot_env
            action = velocity_action(action, robot._last_robot_qpos, robot.dt)
        obs, _, terminated, truncated, info = self.kitchen.step(action)
        new = [task for task in info["step_task_completions"] if task not in self.completed]
        self.completed.extend(new)
        success = len(self.completed) >= self.num_subtasks
        info = {"is_success": success, "n_completed": len(self.completed), "completed": list(self.completed)}
        return (
            self.split_observation(obs["observation"]),
            float(len(new)),
            terminated or success,
            truncated,
            info,
        )

    def render(self):
        return self.kitchen.render()

    def close(self):
        self.kitchen.close()


def kitchen_metrics_from_eval_info(eval_info: dict, num_subtasks: int = len(SUBTASKS)) -> dict[str, float]:
    """p1..p<num_subtasks> from the ``eval_info.json`` that ``lerobot-eval --env.type=msci_kitchen`` writes:
    each episode's sum of rewards is its number of completed subtasks."""
    completed = [round(r) for task in eval_info["per_task"] for r in task["metrics"]["sum_rewards"]]
    return kitchen_metrics(completed, num_subtasks)


def main(argv: list[str] | None = None) -> int:
    """``msci-kitchen-metrics <eval_info.json>``: print Diffusion Policy's p1..p4 for a lerobot-eval run."""
    import argparse
    import json

    parser = argparse.ArgumentParser(description=main.__doc__)
    parser.add_argument(
        "eval_info", help="the eval_info.json of a lerobot-eval run on --env.type=msci_kitchen"
    )
    parser.add_argument(
        "--num-subtasks",
        type=int,
        default=len(SUBTASKS),
        help="the run's --env.num_subtasks: p1..p<this> are printed",
    )
    args = parser.parse_args(argv)
    with open(args.eval_info) as f:
        metrics = kitchen_metrics_from_eval_info(json.load(f), args.num_subtasks)
    print("  ".join(f"{k}={v:.3f}" for k, v in metrics.items()))
    return 0


def kitchen_metrics(
    completed_per_episode: Sequence[int], num_subtasks: int = len(SUBTASKS)
) -> dict[str, float]:
    """Diffusion Policy's p1..p4 (p1..p<num_subtasks> for a shorter task): the fraction of episodes that
    complete at least k subtasks."""
    counts = np.asarray(completed_per_episode)
    if counts.size == 0:
        raise ValueError("kitchen_metrics needs at least one episode")
    check_num_subtasks(num_subtasks)
    if counts.max() > num_subtasks:
        raise ValueError(
            f"an episode completed {counts.max()} subtasks, more than num_subtasks={num_subtasks}: "
            "pass the run's --env.num_subtasks"
        )
    return {f"p{k}": float((counts >= k).mean()) for k in range(1, num_subtasks + 1)}
