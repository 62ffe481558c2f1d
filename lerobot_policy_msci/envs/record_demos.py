"""Record scripted-expert demonstrations of a simulated task as a LeRobotDataset (v3).

    msci-record-demos --task kitchen --episodes 50 --root outputs/kitchen_demos

Runs the expert for N episodes from seeds seed..seed+N-1, keeps the successful ones, and writes a
dataset whose features are what the task's env type gives the policy at evaluation time, so that
``lerobot-train --dataset.root=<root>`` then ``lerobot-eval --env.type=<env type>`` fit together.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from .kitchen import SUBTASKS, TASK_DESCRIPTION


@dataclass
class RecordingSummary:
    attempted: int
    kept: int
    frames: int
    seconds: float

    @property
    def expert_success_rate(self) -> float:
        return self.kept / self.attempted if self.attempted else 0.0

    def __str__(self) -> str:
        return (f"expert success {self.kept}/{self.attempted} = {self.expert_success_rate:.0%}; kept {self.kept} "
                f"episodes, {self.frames} frames; {self.seconds:.0f} s")


KITCHEN_FEATURES = {
    "observation.state": {"dtype": "float32", "shape": (9,), "names": [f"robot_joint_{i}" for i in range(9)]},
    "observation.environment_state": {"dtype": "float32", "shape": (21,),
                                      "names": [f"object_joint_{i}" for i in range(21)]},
    "action": {"dtype": "float32", "shape": (9,), "names": [f"joint_velocity_{i}" for i in range(9)]},
}


def run_kitchen_expert(env, seed: int, rng: np.random.Generator) -> tuple[list[dict], dict]:
    """One expert episode with a subtask order drawn from ``rng``; returns its frames and the final info
    (``is_success``, ``completed``) with the ``order`` added."""
    from .kitchen_expert import KitchenIKExpert

    obs, _ = env.reset(seed=seed)
    order = [str(task) for task in rng.permutation(SUBTASKS)]
    expert = KitchenIKExpert(order)
    frames = []
    while True:
        action = expert.act(env.unwrapped.kitchen).astype(np.float32)
        frames.append({"observation.state": obs["agent_pos"].copy(),
                       "observation.environment_state": obs["environment_state"].copy(), "action": action})
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            return frames, {**info, "order": order}


def record_kitchen(root: Path, repo_id: str, episodes: int, seed: int = 0, episode_length: int = 450,
                   start_noise_rad: float = 0.03) -> RecordingSummary:
    import gymnasium as gym

    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from . import KITCHEN_GYM_ID

    env = gym.make(KITCHEN_GYM_ID, max_episode_steps=episode_length, start_noise_rad=start_noise_rad)
    dataset = LeRobotDataset.create(repo_id=repo_id, fps=12, features=KITCHEN_FEATURES, root=root,
                                    robot_type="franka_kitchen", use_videos=False)
    rng = np.random.default_rng(seed)
    kept = frames_written = 0
    start = time.perf_counter()
    with tqdm(range(seed, seed + episodes), desc="kitchen expert", unit="episode") as bar:
        for episode_seed in bar:
            frames, info = run_kitchen_expert(env, episode_seed, rng)
            if info["is_success"]:
                for frame in frames:
                    dataset.add_frame({**frame, "task": TASK_DESCRIPTION})
                dataset.save_episode()
                kept += 1
                frames_written += len(frames)
            bar.set_postfix(kept=kept)
    dataset.finalize()
    env.close()
    return RecordingSummary(episodes, kept, frames_written, time.perf_counter() - start)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", choices=["kitchen"], default="kitchen")
    parser.add_argument("--episodes", type=int, default=50, help="expert episodes to run (failed ones are dropped)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the first episode")
    parser.add_argument("--root", type=Path, required=True, help="dataset folder to create (must not exist)")
    parser.add_argument("--repo-id", default=None, help="dataset repo id (default local/msci_<task>)")
    parser.add_argument("--episode-length", type=int, default=450)
    parser.add_argument("--start-noise-rad", type=float, default=0.03)
    args = parser.parse_args(argv)
    if args.episodes < 1:
        parser.error(f"--episodes must be >= 1, got {args.episodes}")
    summary = record_kitchen(args.root, args.repo_id or f"local/msci_{args.task}", args.episodes, args.seed,
                             args.episode_length, args.start_noise_rad)
    print(summary)
    return 0 if summary.kept else 1


if __name__ == "__main__":
    raise SystemExit(main())
