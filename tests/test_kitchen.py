"""The Franka Kitchen env type, its scripted expert, the demo recorder and lerobot-eval on it."""

import json
from functools import partial
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from lerobot.envs.configs import EnvConfig
from msci_bench.runs import BIN, run_cli
from msci_bench.tiny_policy import SMALL_NETWORK_ARGS

from lerobot_policy_msci.envs import KITCHEN_GYM_ID
from lerobot_policy_msci.envs.configs import MsciKitchenEnvConfig
from lerobot_policy_msci.envs.kitchen import MsciKitchenEnv, kitchen_metrics, kitchen_metrics_from_eval_info
from lerobot_policy_msci.envs.record_demos import kitchen_features, record_kitchen


@pytest.fixture(scope="module")
def env():
    env = gym.make(KITCHEN_GYM_ID, max_episode_steps=450)
    yield env
    env.close()


def test_observation_mapping(env):
    obs, info = env.reset(seed=0)
    assert set(obs) == {"agent_pos", "environment_state"}
    assert obs["agent_pos"].shape == (9,) and obs["environment_state"].shape == (21,)
    assert obs["agent_pos"].dtype == np.float32
    raw = env.unwrapped.kitchen._get_obs(env.unwrapped.kitchen.robot_env._get_obs())["observation"]
    split = MsciKitchenEnv.split_observation(raw)
    np.testing.assert_allclose(split["agent_pos"], raw[0:9].astype(np.float32))
    np.testing.assert_allclose(split["environment_state"], raw[18:39].astype(np.float32))
    assert info == {"is_success": False, "n_completed": 0}


def test_start_noise_makes_episodes_differ(env):
    a, _ = env.reset(seed=1)
    b, _ = env.reset(seed=2)
    c, _ = env.reset(seed=1)
    assert np.abs(a["agent_pos"][:7] - b["agent_pos"][:7]).max() > 1e-3
    # Up to the env's own observation noise (1% of the joint range), the same seed gives the same start.
    assert np.abs(a["agent_pos"][:7] - c["agent_pos"][:7]).max() < 0.05


def test_render_returns_a_frame(env):
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (224, 224, 3) and frame.dtype == np.uint8 and frame.std() > 1


def test_env_config_matches_the_dataset_features():
    features = kitchen_features()
    cfg = EnvConfig.get_choice_class("msci_kitchen")()
    assert isinstance(cfg, MsciKitchenEnvConfig) and cfg.gym_id == KITCHEN_GYM_ID
    assert cfg.features["agent_pos"].shape == features["observation.state"]["shape"]
    assert cfg.features["environment_state"].shape == features["observation.environment_state"]["shape"]
    assert cfg.features["action"].shape == features["action"]["shape"]
    assert cfg.features_map == {
        "action": "action",
        "agent_pos": "observation.state",
        "environment_state": "observation.environment_state",
    }
    with pytest.raises(ValueError, match="episode_length must be >= 1"):
        MsciKitchenEnvConfig(episode_length=0)
    assert cfg.num_subtasks == 4 and cfg.gym_kwargs["num_subtasks"] == 4
    for bad in (0, 5):
        with pytest.raises(ValueError, match=f"num_subtasks must be in 1..4; got {bad}"):
            MsciKitchenEnvConfig(num_subtasks=bad)
    assert cfg.gym_kwargs["action_mode"] == "joint_velocity"
    assert MsciKitchenEnvConfig(action_mode="joint_position").gym_kwargs["action_mode"] == "joint_position"
    with pytest.raises(ValueError, match="action_mode must be one of .*; got 'torque'"):
        MsciKitchenEnvConfig(action_mode="torque")
    with pytest.raises(ValueError, match="action_mode must be one of .*, got 'torque'"):
        kitchen_features("torque")
    assert kitchen_features("joint_position")["action"]["names"][0] == "joint_position_0"


def test_joint_position_mode_replays_the_expert_exactly():
    """The expert's joint targets, sent in joint_position mode, drive the env exactly as its velocity actions
    do in joint_velocity mode: the same states, step by step, and the same success."""
    from lerobot_policy_msci.envs.record_demos import run_kitchen_expert

    episodes = {}
    for mode in ("joint_velocity", "joint_position"):
        env = gym.make(KITCHEN_GYM_ID, max_episode_steps=200, num_subtasks=1, action_mode=mode)
        episodes[mode] = run_kitchen_expert(env, seed=3, rng=np.random.default_rng(3))
        if mode == "joint_position":
            low, high = env.action_space.low, env.action_space.high
        env.close()
    (velocity, velocity_info), (position, position_info) = episodes.values()
    assert velocity_info["is_success"] and position_info["is_success"]
    assert len(velocity) == len(position)
    states = [np.stack([f["observation.state"] for f in frames]) for frames in (velocity, position)]
    np.testing.assert_allclose(states[0], states[1], atol=1e-5)
    targets = np.stack([f["action"] for f in position])
    assert (targets >= low - 1e-6).all() and (targets <= high + 1e-6).all()
    assert np.abs(targets[:, :7]).max() > 1.0  # joint angles, not velocity actions in [-1, 1]


def test_one_subtask_episode_succeeds_and_ends_at_its_first_subtask():
    """num_subtasks=1: whichever subtask the expert does first ends the episode as a success; the full
    task would go on (its is_success needs all four)."""
    from lerobot_policy_msci.envs.record_demos import run_kitchen_expert

    short = gym.make(KITCHEN_GYM_ID, max_episode_steps=200, num_subtasks=1)
    frames, info = run_kitchen_expert(short, seed=0, rng=np.random.default_rng(0))
    short.close()
    assert len(info["order"]) == 1 and info["completed"] == info["order"], info
    assert info["is_success"] and info["n_completed"] == 1
    assert len(frames) < 200  # it ended at the success, not at the time limit
    with pytest.raises(ValueError, match="num_subtasks must be in 1..4, got 0"):
        MsciKitchenEnv(num_subtasks=0)


def test_a_fixed_subtask_order_makes_the_expert_do_that_subtask_and_bad_orders_are_refused():
    """msci-record-demos --subtasks: every demo does the subtask it names, whatever the episode's rng."""
    from lerobot_policy_msci.envs.kitchen import check_subtask_order
    from lerobot_policy_msci.envs.record_demos import record_kitchen, run_kitchen_expert

    short = gym.make(KITCHEN_GYM_ID, max_episode_steps=200, num_subtasks=1)
    for seed, subtasks in ((0, ["light switch", "kettle"]), (1, ["microwave"])):
        _, info = run_kitchen_expert(short, seed=seed, rng=np.random.default_rng(seed), subtasks=subtasks)
        assert info["order"] == subtasks[:1] and info["completed"] == subtasks[:1], info
    short.close()
    with pytest.raises(ValueError, match=r"subtasks must be names from .*, got \['oven'\]"):
        check_subtask_order(["kettle", "oven"], 1)
    with pytest.raises(ValueError, match="subtasks must not repeat"):
        check_subtask_order(["kettle", "kettle"], 1)
    with pytest.raises(ValueError, match="at least num_subtasks=2 subtasks, got 1"):
        record_kitchen(Path("/nonexistent"), "local/x", episodes=1, num_subtasks=2, subtasks=["kettle"])


def test_action_noise_perturbs_what_the_env_executes_and_records_the_experts_own_actions():
    """DART demos: the env runs the expert's action plus noise, the frame keeps the expert's action (the
    one it chose in the state it was in), and the expert corrects its way to the subtask regardless."""
    from lerobot_policy_msci.envs.record_demos import run_kitchen_expert

    class ExecutedActions(gym.Wrapper):
        def reset(self, **kwargs):
            self.executed = []
            return self.env.reset(**kwargs)

        def step(self, action):
            self.executed.append(np.array(action))
            return self.env.step(action)

    env = ExecutedActions(gym.make(KITCHEN_GYM_ID, max_episode_steps=200, num_subtasks=1))
    clean, clean_info = run_kitchen_expert(env, seed=0, rng=np.random.default_rng(0))
    assert np.array_equal(np.stack([f["action"] for f in clean]), np.stack(env.executed))
    noisy, noisy_info = run_kitchen_expert(env, seed=0, rng=np.random.default_rng(0), action_noise=0.2)
    env.close()
    recorded, executed = np.stack([f["action"] for f in noisy]), np.stack(env.executed)
    assert noisy_info["order"] == clean_info["order"] and noisy_info["is_success"]
    assert np.array_equal(recorded[0], clean[0]["action"])  # the same start, the same first choice
    low, high = env.action_space.low, env.action_space.high
    inside = (executed > low) & (executed < high)  # clipping leaves the rest of the noise as it was drawn
    assert 0.15 < (executed - recorded)[inside].std() < 0.25
    assert not np.allclose(noisy[-1]["observation.state"], clean[-1]["observation.state"])
    from lerobot_policy_msci.envs.record_demos import record_kitchen

    with pytest.raises(ValueError, match="action_noise must be >= 0, got -0.1"):
        record_kitchen(Path("/nonexistent"), "local/x", episodes=1, action_noise=-0.1)


def test_kitchen_metrics():
    assert kitchen_metrics([0, 1, 4, 2]) == {"p1": 0.75, "p2": 0.5, "p3": 0.25, "p4": 0.25}
    info = {"per_task": [{"metrics": {"sum_rewards": [4.0, 3.0]}}, {"metrics": {"sum_rewards": [0.0]}}]}
    assert kitchen_metrics_from_eval_info(info)["p3"] == pytest.approx(2 / 3)
    assert kitchen_metrics([0, 1, 1], num_subtasks=1) == {"p1": pytest.approx(2 / 3)}
    with pytest.raises(ValueError, match="completed 4 subtasks, more than num_subtasks=2"):
        kitchen_metrics_from_eval_info(info, num_subtasks=2)


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    root = tmp_path_factory.mktemp("kitchen") / "demos"
    return root, record_kitchen(root, "local/msci_kitchen", episodes=3, seed=0)


def test_expert_completes_all_four_subtasks_on_fixed_seeds(demos):
    """Stated rate: on seeds 0..2 the expert completes all four subtasks in at least 2 of 3 episodes
    (benchmarks/experts.py measures more episodes)."""
    _, summary = demos
    assert summary.attempted == 3 and summary.kept >= 2, summary


def test_recorded_dataset_has_the_env_features(demos):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root, summary = demos
    dataset = LeRobotDataset("local/msci_kitchen", root=root)
    assert dataset.meta.total_episodes == summary.kept and dataset.meta.total_frames == summary.frames
    assert dataset.fps == 12
    item = dataset[0]
    assert item["observation.state"].shape == (9,) and item["observation.environment_state"].shape == (21,)
    assert item["action"].shape == (9,) and float(item["action"].abs().max()) <= 1.0


def test_lerobot_eval_runs_a_trained_msci_on_kitchen(demos, tmp_path):
    root, _ = demos
    run = partial(run_cli, cwd=tmp_path, env={"HF_LEROBOT_HOME": str(tmp_path / "home")}, timeout=600)

    run(
        [
            str(BIN / "lerobot-train"),
            "--dataset.repo_id=local/msci_kitchen",
            f"--dataset.root={root}",
            "--policy.type=msci",
            "--policy.push_to_hub=false",
            "--policy.device=cpu",
            *SMALL_NETWORK_ARGS,
            "--steps=4",
            "--batch_size=8",
            "--save_freq=4",
            "--log_freq=2",
            "--num_workers=0",
            "--wandb.enable=false",
            f"--output_dir={tmp_path / 'train'}",
        ]
    )
    policy = tmp_path / "train" / "checkpoints" / "last" / "pretrained_model"
    run(
        [
            str(BIN / "lerobot-eval"),
            f"--policy.path={policy}",
            "--env.type=msci_kitchen",
            "--env.episode_length=20",
            "--eval.n_episodes=2",
            "--eval.batch_size=2",
            "--policy.device=cpu",
            f"--output_dir={tmp_path / 'eval'}",
        ]
    )
    eval_info = json.loads((tmp_path / "eval" / "eval_info.json").read_text())
    assert eval_info["overall"]["n_episodes"] == 2
    assert set(kitchen_metrics_from_eval_info(eval_info)) == {"p1", "p2", "p3", "p4"}
    assert list((tmp_path / "eval" / "videos").rglob("*.mp4"))
    out = run([str(BIN / "msci-kitchen-metrics"), str(tmp_path / "eval" / "eval_info.json")]).output
    assert "p1=" in out and "p4=" in out


def test_minari_kitchen_converter(tmp_path, monkeypatch):
    """A tiny Minari dataset recorded here with DataCollector converts to the env type's features."""
    import gymnasium_robotics
    import minari
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from lerobot_policy_msci.envs.kitchen import SUBTASKS
    from lerobot_policy_msci.envs.minari_kitchen import convert_minari_kitchen

    gym.register_envs(gymnasium_robotics)
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    kitchen = minari.DataCollector(
        gym.make("FrankaKitchen-v1", tasks_to_complete=list(SUBTASKS), max_episode_steps=15)
    )
    rng = np.random.default_rng(0)
    for episode in range(2):
        kitchen.reset(seed=episode)
        for _ in range(15):
            kitchen.step(rng.uniform(-1, 1, 9))
    source = kitchen.create_dataset(dataset_id="test/kitchen-tiny-v0", algorithm_name="random")
    summary = convert_minari_kitchen(
        "test/kitchen-tiny-v0", tmp_path / "converted", "local/kitchen_tiny", download=False
    )
    assert summary.frames == source.total_steps == 30

    dataset = LeRobotDataset("local/kitchen_tiny", root=tmp_path / "converted")
    assert dataset.meta.total_episodes == 2
    first = next(iter(source.iterate_episodes()))
    item = dataset[3]
    np.testing.assert_allclose(
        item["observation.state"].numpy(), first.observations["observation"][3][0:9], rtol=1e-5
    )
    np.testing.assert_allclose(
        item["observation.environment_state"].numpy(), first.observations["observation"][3][18:39], rtol=1e-5
    )
    np.testing.assert_allclose(item["action"].numpy(), first.actions[3], rtol=1e-5)
