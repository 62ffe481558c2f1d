"""Write a small LeRobotDataset offline, to try msci without downloading anything.

    python examples/make_toy_dataset.py outputs/toy_dataset
    lerobot-train --policy.type=msci --dataset.repo_id=local/msci_toy --dataset.root=outputs/toy_dataset \
        --policy.push_to_hub=false --steps=2000 --batch_size=32 --output_dir=outputs/train/msci_toy

The test suite uses the same function for its datasets.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

STATE_DIM = 4
ACTION_DIM = 2
IMAGE_SHAPE = (32, 32, 3)  # (H, W, C) as LeRobot stores images


def make_state_image_dataset(
    root: Path,
    repo_id: str = "local/msci_toy",
    episodes: int = 4,
    frames: int = 30,
    fps: int = 10,
    with_image: bool = True,
    seed: int = 0,
    state_dim: int = STATE_DIM,
    action_dim: int = ACTION_DIM,
    nan_state_frame: int | None = None,
):
    """A dataset with 'observation.state', optionally one camera, and 'action'.

    The action is a fixed function of the state plus a per-episode sign, so there is something to learn
    and the data is bimodal. ``nan_state_frame`` (an index into the dataset) makes that frame's state NaN,
    a corrupt recording.
    """
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    features = {
        "observation.state": {
            "dtype": "float32",
            "shape": (state_dim,),
            "names": [f"s{i}" for i in range(state_dim)],
        },
        "action": {"dtype": "float32", "shape": (action_dim,), "names": [f"a{i}" for i in range(action_dim)]},
    }
    if with_image:
        features["observation.images.cam"] = {
            "dtype": "image",
            "shape": IMAGE_SHAPE,
            "names": ["height", "width", "channels"],
        }
    dataset = LeRobotDataset.create(repo_id=repo_id, fps=fps, features=features, root=root, use_videos=False)
    rng = np.random.default_rng(seed)
    for episode in range(episodes):
        sign = 1.0 if episode % 2 == 0 else -1.0
        state = rng.normal(size=state_dim).astype(np.float32)
        for index in range(episode * frames, (episode + 1) * frames):
            action = np.resize(
                [sign * np.tanh(state[0]), state[1 % state_dim] - state[2 % state_dim]], action_dim
            ).astype(np.float32)
            frame = {"observation.state": state.copy(), "action": action, "task": "reach"}
            if index == nan_state_frame:
                frame["observation.state"][:] = np.nan
            if with_image:
                image = np.zeros(IMAGE_SHAPE, dtype=np.uint8)
                col = int((np.tanh(state[0]) + 1) * 15)
                image[:, col : col + 2, 0] = 255
                frame["observation.images.cam"] = image
            dataset.add_frame(frame)
            state = (state + 0.1 * np.resize(action, state_dim)).astype(np.float32)
        dataset.save_episode()
    dataset.finalize()
    return dataset


if __name__ == "__main__":
    parser = argparse.ArgumentParser(
        description="Write a toy LeRobotDataset (a state, one camera, an action)."
    )
    parser.add_argument("root", type=Path, help="folder to create (must not exist)")
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--frames", type=int, default=50)
    args = parser.parse_args()
    made = make_state_image_dataset(args.root, episodes=args.episodes, frames=args.frames)
    print(
        f"wrote {made.meta.total_episodes} episodes, {made.meta.total_frames} frames to {args.root} "
        f"(repo_id {made.repo_id})"
    )
