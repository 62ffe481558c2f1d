"""The simulated arm and scripted leader, alone and through the real-arm CLI sequence:
lerobot-record -> lerobot-replay -> lerobot-train -> lerobot-rollout."""

import json
from functools import partial

import numpy as np
import pytest
from lerobot.robots.utils import make_robot_from_config
from lerobot.teleoperators.utils import make_teleoperator_from_config
from msci_bench.runs import BIN, run_cli
from msci_bench.tiny_policy import SIX_STEP_RUN_ARGS, SMALL_NETWORK_ARGS

from lerobot_policy_msci.sim_arm import (
    MsciScriptedLeaderConfig,
    MsciSimArm,
    MsciSimArmConfig,
    MujocoCameraConfig,
)
from lerobot_policy_msci.sim_arm.scene import JOINT_RANGES, JOINTS

FPS = 10
CAMERAS = "{front: {type: msci_mujoco, width: 64, height: 48, fps: 10}}"
# The robot and teleop flags; a real SO-101 swaps exactly these (see the README, "On a real arm").
ROBOT = [
    "--robot.type=msci_sim_arm",
    "--robot.id=follower",
    f"--robot.cameras={CAMERAS}",
    f"--robot.control_period_s={1 / FPS}",
]
# As in the README; left out of the replay, whose executed actions are compared with the recorded ones.
SAFETY = ["--robot.max_relative_target=10"]
TELEOP = ["--teleop.type=msci_scripted_leader", "--teleop.id=leader"]


def _arm(**kw):
    kw.setdefault("cameras", {"front": MujocoCameraConfig(fps=FPS, width=64, height=48)})
    return MsciSimArm(MsciSimArmConfig(control_period_s=1 / FPS, **kw))


def test_factories_build_the_devices_by_name():
    robot = make_robot_from_config(MsciSimArmConfig())
    teleop = make_teleoperator_from_config(MsciScriptedLeaderConfig())
    assert type(robot).__name__ == "MsciSimArm" and type(teleop).__name__ == "MsciScriptedLeader"
    assert set(robot.action_features) == {f"{j}.pos" for j in JOINTS} == set(teleop.action_features)
    assert robot.observation_features["front"] == (96, 128, 3)


def test_observation_and_tracking():
    arm = _arm()
    arm.connect()
    leader = make_teleoperator_from_config(MsciScriptedLeaderConfig(seed=3))
    leader.connect()
    try:
        for _ in range(40):
            action = leader.get_action()
            arm.send_action(action)
        obs = arm.get_observation()
        assert obs["front"].shape == (48, 64, 3) and obs["front"].dtype == np.uint8 and obs["front"].std() > 5
        # Position control follows the leader within a few degrees (gripper in percent).
        assert max(abs(obs[k] - action[k]) for k in action) < 10.0
    finally:
        arm.disconnect()


def test_max_relative_target_caps_each_step():
    arm = _arm(max_relative_target=5.0)
    arm.connect()
    try:
        start = arm.get_observation()
        target = {k: v + 40.0 for k, v in start.items() if k.endswith(".pos")}
        sent = arm.send_action(target)
        assert all(abs(sent[k] - start[k]) <= 5.0 + 1e-6 for k in sent)
    finally:
        arm.disconnect()


def test_bad_actions_and_configs_are_named():
    arm = _arm()
    arm.connect()
    try:
        with pytest.raises(ValueError, match=r"missing \['gripper.pos'\]"):
            arm.send_action({f"{j}.pos": 0.0 for j in JOINTS[:-1]})
    finally:
        arm.disconnect()
    with pytest.raises(RuntimeError, match="not connected"):
        _arm().get_observation()
    with pytest.raises(ValueError, match="the scene has cameras"):
        MsciSimArmConfig(cameras={"top": MujocoCameraConfig(fps=10, width=8, height=8)})
    with pytest.raises(ValueError, match="MujocoCameraConfig.width must be a positive integer"):
        MujocoCameraConfig(fps=10, width=0, height=8)


@pytest.fixture(scope="module")
def workflow(tmp_path_factory):
    work = tmp_path_factory.mktemp("sim_arm")
    dataset = ["--dataset.repo_id=local/sim_arm_demo", f"--dataset.root={work / 'data'}"]
    run = partial(run_cli, cwd=work, env={"HF_LEROBOT_HOME": str(work / "home")}, timeout=600)
    logs = {
        "record": run(
            [
                str(BIN / "lerobot-record"),
                *ROBOT,
                *SAFETY,
                *TELEOP,
                *dataset,
                "--dataset.num_episodes=2",
                "--dataset.episode_time_s=3",
                "--dataset.reset_time_s=0",
                f"--dataset.fps={FPS}",
                "--dataset.single_task=reach the cube",
                "--dataset.push_to_hub=false",
                "--display_data=false",
                "--play_sounds=false",
            ]
        ).output
    }
    logs["replay"] = run(
        [
            str(BIN / "lerobot-replay"),
            *ROBOT,
            f"--robot.action_log_path={work / 'replay.jsonl'}",
            *dataset,
            "--dataset.episode=1",
            "--play_sounds=false",
        ]
    ).output
    logs["train"] = run(
        [
            str(BIN / "lerobot-train"),
            *dataset,
            "--policy.type=msci",
            "--policy.push_to_hub=false",
            # One observation frame, so that the same policy also runs under Real-Time Chunking.
            "--policy.device=cpu",
            *SMALL_NETWORK_ARGS,
            "--policy.n_obs_steps=1",
            *SIX_STEP_RUN_ARGS,
            f"--output_dir={work / 'train'}",
        ]
    ).output
    policy = work / "train" / "checkpoints" / "last" / "pretrained_model"
    logs["rollout"] = run(
        [
            str(BIN / "lerobot-rollout"),
            "--strategy.type=base",
            f"--policy.path={policy}",
            *ROBOT,
            *SAFETY,
            f"--robot.action_log_path={work / 'rollout.jsonl'}",
            "--task=reach the cube",
            "--duration=3",
            f"--fps={FPS}",
            "--play_sounds=false",
        ]
    ).output
    logs["rollout_rtc"] = run(
        [
            str(BIN / "lerobot-rollout"),
            "--strategy.type=base",
            "--inference.type=rtc",
            "--inference.rtc.execution_horizon=8",
            f"--policy.path={policy}",
            *ROBOT,
            *SAFETY,
            f"--robot.action_log_path={work / 'rollout_rtc.jsonl'}",
            "--task=reach the cube",
            "--duration=3",
            f"--fps={FPS}",
            "--play_sounds=false",
        ]
    ).output
    return work, logs


def test_record_writes_a_dataset_of_the_robot_features(workflow):
    work, _ = workflow
    info = json.loads((work / "data" / "meta" / "info.json").read_text())
    # lerobot-record's loop is paced by the wall clock: on a loaded machine an overrun step costs a frame, so
    # the count is bounded, not exact (59 of 60 was seen with four jobs on two cores).
    assert info["total_episodes"] == 2
    assert 0.8 * 2 * 3 * FPS <= info["total_frames"] <= 2 * 3 * FPS, info["total_frames"]
    assert info["features"]["observation.state"]["names"] == [f"{j}.pos" for j in JOINTS]
    assert info["features"]["action"]["names"] == [f"{j}.pos" for j in JOINTS]
    assert info["features"]["observation.images.front"]["shape"] == [48, 64, 3]
    assert info["robot_type"] == "msci_sim_arm"


def test_replay_sends_the_recorded_actions(workflow):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    work, _ = workflow
    dataset = LeRobotDataset("local/sim_arm_demo", root=work / "data", episodes=[1])
    recorded = np.stack([dataset[i]["action"].numpy() for i in range(len(dataset))])
    replayed = np.array(
        [
            [step[f"{j}.pos"] for j in JOINTS]
            for step in map(json.loads, (work / "replay.jsonl").read_text().splitlines())
        ]
    )
    np.testing.assert_allclose(replayed, recorded, atol=1e-3)


def test_train_checkpoint_is_an_msci_policy(workflow):
    work, _ = workflow
    config = json.loads(
        (work / "train" / "checkpoints" / "last" / "pretrained_model" / "config.json").read_text()
    )
    assert config["type"] == "msci"
    assert set(config["input_features"]) == {"observation.state", "observation.images.front"}


@pytest.mark.parametrize("engine", ["rollout", "rollout_rtc"])
def test_rollout_drives_the_arm_with_the_policy(workflow, engine):
    work, logs = workflow
    assert "Rollout finished" in logs[engine]
    assert "RTC inference error" not in logs[engine]
    actions = [json.loads(line) for line in (work / f"{engine}.jsonl").read_text().splitlines()]
    # About 3 s at 10 fps of policy actions (then LeRobot returns the arm to its start pose).
    assert len(actions) >= 20
    for action in actions:
        assert set(action) == {f"{j}.pos" for j in JOINTS}
        assert all(
            JOINT_RANGES[k.removesuffix(".pos")][0] <= v <= JOINT_RANGES[k.removesuffix(".pos")][1]
            for k, v in action.items()
        )
