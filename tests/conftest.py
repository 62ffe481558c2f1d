import os

import pytest

# Nothing in the suite may reach the hub.
os.environ.setdefault("HF_HUB_OFFLINE", "1")
# MuJoCo renders headless through EGL (Mesa's llvmpipe on a machine without a GPU).
os.environ.setdefault("MUJOCO_GL", "egl")


@pytest.fixture(scope="session")
def state_image_dataset(tmp_path_factory):
    from msci_bench.toy_dataset import make_state_image_dataset

    root = tmp_path_factory.mktemp("datasets") / "state_image"
    return make_state_image_dataset(root)
