"""Simulated tasks as LeRobot env types (``lerobot-eval --env.type=...``), with scripted experts.

Importing this package registers the gym ids; ``configs`` registers the LeRobot ``EnvConfig`` types
(imported by the package root, so LeRobot's plugin discovery registers them for every CLI).
"""

import gymnasium as gym

KITCHEN_GYM_ID = "msci/Kitchen-v0"
TACTILE_PLACE_GYM_ID = "msci/TactilePlace-v0"

if KITCHEN_GYM_ID not in gym.registry:
    gym.register(
        KITCHEN_GYM_ID, entry_point="lerobot_policy_msci.envs.kitchen:MsciKitchenEnv", max_episode_steps=450
    )
if TACTILE_PLACE_GYM_ID not in gym.registry:
    gym.register(
        TACTILE_PLACE_GYM_ID,
        entry_point="lerobot_policy_msci.envs.tactile_place:MsciTactilePlaceEnv",
        max_episode_steps=200,
    )
