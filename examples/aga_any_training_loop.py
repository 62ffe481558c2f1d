"""AGA outside LeRobot: combine two losses of any torch model.

    python examples/aga_any_training_loop.py

A small network fits two targets at once; the second loss is much smaller than the first, the
situation AGA is meant for. The script prints the AGA weights as training goes.
"""

import torch
from torch import nn
from tqdm import trange

from lerobot_policy_msci.aga import AdaptiveGradientAllocation

torch.manual_seed(0)
model = nn.Sequential(nn.Linear(4, 64), nn.Tanh(), nn.Linear(64, 2))
optimizer = torch.optim.AdamW(model.parameters(), lr=1e-3)
aga = AdaptiveGradientAllocation(c_init=1.0, gamma=0.5, beta=0.9, n_start=50)

for _ in (bar := trange(300, desc="training")):
    x = torch.randn(128, 4)
    out = model(x)
    loss_main = ((out[:, 0] - x[:, 0].sin()) ** 2).mean()
    loss_small = 0.01 * ((out[:, 1] - x[:, 1] * x[:, 2]) ** 2).mean()
    loss, stats = aga(loss_main, loss_small, list(model.parameters()))
    loss.backward()  # the gradients are now alpha1 * g1 + alpha2 * g2
    optimizer.step()
    optimizer.zero_grad()
    bar.set_postfix(alpha1=f"{stats['alpha1']:.3f}", c=f"{stats['aga_c']:.3f}", loss=f"{loss.item():.4f}")

print(
    f"final: loss_main={loss_main.item():.4f} loss_small={loss_small.item():.5f} "
    f"alpha1={stats['alpha1']:.3f} alpha2={stats['alpha2']:.3f} c={stats['aga_c']:.3f}"
)
