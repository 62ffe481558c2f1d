"""The MuJoCo scene of the simulated arm: a 5-joint arm with a parallel gripper, SO-101's joint names,
a table with a cube, a fixed front camera and a wrist camera."""

from __future__ import annotations

# SO-101's motor names, so that datasets and policies look like a real SO-101's.
JOINTS = ("shoulder_pan", "shoulder_lift", "elbow_flex", "wrist_flex", "wrist_roll", "gripper")
# Joint ranges in degrees (the gripper in percent closed), as LeRobot's SO-101 reports them.
JOINT_RANGES = {
    "shoulder_pan": (-110.0, 110.0),
    "shoulder_lift": (-100.0, 100.0),
    "elbow_flex": (-100.0, 100.0),
    "wrist_flex": (-100.0, 100.0),
    "wrist_roll": (-150.0, 150.0),
    "gripper": (0.0, 100.0),
}
HOME = {
    "shoulder_pan": 0.0,
    "shoulder_lift": -30.0,
    "elbow_flex": 60.0,
    "wrist_flex": 30.0,
    "wrist_roll": 0.0,
    "gripper": 20.0,
}
CAMERAS = ("front", "wrist")
GRIPPER_OPENING_M = 0.03  # finger travel at gripper = 0 (open); 100 is closed

SCENE_XML = """
<mujoco model="msci_sim_arm">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" gravity="0 0 -9.81"/>
  <visual><global offwidth="640" offheight="480"/><quality shadowsize="0"/></visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1=".8 .8 .8" rgb2=".6 .6 .6" width="64" height="64"/>
    <material name="grid" texture="grid" texrepeat="4 4"/>
  </asset>
  <default>
    <joint damping="2" armature="0.01"/>
    <geom contype="1" conaffinity="1" friction="1 0.05 0.01"/>
    <!-- Links do not collide (no self-collision to fight); the fingers, the cube and the table do. -->
    <default class="link"><geom contype="0" conaffinity="0"/></default>
    <position kp="40" forcerange="-30 30"/>
  </default>
  <worldbody>
    <light pos="0 -0.5 1.5" dir="0 0.3 -1" castshadow="false"/>
    <geom name="table" type="plane" size="0.6 0.6 0.01" material="grid"/>
    <camera name="front" pos="0.15 -0.45 0.35" xyaxes="1 0 0 0 0.55 0.83" fovy="60"/>
    <body name="cube" pos="0.25 0 0.02">
      <freejoint name="cube"/>
      <geom name="cube" type="box" size="0.02 0.02 0.02" rgba="0.9 0.2 0.2 1" mass="0.05"/>
    </body>
    <body name="base" pos="0 0 0.02">
      <geom class="link" type="cylinder" size="0.05 0.02" rgba="0.2 0.2 0.2 1"/>
      <body name="shoulder" pos="0 0 0.04">
        <joint name="shoulder_pan" axis="0 0 1" range="-1.92 1.92"/>
        <geom class="link" type="cylinder" size="0.03 0.03" rgba="0.9 0.6 0.1 1"/>
        <body name="upper_arm" pos="0 0 0.04">
          <joint name="shoulder_lift" axis="0 1 0" range="-1.75 1.75"/>
          <geom class="link" type="capsule" fromto="0 0 0 0.12 0 0" size="0.018" rgba="0.9 0.6 0.1 1"/>
          <body name="forearm" pos="0.12 0 0">
            <joint name="elbow_flex" axis="0 1 0" range="-1.75 1.75"/>
            <geom class="link" type="capsule" fromto="0 0 0 0.12 0 0" size="0.015" rgba="0.9 0.6 0.1 1"/>
            <body name="wrist" pos="0.12 0 0">
              <joint name="wrist_flex" axis="0 1 0" range="-1.75 1.75"/>
              <geom class="link" type="capsule" fromto="0 0 0 0.04 0 0" size="0.013" rgba="0.2 0.2 0.2 1"/>
              <body name="hand" pos="0.04 0 0">
                <joint name="wrist_roll" axis="1 0 0" range="-2.62 2.62"/>
                <geom class="link" type="box" size="0.01 0.03 0.01" rgba="0.2 0.2 0.2 1"/>
                <camera name="wrist" pos="0 0 0.025" xyaxes="0 -1 0 0.3 0 1" fovy="75"/>
                <body name="finger_left" pos="0.03 0.03 0">
                  <joint name="finger_left" type="slide" axis="0 -1 0" range="0 0.03"/>
                  <geom type="box" size="0.02 0.004 0.01" rgba="0.8 0.8 0.8 1"/>
                </body>
                <body name="finger_right" pos="0.03 -0.03 0">
                  <joint name="finger_right" type="slide" axis="0 1 0" range="0 0.03"/>
                  <geom type="box" size="0.02 0.004 0.01" rgba="0.8 0.8 0.8 1"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <equality>
    <joint joint1="finger_left" joint2="finger_right" polycoef="0 1 0 0 0"/>
  </equality>
  <actuator>
    <position name="shoulder_pan" joint="shoulder_pan" ctrlrange="-1.92 1.92"/>
    <position name="shoulder_lift" joint="shoulder_lift" ctrlrange="-1.75 1.75"/>
    <position name="elbow_flex" joint="elbow_flex" ctrlrange="-1.75 1.75"/>
    <position name="wrist_flex" joint="wrist_flex" ctrlrange="-1.75 1.75"/>
    <position name="wrist_roll" joint="wrist_roll" ctrlrange="-2.62 2.62"/>
    <position name="gripper" joint="finger_left" ctrlrange="0 0.03" kp="200"/>
  </actuator>
</mujoco>
"""
