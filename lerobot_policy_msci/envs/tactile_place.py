"""Tactile pick-and-place: a two-finger gripper with touch-grid finger pads moves a box onto a target.

The gripper is a Cartesian hand (x, y, z slides) with two parallel fingers that close along world y.
Each finger pad is a 16 x 16 grid of small sphere bumps (about one contact per taxel) read by MuJoCo's
``mujoco.sensor.touch_grid`` plugin. A box lies on the table in front of two target squares at
y = +-``TARGET_Y``; an episode succeeds when the box rests, released, with its centre within
``success_tolerance`` of either target's centre.

What only touch reveals: the box's size, mass and friction are random per episode, and the scripted
expert grasps it at a random offset along the fingers (world x). The front camera looks along +x, so
that offset is depth in its image, which 96 x 96 pixels barely resolve; where the contact patch sits
on the pads shows it directly, and the placement must make up for it: the box's centre must end within
+-5 mm of the target's, and the grasp offset is up to +-12 mm.

Observations (LeRobot names after ``preprocess_observation``):
- ``agent_pos`` -> ``observation.state``: hand x, y, z (m) and the finger opening (m);
- ``pixels["front"]`` -> ``observation.images.front``: the front camera, uint8 H x W x 3;
- ``pixels["tactile_left"]`` / ``pixels["tactile_right"]`` -> ``observation.images.tactile_left`` /
  ``..._right``: 16 x 16 x 3 uint8 force maps (see ``tactile_image``).

Each tactile image is its pad seen from behind, as a GelSight camera behind its gel sees it: row 0 is
the pad's top edge (world +z), and columns run along world +x on the left finger and along -x on the
right one. Actions are absolute targets ``(x, y, z, opening)`` in metres, clipped to ``ACTION_LOW`` ..
``ACTION_HIGH``.
"""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np

TASK_DESCRIPTION = "pick up the box and place it on one of the two target squares"
TAXELS = 16
PAD_HALF_WIDTH = 0.015  # the pad is 3 x 3 cm
SENSOR_DISTANCE = 0.03  # the touch-grid site sits this far behind the pad
BUMP_SPACING = 2 * PAD_HALF_WIDTH / TAXELS
TARGET_Y = 0.10
CONTROL_DT = 0.05  # 20 fps
PHYSICS_DT = 0.002
ACTION_LOW = np.array([-0.08, -0.16, PAD_HALF_WIDTH, 0.0], np.float32)  # z: the pads' bottom on the table
ACTION_HIGH = np.array([0.08, 0.16, 0.16, 0.08], np.float32)
HOME = np.array([0.0, 0.0, 0.10, 0.08], np.float32)
# Random per episode: box half-sizes (x, y, z) in m, mass in kg, sliding friction, start x and y in m.
BOX_HALF_SIZE_RANGE = (np.array([0.008, 0.012, 0.015]), np.array([0.012, 0.020, 0.022]))
BOX_MASS_RANGE = (0.05, 0.20)
BOX_FRICTION_RANGE = (0.6, 1.2)
BOX_START_RANGE = (np.array([-0.03, -0.03]), np.array([0.03, 0.03]))


def tactile_pad_xml(name: str, pos: str, xyaxes: str) -> str:
    """A tactile pad body: ``TAXELS`` x ``TAXELS`` sphere bumps whose tops lie in the body's z = 0 plane,
    touched from +z, and the touch-grid site ``name`` ``SENSOR_DISTANCE`` behind it, looking at it along
    its -z. Bumps have contype 2 and conaffinity 0: they touch only geoms whose conaffinity has bit 2
    (the box), not the table or each other (two pads' bump pairs would cost the broad phase 65k checks
    per step); the backing plate is visual. The bumps are in geom group 3, which the env's cameras hide
    (drawing 512 spheres made an env step about 40 times slower with software rendering)."""
    radius = BUMP_SPACING / 2
    centres = -PAD_HALF_WIDTH + BUMP_SPACING * (np.arange(TAXELS) + 0.5)
    bumps = "\n".join(
        f'<geom type="sphere" size="{radius:.6f}" pos="{x:.6f} {y:.6f} {-radius:.6f}" contype="2" '
        f'conaffinity="0" rgba=".15 .15 .15 1" group="3"/>'
        for y in centres
        for x in centres
    )
    return (
        f'<body name="{name}_pad" pos="{pos}" xyaxes="{xyaxes}">\n{bumps}\n'
        f'<geom type="box" size="{PAD_HALF_WIDTH} {PAD_HALF_WIDTH} 0.003" pos="0 0 {-2 * radius - 0.003}" '
        f'contype="0" conaffinity="0" rgba=".3 .3 .35 1" mass="0.01"/>\n'
        f'<site name="{name}" pos="0 0 {-SENSOR_DISTANCE}" xyaxes="1 0 0 0 -1 0" size="0.002" group="3"/>\n</body>'
    )


def tactile_sensor_xml(name: str) -> str:
    """The touch-grid sensor of pad site ``name``: 3 channels (normal, 2 shear) over its pad exactly."""
    fov = np.degrees(np.arctan(PAD_HALF_WIDTH / SENSOR_DISTANCE))
    return (
        f'<plugin name="{name}" plugin="mujoco.sensor.touch_grid" objtype="site" objname="{name}">'
        f'<config key="nchannel" value="3"/><config key="size" value="{TAXELS} {TAXELS}"/>'
        f'<config key="fov" value="{fov:.6f} {fov:.6f}"/><config key="gamma" value="0"/></plugin>'
    )


def tactile_forces(model: mujoco.MjModel, data: mujoco.MjData, name: str) -> np.ndarray:
    """Sensor ``name``'s forces in N as (3, TAXELS, TAXELS): |normal|, shear 1, shear 2. Row r, column c
    is the taxel at pad-local (x, y) = bump (c, TAXELS - 1 - r): the site looks back at the pad."""
    sensor = model.sensor(name)
    forces = data.sensordata[sensor.adr[0] : sensor.adr[0] + sensor.dim[0]].reshape(3, TAXELS, TAXELS).copy()
    forces[0] = np.abs(forces[0])
    return forces


def tactile_image(forces: np.ndarray, full_scale_n: float) -> np.ndarray:
    """(3, T, T) forces -> T x T x 3 uint8: channel 0 is |normal| / full scale (0 = no touch), channels
    1 and 2 the shear mapped from [-full scale, +full scale] to [0, 255] (128 = none); clipped."""
    normal = np.clip(np.abs(forces[0]) / full_scale_n, 0.0, 1.0) * 255.0
    shear = (np.clip(forces[1:] / full_scale_n, -1.0, 1.0) + 1.0) * 127.5
    return np.rint(np.concatenate([normal[None], shear])).astype(np.uint8).transpose(1, 2, 0)


def scene_xml(tactile: bool = True) -> str:
    """The task's MJCF; without ``tactile``, the same scene without the touch-grid sensors (for the
    cameras: the plugin draws a box per touched taxel into every rendered scene, whatever its options,
    which would show in the images and makes software rendering about 20 times slower)."""
    # A finger's joint position is the distance from the hand's centre plane to its bumps' tops.
    left = tactile_pad_xml("tactile_left", "0 0 0", "1 0 0 0 0 1")
    right = tactile_pad_xml("tactile_right", "0 0 0", "-1 0 0 0 0 1")
    return f"""
<mujoco model="msci_tactile_place">
  <option timestep="{PHYSICS_DT}" integrator="implicitfast"/>
  <visual><quality shadowsize="0"/><global offwidth="512" offheight="512"/></visual>
  {'<extension><plugin plugin="mujoco.sensor.touch_grid"/></extension>' if tactile else ""}
  <default><geom solref="0.004 1"/></default>
  <worldbody>
    <light pos="0 0 1" dir="0 0 -1" castshadow="false" diffuse=".8 .8 .8"/>
    <light pos="-0.5 0.3 0.6" dir="1 -0.5 -1" castshadow="false" diffuse=".4 .4 .4"/>
    <camera name="front" pos="-0.328 0 0.26" xyaxes="0 -1 0 0.574 0 0.819" fovy="45"/>
    <geom name="table" type="box" size="0.25 0.25 0.01" pos="0 0 -0.01" rgba=".85 .82 .75 1" contype="1" conaffinity="1"/>
    <geom name="target_left" type="box" size="0.01 0.01 0.0005" pos="0 {TARGET_Y} 0.0005" rgba=".1 .7 .2 1" contype="0" conaffinity="0"/>
    <geom name="target_right" type="box" size="0.01 0.01 0.0005" pos="0 {-TARGET_Y} 0.0005" rgba=".1 .3 .8 1" contype="0" conaffinity="0"/>
    <body name="box" pos="0 0 0.02">
      <freejoint name="box"/>
      <geom name="box" type="box" size="0.01 0.015 0.02" mass="0.1" rgba=".85 .2 .15 1" contype="1" conaffinity="3"/>
    </body>
    <body name="hand" pos="0 0 0" gravcomp="1">
      <joint name="hand_x" type="slide" axis="1 0 0" damping="80"/>
      <joint name="hand_y" type="slide" axis="0 1 0" damping="80"/>
      <joint name="hand_z" type="slide" axis="0 0 1" damping="80"/>
      <geom type="box" size="0.02 0.05 0.008" pos="0 0 0.03" mass="0.3" rgba=".5 .5 .55 1" contype="0" conaffinity="0"/>
      <body name="finger_left" gravcomp="1">
        <joint name="finger_left" type="slide" axis="0 1 0" range="0.003 0.04" damping="60"/>
        <geom type="box" size="0.016 0.004 0.022" pos="0 {BUMP_SPACING + 0.01:.6f} 0.008" mass="0.03" rgba=".6 .6 .65 1" contype="0" conaffinity="0"/>
        {left}
      </body>
      <body name="finger_right" gravcomp="1">
        <joint name="finger_right" type="slide" axis="0 -1 0" range="0.003 0.04" damping="60"/>
        <geom type="box" size="0.016 0.004 0.022" pos="0 {-BUMP_SPACING - 0.01:.6f} 0.008" mass="0.03" rgba=".6 .6 .65 1" contype="0" conaffinity="0"/>
        {right}
      </body>
    </body>
  </worldbody>
  <actuator>
    <position joint="hand_x" kp="3000" ctrlrange="{ACTION_LOW[0]} {ACTION_HIGH[0]}"/>
    <position joint="hand_y" kp="3000" ctrlrange="{ACTION_LOW[1]} {ACTION_HIGH[1]}"/>
    <position joint="hand_z" kp="3000" ctrlrange="{ACTION_LOW[2]} {ACTION_HIGH[2]}"/>
    <position joint="finger_left" kp="1000" forcerange="-8 8" ctrlrange="0 0.04"/>
    <position joint="finger_right" kp="1000" forcerange="-8 8" ctrlrange="0 0.04"/>
  </actuator>
  {f"<sensor>{tactile_sensor_xml('tactile_left')}{tactile_sensor_xml('tactile_right')}</sensor>" if tactile else ""}
</mujoco>"""


class MsciTactilePlaceEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": round(1 / CONTROL_DT)}
    # lerobot-eval asks every env for these (a failed call shuts down an async vector env's worker).
    task = "TactilePlace-v0"
    task_description = TASK_DESCRIPTION

    def __init__(
        self,
        observation_width: int = 96,
        observation_height: int = 96,
        render_width: int = 256,
        render_height: int = 256,
        success_tolerance: float = 0.005,
        tactile_full_scale_n: float = 0.3,
        render_mode: str = "rgb_array",
    ):
        """The episode length is the TimeLimit that ``gym.make("msci/TactilePlace-v0", max_episode_steps=...)``
        puts around this env (200 by default)."""
        for name, size in {
            "observation_width": observation_width,
            "observation_height": observation_height,
            "render_width": render_width,
            "render_height": render_height,
        }.items():
            if not 16 <= size <= 512:
                raise ValueError(f"{name} must be in [16, 512] (the scene's offscreen buffer), got {size}")
        if success_tolerance <= 0:
            raise ValueError(f"success_tolerance must be > 0, got {success_tolerance}")
        if tactile_full_scale_n <= 0:
            raise ValueError(f"tactile_full_scale_n must be > 0, got {tactile_full_scale_n}")
        self.render_mode = render_mode
        self.success_tolerance = success_tolerance
        self.tactile_full_scale_n = tactile_full_scale_n
        self.model = mujoco.MjModel.from_xml_string(scene_xml())
        self.data = mujoco.MjData(self.model)
        # The cameras draw a copy of the scene without the sensors, posed from ``data`` before each frame.
        self._view_model = mujoco.MjModel.from_xml_string(scene_xml(tactile=False))
        self._view_data = mujoco.MjData(self._view_model)
        self.n_substeps = round(CONTROL_DT / PHYSICS_DT)
        self._camera = mujoco.Renderer(self._view_model, observation_height, observation_width)
        self._render_size = (render_height, render_width)
        self._video: mujoco.Renderer | None = None
        self._scene_option = mujoco.MjvOption()
        self._scene_option.geomgroup[3] = 0
        self._box_geom = self.model.geom("box").id
        self._box_body = self.model.body("box").id
        self._box_qpos = self.model.joint("box").qposadr[0]
        self._box_qvel = self.model.joint("box").dofadr[0]
        self._hand_qpos = np.array(
            [
                self.model.joint(n).qposadr[0]
                for n in ("hand_x", "hand_y", "hand_z", "finger_left", "finger_right")
            ]
        )
        self.targets = np.array([[0.0, TARGET_Y], [0.0, -TARGET_Y]])
        image = gym.spaces.Box(0, 255, (observation_height, observation_width, 3), np.uint8)
        tactile = gym.spaces.Box(0, 255, (TAXELS, TAXELS, 3), np.uint8)
        self.observation_space = gym.spaces.Dict(
            {
                "agent_pos": gym.spaces.Box(-np.inf, np.inf, (4,), np.float32),
                "pixels": gym.spaces.Dict(
                    {"front": image, "tactile_left": tactile, "tactile_right": tactile}
                ),
            }
        )
        self.action_space = gym.spaces.Box(ACTION_LOW, ACTION_HIGH, dtype=np.float32)
        # The episode's hidden box properties (privileged: for the scripted expert, never observed).
        self.box_half_size = np.zeros(3)
        self.box_mass = self.box_friction = 0.0

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        model, data, rng = self.model, self.data, self.np_random
        mujoco.mj_resetData(model, data)
        self.box_half_size = rng.uniform(*BOX_HALF_SIZE_RANGE)
        self.box_mass = float(rng.uniform(*BOX_MASS_RANGE))
        self.box_friction = float(rng.uniform(*BOX_FRICTION_RANGE))
        a, b, c = self.box_half_size
        model.geom_size[self._box_geom] = self._view_model.geom_size[self._box_geom] = self.box_half_size
        # The collision bounds too: the box body's bounding-volume hierarchy (one node, its one geom) is
        # computed at compile time, and a stale one lets the fingers sink into a box bigger than it.
        model.geom_aabb[self._box_geom] = model.bvh_aabb[model.body_bvhadr[self._box_body]] = [
            0,
            0,
            0,
            a,
            b,
            c,
        ]
        model.geom_rbound[self._box_geom] = np.linalg.norm(self.box_half_size)
        model.geom_friction[self._box_geom, 0] = self.box_friction
        model.body_mass[self._box_body] = self.box_mass
        model.body_inertia[self._box_body] = (
            self.box_mass / 3 * np.array([b * b + c * c, a * a + c * c, a * a + b * b])
        )
        data.qpos[self._box_qpos : self._box_qpos + 7] = [*rng.uniform(*BOX_START_RANGE), c, 1, 0, 0, 0]
        data.qpos[self._hand_qpos] = data.ctrl[:] = self._ctrl(HOME)
        mujoco.mj_forward(model, data)
        return self._observation(), {"is_success": False}

    @staticmethod
    def _ctrl(action: np.ndarray) -> np.ndarray:
        x, y, z, opening = np.clip(action, ACTION_LOW, ACTION_HIGH)
        return np.array([x, y, z, opening / 2, opening / 2])

    def step(self, action: np.ndarray):
        self.data.ctrl[:] = self._ctrl(np.asarray(action, dtype=np.float64))
        mujoco.mj_step(self.model, self.data, nstep=self.n_substeps)
        success = self.is_success()
        return self._observation(), float(success), success, False, {"is_success": success}

    def box_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """The box's world position and (w, x, y, z) quaternion."""
        qpos = self.data.qpos[self._box_qpos : self._box_qpos + 7]
        return qpos[:3].copy(), qpos[3:].copy()

    def hand_position(self) -> np.ndarray:
        """The hand's x, y, z in m (the point midway between the pads' centres)."""
        return self.data.qpos[self._hand_qpos[:3]].copy()

    def tactile(self, name: str) -> np.ndarray:
        """Pad ``name``'s (3, TAXELS, TAXELS) forces in N (see ``tactile_forces``)."""
        return tactile_forces(self.model, self.data, name)

    def is_success(self) -> bool:
        """The box rests upright on the table, released (no pad touches it), centred on a target to within
        ``success_tolerance`` along x and y."""
        position, _ = self.box_pose()
        on_target = np.abs(self.targets - position[:2]).max(axis=1).min() <= self.success_tolerance
        resting = (
            abs(position[2] - self.box_half_size[2]) < 0.003
            and np.linalg.norm(self.data.qvel[self._box_qvel : self._box_qvel + 3]) < 0.02
        )
        released = all(self.tactile(name)[0].sum() < 1e-3 for name in ("tactile_left", "tactile_right"))
        return bool(on_target and resting and released)

    def _observation(self) -> dict:
        hand = self.data.qpos[self._hand_qpos]
        return {
            "agent_pos": np.array([*hand[:3], hand[3] + hand[4]], np.float32),
            "pixels": {
                "front": self._render(self._camera),
                **{
                    name: tactile_image(self.tactile(name), self.tactile_full_scale_n)
                    for name in ("tactile_left", "tactile_right")
                },
            },
        }

    def render(self):
        if self._video is None:
            self._video = mujoco.Renderer(self._view_model, *self._render_size)
        return self._render(self._video)

    def _render(self, renderer: mujoco.Renderer) -> np.ndarray:
        """The front camera's frame of the current state (drawn from the sensor-less copy of the scene)."""
        self._view_data.qpos[:] = self.data.qpos
        mujoco.mj_kinematics(self._view_model, self._view_data)
        mujoco.mj_camlight(self._view_model, self._view_data)
        renderer.update_scene(self._view_data, "front", self._scene_option)
        return renderer.render().copy()

    def close(self):
        self._camera.close()
        if self._video is not None:
            self._video.close()
