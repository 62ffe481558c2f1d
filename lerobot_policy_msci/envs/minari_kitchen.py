"""Convert a Minari Kitchen dataset (the paper's data: D4RL's human teleoperation demos, distributed as
``D4RL/kitchen/{complete,partial,mixed}-v2``) to a LeRobotDataset that fits ``--env.type=msci_kitchen``.

    msci-convert-minari --dataset-id D4RL/kitchen/complete-v2 --root outputs/d4rl_kitchen_complete

Downloads the dataset through Minari when it is not in ``MINARI_DATASETS_PATH`` yet (that needs
internet). Each Minari episode has one more observation than actions; frame t pairs observation t
with action t, split into the env type's state and environment-state features.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from .kitchen import TASK_DESCRIPTION, MsciKitchenEnv
from .record_demos import RecordingSummary, create_kitchen_dataset


def convert_minari_kitchen(
    dataset_id: str, root: Path, repo_id: str, download: bool = True
) -> RecordingSummary:
    import minari

    source = minari.load_dataset(dataset_id, download=download)
    dataset = create_kitchen_dataset(repo_id, root)
    frames = 0
    start = time.perf_counter()
    for episode in tqdm(
        source.iterate_episodes(), total=source.total_episodes, desc=dataset_id, unit="episode"
    ):
        observations = np.asarray(episode.observations["observation"])
        actions = np.asarray(episode.actions, dtype=np.float32)
        if observations.shape[1:] != (59,) or actions.shape[1:] != (9,):
            raise ValueError(
                f"{dataset_id} episode {episode.id}: expected 59-dim observations and 9-dim actions "
                f"(FrankaKitchen), got {observations.shape[1:]} and {actions.shape[1:]}"
            )
        for t in range(len(actions)):
            split = MsciKitchenEnv.split_observation(observations[t])
            dataset.add_frame(
                {
                    "observation.state": split["agent_pos"],
                    "observation.environment_state": split["environment_state"],
                    "action": actions[t],
                    "task": TASK_DESCRIPTION,
                }
            )
        dataset.save_episode()
        frames += len(actions)
    dataset.finalize()
    return RecordingSummary(source.total_episodes, source.total_episodes, frames, time.perf_counter() - start)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--dataset-id", default="D4RL/kitchen/complete-v2")
    parser.add_argument(
        "--root", type=Path, required=True, help="LeRobotDataset folder to create (must not exist)"
    )
    parser.add_argument("--repo-id", default=None, help="default local/<last part of the dataset id>")
    parser.add_argument("--no-download", action="store_true", help="use only datasets already on disk")
    args = parser.parse_args(argv)
    repo_id = args.repo_id or "local/" + args.dataset_id.replace("/", "_").lower()
    summary = convert_minari_kitchen(args.dataset_id, args.root, repo_id, download=not args.no_download)
    print(
        f"converted {summary.kept} episodes, {summary.frames} frames to {args.root} ({repo_id}) in {summary.seconds:.0f} s"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
