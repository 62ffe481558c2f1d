"""The benchmark commands run in a tiny smoke mode and produce their tables (no timing is asserted)."""

import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parents[1] / "benchmarks"))

import aga_step_cost  # noqa: E402


def test_aga_step_cost_smoke_writes_a_table(tmp_path):
    out = tmp_path / "aga.md"
    assert aga_step_cost.main(["--smoke", "--out", str(out)]) == 0
    text = out.read_text()
    assert "| method | median step (ms) | p95 step (ms) | x sum of losses |" in text
    for method in aga_step_cost.METHODS:
        assert f"| {method} |" in text
    assert "smoke run: not a measurement" in text
    raw = json.loads(out.with_suffix(".json").read_text())["raw_step_seconds"]
    assert set(raw) == set(aga_step_cost.METHODS) and all(len(v) == 2 for v in raw.values())


def test_example_aga_loop_runs():
    import runpy

    runpy.run_path(str(Path(__file__).parents[1] / "examples" / "aga_any_training_loop.py"))
