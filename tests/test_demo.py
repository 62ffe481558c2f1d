"""`make demo`'s script, end to end at a size that proves nothing: it records, trains with lerobot-train,
evaluates with lerobot-eval and prints p1..p4 and the latency."""

import os
import re
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).parents[1]


def test_demo_script_runs_every_stage_and_prints_the_results(tmp_path):
    env = {
        **os.environ,
        "PATH": f"{Path(sys.executable).parent}:{os.environ['PATH']}",
        "OUT": str(tmp_path / "demo"),
        "DEMO_EPISODES": "1",
        "STEPS": "2",
        "EVAL_EPISODES": "1",
        "EPISODE_LENGTH": "16",
        "LATENCY_CHUNKS": "2",
        "DEMO_SUBTASKS": "light switch,kettle",
    }
    proc = subprocess.run(
        ["bash", str(REPO / "examples" / "demo.sh")],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    log = proc.stdout + proc.stderr
    assert proc.returncode == 0, log[-5000:]
    for stage in (
        "1/4 recording",
        "2/4 training msci for 2 steps",
        "3/4 evaluating 1 episodes",
        "4/4 results",
    ):
        assert stage in log
    # LeRobot's torchcodec traceback (no FFmpeg here) is one line in each process (the plugin's filter).
    assert "[start of libtorchcodec loading traceback]" not in log
    # DEMO_SUBTASKS reaches the recorder, which counts the kept demos per subtask.
    assert "kept 1 episodes" in log and "; light switch: 1" in log
    # The default task asks for one subtask, so only p1 is printed.
    assert "completing at least k of 1 subtask(s)" in log
    assert re.search(r"p1=\d\.\d{3}\n", log) and "p2=" not in log
    assert re.search(r"new chunk median \d+\.\d ms, p95 \d+\.\d ms", log)
    assert (
        tmp_path / "demo" / "train" / "checkpoints" / "last" / "pretrained_model" / "model.safetensors"
    ).is_file()
