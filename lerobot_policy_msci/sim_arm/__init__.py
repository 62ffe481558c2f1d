"""A simulated arm and a scripted leader, registered as LeRobot Robot and Teleoperator types."""

from .config_msci_sim_arm import MsciScriptedLeaderConfig, MsciSimArmConfig, MujocoCameraConfig
from .msci_sim_arm import MsciScriptedLeader, MsciSimArm

__all__ = [
    "MsciScriptedLeader",
    "MsciScriptedLeaderConfig",
    "MsciSimArm",
    "MsciSimArmConfig",
    "MujocoCameraConfig",
]
