"""PushT: the planner expert's demos for LeRobot's built-in pusht env type, and lerobot-eval on it."""

import json
from functools import partial

import numpy as np
import pytest
from msci_bench.runs import BIN, run_cli
from msci_bench.tiny_policy import SMALL_NETWORK_ARGS

from lerobot_policy_msci.envs.record_demos import pusht_features, record_pusht


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    root = tmp_path_factory.mktemp("pusht") / "demos"
    return root, record_pusht(root, "local/msci_pusht", episodes=2, seed=0)


def test_planner_succeeds_on_fixed_seeds(demos):
    """Stated rate: the planner succeeds (coverage > 0.95) on seeds 0 and 1 (benchmarks/experts.py
    measures more episodes)."""
    _, summary = demos
    assert summary.kept == summary.attempted == 2, summary


def test_dataset_matches_the_pusht_env_type(demos):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root, summary = demos
    dataset = LeRobotDataset("local/msci_pusht", root=root)
    assert dataset.fps == 10 and dataset.meta.total_frames == summary.frames
    item = dataset[0]
    assert item["observation.image"].shape == (3, 96, 96)
    assert item["observation.state"].shape == (2,) and item["action"].shape == (2,)
    actions = np.stack([dataset[i]["action"].numpy() for i in range(0, len(dataset), 10)])
    assert actions.min() >= 0 and actions.max() <= 512  # targets in the arena's pixels


def test_pusht_features_for_the_state_variant():
    features = pusht_features("environment_state_agent_pos", (0, 0, 0))
    assert features["observation.environment_state"]["shape"] == (16,) and "observation.image" not in features
    with pytest.raises(ValueError, match="obs_type must be"):
        pusht_features("pixels", (96, 96, 3))


def test_expert_top_k_reaches_the_planner_and_is_validated(tmp_path, monkeypatch):
    """--expert-top-k is the planner's top_k (1: it always executes its best push); below 1 is refused."""
    from lerobot_policy_msci.envs import record_demos

    built, planner_class = [], record_demos.PushTPlannerExpert

    def planner(rng, **kwargs):
        built.append(kwargs)
        return planner_class(rng, **kwargs)

    monkeypatch.setattr(record_demos, "PushTPlannerExpert", planner)
    summary = record_demos.record_pusht(tmp_path / "top1", "local/top1", episodes=1, expert_top_k=1)
    assert built == [{"top_k": 1}] and summary.kept == 1, summary
    with pytest.raises(SystemExit):
        record_demos.main(["--task", "pusht", "--expert-top-k", "0", "--root", str(tmp_path / "zero")])
    assert not (tmp_path / "zero").exists()


def test_lerobot_eval_runs_a_trained_msci_on_pusht(demos, tmp_path):
    root, _ = demos
    run = partial(run_cli, cwd=tmp_path, env={"HF_LEROBOT_HOME": str(tmp_path / "home")}, timeout=600)

    run(
        [
            str(BIN / "lerobot-train"),
            "--dataset.repo_id=local/msci_pusht",
            f"--dataset.root={root}",
            "--policy.type=msci",
            "--policy.push_to_hub=false",
            "--policy.device=cpu",
            *SMALL_NETWORK_ARGS,
            "--steps=3",
            "--batch_size=4",
            "--save_freq=3",
            "--log_freq=1",
            "--num_workers=0",
            "--wandb.enable=false",
            f"--output_dir={tmp_path / 'train'}",
        ]
    )
    policy = tmp_path / "train" / "checkpoints" / "last" / "pretrained_model"
    # Async vector envs start forkserver workers that never import gym_pusht (LeRobot 0.6.1), so the
    # batched pusht eval runs synchronously.
    run(
        [
            str(BIN / "lerobot-eval"),
            f"--policy.path={policy}",
            "--env.type=pusht",
            "--env.episode_length=10",
            "--eval.n_episodes=2",
            "--eval.batch_size=2",
            "--eval.use_async_envs=false",
            "--policy.device=cpu",
            f"--output_dir={tmp_path / 'eval'}",
        ]
    )
    eval_info = json.loads((tmp_path / "eval" / "eval_info.json").read_text())
    assert eval_info["overall"]["n_episodes"] == 2
