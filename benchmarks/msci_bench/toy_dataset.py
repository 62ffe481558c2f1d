"""The offline toy LeRobotDataset of examples/make_toy_dataset.py, for the benchmarks and the tests. The example
stays a script a user runs on its own; read from its file here, it needs no change to the import path."""

from __future__ import annotations

import runpy
from pathlib import Path

EXAMPLE = Path(__file__).parents[2] / "examples" / "make_toy_dataset.py"

make_state_image_dataset = runpy.run_path(str(EXAMPLE))["make_state_image_dataset"]
