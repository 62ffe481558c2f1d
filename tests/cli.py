"""Running the real LeRobot and plugin console scripts from the tests."""

import subprocess
import sys
from pathlib import Path

BIN = Path(sys.executable).parent


def run_cli(name: str, args: list[str], cwd: Path, env: dict) -> str:
    """Run console script ``name``; fail the test with the output's tail unless it exits 0."""
    proc = subprocess.run([str(BIN / name), *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=600)
    log = proc.stdout + proc.stderr
    assert proc.returncode == 0, f"{name} failed:\n{log[-5000:]}"
    return log
