"""The tactile place env type: the touch-grid pads, observations, success, the expert and its demos."""

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from lerobot.envs.configs import EnvConfig
from lerobot.envs.utils import env_to_policy_features, preprocess_observation

from lerobot_policy_msci.envs import TACTILE_PLACE_GYM_ID
from lerobot_policy_msci.envs.configs import MsciTactilePlaceEnvConfig
from lerobot_policy_msci.envs.record_demos import record_tactile_place, tactile_place_features
from lerobot_policy_msci.envs.tactile_place import (
    BUMP_SPACING,
    PAD_HALF_WIDTH,
    TARGET_Y,
    TAXELS,
    tactile_forces,
    tactile_image,
    tactile_pad_xml,
    tactile_sensor_xml,
)
from lerobot_policy_msci.envs.tactile_place_expert import TactilePlaceExpert

TAXEL_CENTRES = -PAD_HALF_WIDTH + BUMP_SPACING * (np.arange(TAXELS) + 0.5)


def test_a_cylinder_pressed_flat_onto_a_pad_reads_as_a_disc():
    """A 1 kg cylinder of radius 6 mm stands on a world-aligned pad, off centre: the taxels whose centres
    lie well inside its base are on, those well outside are off, and the normal forces add up to its
    weight. Row r, column c is the taxel at pad (x, y) = (centre c, centre T-1-r)."""
    radius, centre = 0.006, np.array([0.004, -0.005])
    xml = f"""<mujoco><option timestep="0.002"/>
      <extension><plugin plugin="mujoco.sensor.touch_grid"/></extension>
      <worldbody>{tactile_pad_xml("pad", "0 0 0", "1 0 0 0 1 0")}
        <body pos="{centre[0]} {centre[1]} 0.011"><joint type="slide" axis="0 0 1"/>
          <geom type="cylinder" size="{radius} 0.01" mass="1" contype="1" conaffinity="2"/></body>
      </worldbody><sensor>{tactile_sensor_xml("pad")}</sensor></mujoco>"""
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    mujoco.mj_step(model, data, nstep=300)
    forces = tactile_forces(model, data, "pad")
    assert forces.shape == (3, TAXELS, TAXELS)

    x, y = np.meshgrid(TAXEL_CENTRES, TAXEL_CENTRES[::-1])  # [row, column]
    distance = np.hypot(x - centre[0], y - centre[1])
    touched = forces[0] > 1e-4
    inside, outside = distance < radius - BUMP_SPACING, distance > radius + BUMP_SPACING
    assert inside.sum() >= 12 and touched[inside].all()
    assert not touched[outside].any()
    assert forces[0].sum() == pytest.approx(9.81, rel=0.02)
    assert np.abs(forces[1:]).sum() < 0.05 * forces[0].sum()  # pressed straight down: hardly any shear

    image = tactile_image(forces, full_scale_n=1.0)
    assert image.shape == (TAXELS, TAXELS, 3) and image.dtype == np.uint8
    assert (image[..., 0][outside] == 0).all() and (image[..., 0][inside] > 0).all()
    assert np.abs(image[..., 1:].astype(int) - 128).max() <= 2


@pytest.fixture(scope="module")
def env():
    env = gym.make(TACTILE_PLACE_GYM_ID)
    yield env
    env.close()


def test_observations_map_to_the_env_type_features(env):
    cfg = EnvConfig.get_choice_class("msci_tactile_place")()
    assert isinstance(cfg, MsciTactilePlaceEnvConfig) and cfg.gym_id == TACTILE_PLACE_GYM_ID
    obs, info = env.reset(seed=0)
    assert info == {"is_success": False}
    assert obs["agent_pos"].dtype == np.float32 and obs["agent_pos"].shape == (4,)
    assert set(obs["pixels"]) == {"front", "tactile_left", "tactile_right"}
    assert all(image.dtype == np.uint8 for image in obs["pixels"].values())

    batch = preprocess_observation(
        {"agent_pos": obs["agent_pos"][None], "pixels": {k: v[None] for k, v in obs["pixels"].items()}}
    )
    expected = {k: ft for k, ft in env_to_policy_features(cfg).items() if k != "action"}
    assert {k: tuple(v.shape[1:]) for k, v in batch.items()} == {k: ft.shape for k, ft in expected.items()}
    assert expected["observation.images.front"].shape == (3, 96, 96)
    assert expected["observation.images.tactile_left"].shape == (3, TAXELS, TAXELS)
    # Untouched pads: no normal force, shear at its zero level.
    assert batch["observation.images.tactile_left"][0, 0].max() == 0
    np.testing.assert_allclose(obs["agent_pos"], [0.0, 0.0, 0.1, 0.08], atol=1e-6)


def test_hidden_box_properties_are_random_and_reach_the_physics(env):
    inner = env.unwrapped
    drawn = []
    for seed in (0, 1):
        env.reset(seed=seed)
        model, box = inner.model, inner.model.body("box").id
        geom = inner.model.geom("box").id
        np.testing.assert_array_equal(model.geom_size[geom], inner.box_half_size)
        # The collision bounds follow the size, or the fingers would sink into a larger box.
        np.testing.assert_array_equal(model.bvh_aabb[model.body_bvhadr[box], 3:], inner.box_half_size)
        assert model.body_mass[box] == inner.box_mass and model.geom_friction[geom, 0] == inner.box_friction
        assert inner.box_pose()[0][2] == pytest.approx(inner.box_half_size[2])
        drawn.append((*inner.box_half_size, inner.box_mass, inner.box_friction))
    assert all(a != b for a, b in zip(*drawn, strict=True))


def test_env_config_validates_its_fields():
    with pytest.raises(ValueError, match="episode_length must be >= 1"):
        MsciTactilePlaceEnvConfig(episode_length=0)
    with pytest.raises(ValueError, match="render_width must be in"):
        MsciTactilePlaceEnvConfig(render_width=1024)
    with pytest.raises(ValueError, match="tactile_full_scale_n must be > 0"):
        MsciTactilePlaceEnvConfig(tactile_full_scale_n=0.0)
    cfg = MsciTactilePlaceEnvConfig(observation_width=64, observation_height=48)
    assert cfg.features["pixels/front"].shape == (48, 64, 3)


def test_render_returns_a_frame(env):
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (256, 256, 3) and frame.dtype == np.uint8 and frame.std() > 10


def test_success_needs_the_box_released_on_a_target(env):
    env.reset(seed=3)
    inner = env.unwrapped
    box = inner.model.joint("box").qposadr[0]
    half_z = inner.box_half_size[2]
    for offset, expected in [(0.003, True), (0.008, False)]:
        inner.data.qpos[box : box + 7] = [offset, -TARGET_Y, half_z, 1, 0, 0, 0]
        inner.data.qvel[:] = 0
        mujoco.mj_forward(inner.model, inner.data)
        assert inner.is_success() is expected, offset


def test_tactile_images_show_where_the_box_sits_in_the_grasp(env):
    """Mid-carry, the contact patch's centre on each pad is the centre of the part of the box's side that
    lies on the pad, along the fingers (world x; the right pad's columns run along -x)."""
    for seed in (1, 2):
        env.reset(seed=seed)
        inner = env.unwrapped
        expert = TactilePlaceExpert(np.random.default_rng(seed))
        while expert.phase < 4:
            _, _, _, _, info = env.step(expert.act(env))
        assert not info["is_success"]
        in_hand = inner.box_pose()[0][0] - inner.hand_position()[0]
        half_x = inner.box_half_size[0]
        patch_centre = (max(in_hand - half_x, -PAD_HALF_WIDTH) + min(in_hand + half_x, PAD_HALF_WIDTH)) / 2
        for name, sign in (("tactile_left", 1), ("tactile_right", -1)):
            normal = inner.tactile(name)[0]
            assert (normal > 1e-4).sum() > 20
            column_centre = (normal.sum(axis=0) * TAXEL_CENTRES).sum() / normal.sum()
            assert sign * column_centre == pytest.approx(patch_centre, abs=0.002), (seed, name)
        assert abs(expert.grasp_offset) > 0.001 and np.sign(in_hand) == -np.sign(expert.grasp_offset)


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    root = tmp_path_factory.mktemp("tactile") / "demos"
    return root, record_tactile_place(root, "local/msci_tactile_place", episodes=3, seed=0)


def test_expert_succeeds_on_fixed_seeds_with_both_targets(demos):
    """Stated rate: the expert succeeds on seeds 0..2 (benchmarks/experts.py measures more episodes),
    placing on both the left and the right target."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root, summary = demos
    assert summary.kept == summary.attempted == 3, summary
    dataset = LeRobotDataset("local/msci_tactile_place", root=root)
    ends = dataset.meta.episodes["dataset_to_index"]
    final_hand_y = [float(dataset[int(end) - 1]["observation.state"][1]) for end in ends]
    assert {np.sign(y) for y in final_hand_y} == {-1.0, 1.0} and all(
        abs(abs(y) - TARGET_Y) < 0.02 for y in final_hand_y
    )


def test_recorded_dataset_has_the_env_type_features(demos):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root, summary = demos
    cfg = MsciTactilePlaceEnvConfig()
    dataset = LeRobotDataset("local/msci_tactile_place", root=root)
    assert dataset.fps == cfg.fps and dataset.meta.total_frames == summary.frames
    for key, feature in tactile_place_features(cfg).items():
        assert dataset.meta.features[key]["dtype"] == feature["dtype"]
        assert tuple(dataset.meta.features[key]["shape"]) == tuple(feature["shape"])
    policy_features = env_to_policy_features(cfg)
    item = dataset[0]
    assert {k: tuple(item[k].shape) for k in policy_features} == {
        k: ft.shape for k, ft in policy_features.items()
    }
    # The pads touch nothing at the start and hold the box in the episode's middle.
    assert float(item["observation.images.tactile_left"][0].max()) == 0
    assert max(float(dataset[i]["observation.images.tactile_left"][0].max()) for i in range(20, 40)) > 0


def test_msci_routes_the_env_tactile_images_to_its_tactile_resnet(env):
    """An msci built from the env type's features (as lerobot-eval builds one) takes a preprocessed env
    observation and returns an action."""
    from msci_bench.tiny_policy import msci_policy

    features = env_to_policy_features(MsciTactilePlaceEnvConfig())
    policy = msci_policy(
        {k: ft for k, ft in features.items() if k != "action"}, features["action"].shape[0]
    ).eval()
    assert policy.model.obs_encoder.image_modalities == {
        "observation.images.front": "vision",
        "observation.images.tactile_left": "tactile",
        "observation.images.tactile_right": "tactile",
    }
    obs, _ = env.reset(seed=0)
    batch = preprocess_observation(
        {"agent_pos": obs["agent_pos"][None], "pixels": {k: v[None] for k, v in obs["pixels"].items()}}
    )
    assert policy.select_action(batch).shape == (1, 4)
