"""Run under `accelerate launch --multi_gpu --num_processes 2` on CPU: AGA with DDP (gloo) against one process.

Each process trains a DDP-wrapped two-loss module on its half of a fixed global batch, with AGA inside
the module's forward as in MsciPolicy. Every process also keeps a plain copy trained on the whole batch
in a single process. After each step the DDP gradients must equal the single-process gradients and
alpha must be the same on every process. Results go to the JSON file named by argv[1] (one per rank).
"""

import copy
import json
import os
import sys

import torch
from accelerate import Accelerator
from torch import nn

from lerobot_policy_msci.aga import AdaptiveGradientAllocation


class TwoLosses(nn.Module):
    def __init__(self, mode: str):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(3, 16), nn.Tanh(), nn.Linear(16, 2))
        self.aga = AdaptiveGradientAllocation(c_init=0.9, gamma=0.5, beta=0.9, n_start=2, gradient_mode=mode)

    def forward(self, x, y):
        out = self.net(x)
        loss_fm = ((out[:, 0] - y[:, 0]) ** 2).mean()
        loss_mc = 0.05 * ((out[:, 1] - y[:, 1]) ** 2).mean()
        return self.aga(loss_fm, loss_mc, list(self.net.parameters()))


def main(out_path: str) -> None:
    accelerator = Accelerator(cpu=True)
    rank, world = accelerator.process_index, accelerator.num_processes
    generator = torch.Generator().manual_seed(0)
    x = torch.randn(8 * world, 3, generator=generator)
    y = torch.randn(8 * world, 2, generator=generator)
    results = {"world": world, "steps": []}
    for mode in ("surrogate", "reweighted_loss"):
        torch.manual_seed(1)
        model = TwoLosses(mode)
        reference = copy.deepcopy(model)
        optimizer = torch.optim.SGD(model.parameters(), lr=0.05)
        ref_optimizer = torch.optim.SGD(reference.parameters(), lr=0.05)
        ddp_model, optimizer = accelerator.prepare(model, optimizer)
        for step in range(5):
            shard = slice(rank * 8, (rank + 1) * 8)
            loss, stats = ddp_model(x[shard], y[shard])
            accelerator.backward(loss)
            ref_loss, ref_stats = reference(x, y)
            ref_loss.backward()
            grad_error = max(
                (p.grad - q.grad).abs().max().item()
                for p, q in zip(model.net.parameters(), reference.net.parameters(), strict=True)
            )
            alphas = accelerator.gather(torch.tensor([[stats["alpha1"], stats["aga_c"]]])).tolist()
            results["steps"].append(
                {
                    "mode": mode,
                    "step": step,
                    "grad_error": grad_error,
                    "alpha1": stats["alpha1"],
                    "ref_alpha1": ref_stats["alpha1"],
                    "branch_pcgrad": stats["aga_pcgrad"],
                    "alphas_all_ranks": alphas,
                }
            )
            optimizer.step()
            optimizer.zero_grad()
            ref_optimizer.step()
            ref_optimizer.zero_grad()
    with open(out_path.replace("RANK", str(rank)), "w") as f:
        json.dump(results, f)
    # Leave without tearing gloo down: the gather above was the last collective. Its teardown is flaky on a
    # loaded CPU machine: exiting with the group alive once aborted in gloo's threads ("terminate called
    # without an active exception"), and destroying it first (barrier + destroy_process_group) once hung
    # for the test's full 300 s after both ranks had written their results (pytorch/pytorch#75097).
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)


if __name__ == "__main__":
    main(sys.argv[1])
