"""Reference outputs of a default-config msci policy and of the paper's training (AGA, L_MC summed over j):
losses, gradients and actions, pinned as an artefact.

    PYTHONPATH=benchmarks python tests/artifacts/reference_outputs.py   # after a deliberate change

rewrites reference_outputs.safetensors (benchmarks/ on the path: the policy comes from msci_bench's builder).

tests/test_reference_outputs.py recomputes them and compares, so that a changed default (a loss weight, the
consistency share, the optimizer's betas, the codebook) or a changed computation fails a test instead of
showing up only in a benchmark, as LeRobot's test_backward_compatibility does for its policies.
"""

from __future__ import annotations

from pathlib import Path

import torch
from safetensors.torch import save_file

ARTIFACT = Path(__file__).with_name("reference_outputs.safetensors")
STATE, CAM = "observation.state", "observation.images.cam"
TRAINING_STEPS = 2


def reference_outputs() -> dict[str, torch.Tensor]:
    """The defaults' outputs, and the paper's training's with their keys prefixed "paper."."""
    from msci_bench.tiny_policy import PAPER_TRAINING

    paper = {f"paper.{key}": value for key, value in policy_outputs(**PAPER_TRAINING).items()}
    return {**policy_outputs(), **paper}


def policy_outputs(**overrides) -> dict[str, torch.Tensor]:
    """Everything but the features and ``overrides`` is MsciConfig's default; all randomness is seeded."""
    from msci_bench.tiny_policy import DEFAULT_NETWORK, msci_policy

    torch.manual_seed(0)
    policy = msci_policy({STATE: (4,), CAM: (3, 32, 32)}, 2, DEFAULT_NETWORK, **overrides).train()
    config = policy.config
    optimizer = config.get_optimizer_preset().build(policy.get_optim_params())
    batch = {
        STATE: torch.randn(8, config.n_obs_steps, 4),
        CAM: torch.rand(8, config.n_obs_steps, 3, 32, 32),
        "action": torch.rand(8, config.horizon, 2) * 2 - 1,
    }
    out = {}
    for step in range(TRAINING_STEPS):
        loss, info = policy.forward(batch)
        optimizer.zero_grad()
        loss.backward()
        out[f"step{step}.loss"] = loss.detach()
        for name, value in info.items():
            out[f"step{step}.{name}"] = torch.tensor(value)
        for name, module in (("velocity", policy.model.velocity), ("obs_encoder", policy.model.obs_encoder)):
            grads = [p.grad.flatten() for p in module.parameters() if p.grad is not None]
            out[f"step{step}.grad_norm.{name}"] = torch.cat(grads).norm()
        optimizer.step()
        policy.update()
    policy.eval()
    torch.manual_seed(1)
    out["actions"] = torch.stack(
        [
            policy.select_action({STATE: batch[STATE][:2, -1], CAM: batch[CAM][:2, -1]})
            for _ in range(config.n_action_steps + 1)
        ]
    )
    return out


if __name__ == "__main__":
    save_file({key: value.contiguous() for key, value in reference_outputs().items()}, str(ARTIFACT))
    print(f"wrote {ARTIFACT}")
