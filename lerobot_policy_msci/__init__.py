"""lerobot_policy_msci: the MSCI one-step shortcut policy as a LeRobot plugin.

Importing the package registers the ``msci`` policy type, the ``msci_sim_arm`` robot type, the
``msci_scripted_leader`` teleoperator type, the ``msci_mujoco`` camera type and the ``msci_kitchen``
env type with LeRobot; LeRobot's
plugin discovery imports it in every CLI for each installed distribution named ``lerobot_policy_*``.
It also shortens LeRobot's torchcodec warning to one line (``torchcodec_warning``).
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("lerobot_policy_msci")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"

from .configuration_msci import MsciConfig
from .envs.configs import MsciKitchenEnvConfig  # noqa: F401  (registers the env types)
from .modeling_msci import MsciPolicy
from .processor_msci import make_msci_pre_post_processors
from .sim_arm import MsciScriptedLeaderConfig, MsciSimArmConfig, MujocoCameraConfig  # noqa: F401  (registers them)
from .torchcodec_warning import shorten_torchcodec_warning

shorten_torchcodec_warning()

__all__ = ["MsciConfig", "MsciPolicy", "make_msci_pre_post_processors", "__version__"]
