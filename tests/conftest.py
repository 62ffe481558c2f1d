import os
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
sys.path.insert(0, str(Path(__file__).parents[1] / "examples"))
# Nothing in the suite may reach the hub.
os.environ.setdefault("HF_HUB_OFFLINE", "1")
# MuJoCo renders headless through EGL (Mesa's llvmpipe on a machine without a GPU).
os.environ.setdefault("MUJOCO_GL", "egl")


@pytest.fixture(scope="session")
def state_image_dataset(tmp_path_factory):
    from make_toy_dataset import make_state_image_dataset

    root = tmp_path_factory.mktemp("datasets") / "state_image"
    return make_state_image_dataset(root)
