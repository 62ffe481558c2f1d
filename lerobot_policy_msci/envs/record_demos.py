"""Record scripted-expert demonstrations of a simulated task as a LeRobotDataset (v3).

    msci-record-demos --task kitchen --episodes 50 --root outputs/kitchen_demos
    msci-record-demos --task pusht --episodes 100 --root outputs/pusht_demos      # LeRobot's pusht env type
    msci-record-demos --task tactile_place --episodes 100 --root outputs/tactile_demos

Runs the expert for N episodes from seeds seed..seed+N-1, keeps the successful ones, and writes a
dataset whose features are what the task's env type gives the policy at evaluation time, so that
``lerobot-train --dataset.root=<root>`` then ``lerobot-eval --env.type=<env type>`` fit together.
"""

from __future__ import annotations

import argparse
import functools
import time
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from .kitchen import (
    ACTION_MODES,
    DEFAULT_ACTION_MODE,
    SUBTASKS,
    TASK_DESCRIPTION,
    check_action_mode,
    check_subtask_order,
)
from .pusht_expert import PUSHT_TOP_K, PushTPlannerExpert


@dataclass
class RecordingSummary:
    attempted: int
    kept: int
    frames: int
    seconds: float
    # Kitchen: how many kept demos completed each subtask (what a one-subtask policy sees of each mode).
    kept_per_subtask: dict[str, int] = field(default_factory=dict)

    @property
    def expert_success_rate(self) -> float:
        return self.kept / self.attempted if self.attempted else 0.0

    def __str__(self) -> str:
        return (
            f"expert success {self.kept}/{self.attempted} = {self.expert_success_rate:.0%}; kept {self.kept} "
            f"episodes, {self.frames} frames; {self.seconds:.0f} s"
            + "".join(f"; {task}: {n}" for task, n in self.kept_per_subtask.items())
        )


KITCHEN_OBSERVATION_FEATURES = {
    "observation.state": {"dtype": "float32", "shape": (9,), "names": [f"robot_joint_{i}" for i in range(9)]},
    "observation.environment_state": {
        "dtype": "float32",
        "shape": (21,),
        "names": [f"object_joint_{i}" for i in range(21)],
    },
}


def kitchen_features(action_mode: str = DEFAULT_ACTION_MODE) -> dict:
    """The dataset features of Franka Kitchen demos whose actions are in ``action_mode``."""
    check_action_mode(action_mode)
    action = {"dtype": "float32", "shape": (9,), "names": [f"{action_mode}_{i}" for i in range(9)]}
    return {**KITCHEN_OBSERVATION_FEATURES, "action": action}


def create_kitchen_dataset(repo_id: str, root: Path | str | None, action_mode: str = DEFAULT_ACTION_MODE):
    """An empty LeRobotDataset of Franka Kitchen's features (12 fps, state only)."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    return LeRobotDataset.create(
        repo_id=repo_id,
        fps=12,
        features=kitchen_features(action_mode),
        root=root,
        robot_type="franka_kitchen",
        use_videos=False,
    )


def run_kitchen_expert(
    env,
    seed: int,
    rng: np.random.Generator,
    action_noise: float = 0.0,
    subtasks: Sequence[str] | None = None,
) -> tuple[list[dict], dict]:
    """One expert episode doing the env's ``num_subtasks`` subtasks: the first of ``subtasks`` in that
    order, or (``subtasks`` None) an order drawn from ``rng``. Returns its frames and the final info
    (``is_success``, ``completed``) with the ``order`` added. With ``action_noise`` > 0 the env executes
    the expert's action plus Gaussian noise of that standard deviation (in the env's action units: rad for
    ``joint_position``) while the frame keeps the expert's own action (DART, Laskey et al. 2017): the demos
    then show the expert correcting from states off its own path. The actions are in the env's
    ``action_mode``."""
    from .kitchen_expert import KitchenIKExpert

    obs, _ = env.reset(seed=seed)
    num_subtasks = env.unwrapped.num_subtasks
    if subtasks is None:
        order = [str(task) for task in rng.permutation(SUBTASKS)[:num_subtasks]]
    else:
        order = check_subtask_order(subtasks, num_subtasks)[:num_subtasks]
    expert = KitchenIKExpert(order)
    # Its own generator, so that the noise leaves the subtask orders of later episodes as they were.
    noise_rng = np.random.default_rng([seed, 1])
    low, high = env.action_space.low, env.action_space.high
    frames = []
    while True:
        kitchen = env.unwrapped.kitchen
        command = expert.joint_target if env.unwrapped.action_mode == "joint_position" else expert.act
        action = command(kitchen).astype(np.float32)
        frames.append(
            {
                "observation.state": obs["agent_pos"].copy(),
                "observation.environment_state": obs["environment_state"].copy(),
                "action": action,
            }
        )
        executed = action
        if action_noise > 0:
            executed = np.clip(action + noise_rng.normal(0.0, action_noise, action.shape), low, high)
        obs, _, terminated, truncated, info = env.step(executed.astype(np.float32))
        if terminated or truncated:
            return frames, {**info, "order": order}


def record_kitchen(
    root: Path,
    repo_id: str,
    episodes: int,
    seed: int = 0,
    episode_length: int = 450,
    start_noise_rad: float = 0.03,
    num_subtasks: int = len(SUBTASKS),
    action_noise: float = 0.0,
    action_mode: str = DEFAULT_ACTION_MODE,
    subtasks: Sequence[str] | None = None,
) -> RecordingSummary:
    """Kitchen demos; ``subtasks`` fixes the expert's order (see ``run_kitchen_expert``)."""
    if action_noise < 0:
        raise ValueError(f"action_noise must be >= 0, got {action_noise}")
    if subtasks is not None:
        check_subtask_order(subtasks, num_subtasks)
    import gymnasium as gym

    from . import KITCHEN_GYM_ID

    env = gym.make(
        KITCHEN_GYM_ID,
        max_episode_steps=episode_length,
        start_noise_rad=start_noise_rad,
        num_subtasks=num_subtasks,
        action_mode=action_mode,
    )
    dataset = create_kitchen_dataset(repo_id, root, action_mode)
    run_expert = functools.partial(run_kitchen_expert, action_noise=action_noise, subtasks=subtasks)
    return _record_successes(env, dataset, run_expert, episodes, seed, TASK_DESCRIPTION, "kitchen expert")


def _record_successes(
    env, dataset, run_expert, episodes: int, seed: int, task: str, desc: str
) -> RecordingSummary:
    """Run ``run_expert(env, seed, rng)`` from seeds seed..seed+episodes-1 and save the successful
    episodes to ``dataset``, which is finalized; the env is closed."""
    rng = np.random.default_rng(seed)
    kept = frames_written = 0
    kept_per_subtask = Counter()
    start = time.perf_counter()
    with tqdm(range(seed, seed + episodes), desc=desc, unit="episode") as bar:
        for episode_seed in bar:
            frames, info = run_expert(env, episode_seed, rng)
            if info["is_success"]:
                for frame in frames:
                    dataset.add_frame({**frame, "task": task})
                dataset.save_episode()
                kept += 1
                frames_written += len(frames)
                kept_per_subtask.update(info.get("completed", ()))
            bar.set_postfix(kept=kept)
    dataset.finalize()
    env.close()
    per_subtask = dict(sorted(kept_per_subtask.items()))
    return RecordingSummary(episodes, kept, frames_written, time.perf_counter() - start, per_subtask)


PUSHT_TASK = "push the T-shaped block onto the target"


def pusht_features(obs_type: str, image_shape: tuple[int, int, int]) -> dict:
    """The dataset features that LeRobot's ``pusht`` env type gives a policy for ``obs_type``."""
    features = {
        "observation.state": {"dtype": "float32", "shape": (2,), "names": ["x", "y"]},
        "action": {"dtype": "float32", "shape": (2,), "names": ["x", "y"]},
    }
    if obs_type == "pixels_agent_pos":
        features["observation.image"] = {
            "dtype": "image",
            "shape": image_shape,
            "names": ["height", "width", "channels"],
        }
    elif obs_type == "environment_state_agent_pos":
        features["observation.environment_state"] = {
            "dtype": "float32",
            "shape": (16,),
            "names": [f"keypoint_{i // 2}_{'xy'[i % 2]}" for i in range(16)],
        }
    else:
        raise ValueError(
            f"obs_type must be pixels_agent_pos or environment_state_agent_pos, got {obs_type!r}"
        )
    return features


def run_pusht_expert(
    env, seed: int, rng: np.random.Generator, top_k: int = PUSHT_TOP_K
) -> tuple[list[dict], dict]:
    """One planner episode (``top_k``: the best pushes it picks among at random); returns its frames (LeRobot
    feature names) and the final info with the episode's ``max_coverage`` added."""
    obs, _ = env.reset(seed=seed)
    expert = PushTPlannerExpert(rng, top_k=top_k)
    frames, max_coverage = [], 0.0
    while True:
        action = expert.act(env)
        frame = {"observation.state": np.asarray(obs["agent_pos"], np.float32), "action": action}
        if "pixels" in obs:
            frame["observation.image"] = obs["pixels"].copy()
        if "environment_state" in obs:
            frame["observation.environment_state"] = np.asarray(obs["environment_state"], np.float32)
        frames.append(frame)
        obs, _, terminated, truncated, info = env.step(action)
        max_coverage = max(max_coverage, float(info["coverage"]))
        if terminated or truncated:
            return frames, {**info, "max_coverage": max_coverage}


def record_pusht(
    root: Path,
    repo_id: str,
    episodes: int,
    seed: int = 0,
    obs_type: str = "pixels_agent_pos",
    episode_length: int = 300,
    expert_top_k: int = PUSHT_TOP_K,
) -> RecordingSummary:
    """Demos for LeRobot's built-in ``pusht`` env type, made exactly as ``lerobot-eval`` makes that env; the
    planner picks among its ``expert_top_k`` best pushes."""
    import gym_pusht  # noqa: F401  (registers gym_pusht/PushT-v0)
    import gymnasium as gym
    from lerobot.datasets.lerobot_dataset import LeRobotDataset
    from lerobot.envs.configs import PushtEnv

    cfg = PushtEnv(obs_type=obs_type, episode_length=episode_length)
    env = gym.make(cfg.gym_id, disable_env_checker=cfg.disable_env_checker, **cfg.gym_kwargs)
    first, _ = env.reset(seed=seed)
    image_shape = tuple(first["pixels"].shape) if "pixels" in first else (0, 0, 0)
    dataset = LeRobotDataset.create(
        repo_id=repo_id,
        fps=cfg.fps,
        features=pusht_features(obs_type, image_shape),
        root=root,
        robot_type="pusht",
        use_videos=False,
    )
    run_expert = functools.partial(run_pusht_expert, top_k=expert_top_k)
    return _record_successes(env, dataset, run_expert, episodes, seed, PUSHT_TASK, "pusht planner")


TACTILE_STATE_NAMES = ["x", "y", "z", "opening"]


def tactile_place_features(cfg) -> dict:
    """The dataset features that an ``MsciTactilePlaceEnvConfig`` gives a policy: its env features under
    their LeRobot names (images as uint8 H x W x 3 frames)."""
    features = {}
    for key, feature in cfg.features.items():
        if key.startswith("pixels/"):
            features[cfg.features_map[key]] = {
                "dtype": "image",
                "shape": feature.shape,
                "names": ["height", "width", "channels"],
            }
        else:
            features[cfg.features_map[key]] = {
                "dtype": "float32",
                "shape": feature.shape,
                "names": TACTILE_STATE_NAMES,
            }
    return features


def run_tactile_place_expert(
    env, seed: int, rng: np.random.Generator, senses_in_hand_offset: bool = True
) -> tuple[list[dict], dict]:
    """One waypoint-expert episode; returns its frames (LeRobot feature names) and the final info with the
    expert's ``target_side`` and ``grasp_offset`` added. ``senses_in_hand_offset``: see
    ``TactilePlaceExpert``."""
    from .tactile_place_expert import TactilePlaceExpert

    obs, _ = env.reset(seed=seed)
    expert = TactilePlaceExpert(rng, senses_in_hand_offset=senses_in_hand_offset)
    frames = []
    while True:
        action = expert.act(env)
        frames.append(
            {
                "observation.state": obs["agent_pos"].copy(),
                "action": action,
                **{f"observation.images.{name}": image for name, image in obs["pixels"].items()},
            }
        )
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            return frames, {**info, "target_side": expert.target_side, "grasp_offset": expert.grasp_offset}


def record_tactile_place(
    root: Path,
    repo_id: str,
    episodes: int,
    seed: int = 0,
    episode_length: int = 200,
    observation_size: int = 96,
) -> RecordingSummary:
    """Demos for the ``msci_tactile_place`` env type, made exactly as ``lerobot-eval`` makes that env."""
    import gymnasium as gym
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from .configs import MsciTactilePlaceEnvConfig
    from .tactile_place import TASK_DESCRIPTION as TACTILE_TASK

    cfg = MsciTactilePlaceEnvConfig(
        episode_length=episode_length, observation_width=observation_size, observation_height=observation_size
    )
    env = gym.make(cfg.gym_id, disable_env_checker=cfg.disable_env_checker, **cfg.gym_kwargs)
    dataset = LeRobotDataset.create(
        repo_id=repo_id,
        fps=cfg.fps,
        features=tactile_place_features(cfg),
        root=root,
        robot_type="msci_tactile_gripper",
        use_videos=False,
    )
    return _record_successes(
        env, dataset, run_tactile_place_expert, episodes, seed, TACTILE_TASK, "tactile place expert"
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--task", choices=["kitchen", "pusht", "tactile_place"], default="kitchen")
    parser.add_argument(
        "--episodes", type=int, default=50, help="expert episodes to run (failed ones are dropped)"
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of the first episode")
    parser.add_argument("--root", type=Path, required=True, help="dataset folder to create (must not exist)")
    parser.add_argument("--repo-id", default=None, help="dataset repo id (default local/msci_<task>)")
    parser.add_argument(
        "--episode-length",
        type=int,
        default=None,
        help="default 450 (kitchen), 300 (pusht), 200 (tactile_place)",
    )
    parser.add_argument("--start-noise-rad", type=float, default=0.03, help="kitchen only")
    parser.add_argument(
        "--action-noise",
        type=float,
        default=0.0,
        help="kitchen only: standard deviation of Gaussian noise added to the executed expert actions, "
        "the recorded actions staying the expert's (DART); 0 records the expert as it is",
    )
    parser.add_argument(
        "--action-mode",
        choices=ACTION_MODES,
        default=DEFAULT_ACTION_MODE,
        help="kitchen only: the actions recorded and executed (evaluate with the same --env.action_mode)",
    )
    parser.add_argument(
        "--num-subtasks",
        type=int,
        default=len(SUBTASKS),
        help="kitchen only: subtasks per episode, any of the four (evaluate with the same "
        "--env.num_subtasks)",
    )
    parser.add_argument(
        "--subtasks",
        nargs="+",
        choices=SUBTASKS,
        default=None,
        help="kitchen only: the subtasks the expert does, in this order (the first --num-subtasks of them), "
        "e.g. --subtasks 'slide cabinet'; default: a random order of the four per episode",
    )
    parser.add_argument(
        "--obs-type",
        default="pixels_agent_pos",
        choices=["pixels_agent_pos", "environment_state_agent_pos"],
        help="pusht only",
    )
    parser.add_argument(
        "--expert-top-k",
        type=int,
        default=PUSHT_TOP_K,
        help="pusht only: the planner picks at random among its best this many pushes (1: always the best)",
    )
    parser.add_argument(
        "--observation-size",
        type=int,
        default=96,
        help="tactile_place only: width and height of the front camera image",
    )
    args = parser.parse_args(argv)
    if args.episodes < 1:
        parser.error(f"--episodes must be >= 1, got {args.episodes}")
    if args.expert_top_k < 1:
        parser.error(f"--expert-top-k must be >= 1, got {args.expert_top_k}")
    repo_id = args.repo_id or f"local/msci_{args.task}"
    if args.task == "kitchen":
        summary = record_kitchen(
            args.root,
            repo_id,
            args.episodes,
            args.seed,
            args.episode_length or 450,
            args.start_noise_rad,
            args.num_subtasks,
            args.action_noise,
            args.action_mode,
            args.subtasks,
        )
    elif args.task == "pusht":
        summary = record_pusht(
            args.root,
            repo_id,
            args.episodes,
            args.seed,
            args.obs_type,
            args.episode_length or 300,
            args.expert_top_k,
        )
    else:
        summary = record_tactile_place(
            args.root, repo_id, args.episodes, args.seed, args.episode_length or 200, args.observation_size
        )
    print(summary)
    return 0 if summary.kept else 1


if __name__ == "__main__":
    raise SystemExit(main())
