"""Every fault of benchmarks/faults.py, through the path a user takes, works or gets an error that names it."""

import re

import faults
import pytest


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    return tmp_path_factory.mktemp("faults")


@pytest.mark.parametrize("name", list(faults.CASES))
def test_fault_gets_a_named_error_or_works(name, work):
    case = faults.CASES[name]
    outcome = case.run(work)
    assert outcome.worked == case.should_work, outcome.detail
    assert re.search(case.expect, outcome.detail), outcome.detail


def test_results_table_lists_every_case(tmp_path, work):
    out = tmp_path / "faults.md"
    assert (
        faults.main(
            ["--cases", "missing_feature", "colliding_keys", "--work-dir", str(work), "--out", str(out)]
        )
        == 0
    )
    text = out.read_text()
    assert (
        "| missing_feature | no image in the observation | pre-processor + select_action | error: KeyError"
        in text
    )
    assert "| colliding_keys |" in text and "| yes |" in text
