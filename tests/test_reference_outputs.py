"""Losses, gradients and actions of a default-config policy and of the paper's training match the committed
artefact."""

import torch
from reference_outputs import ARTIFACT, reference_outputs
from safetensors.torch import load_file


def test_outputs_match_the_committed_reference():
    expected = load_file(str(ARTIFACT))
    got = reference_outputs()
    assert set(got) == set(expected), (
        f"outputs added {set(got) - set(expected)}, removed {set(expected) - set(got)}"
    )
    changed = [
        f"{key}: {expected[key].flatten()[:4].tolist()} -> {got[key].flatten()[:4].tolist()}"
        for key in sorted(expected)
        if not torch.allclose(got[key].to(expected[key].dtype), expected[key], rtol=1e-4, atol=1e-5)
    ]
    assert not changed, (
        "outputs changed (a default or the computation did; if deliberate, rerun "
        "PYTHONPATH=benchmarks python tests/artifacts/reference_outputs.py):\n" + "\n".join(changed)
    )
