"""The Gaussian codebook prior of the MSCI paper.

A fixed set of noise samples drawn once from N(0, I) with a seed. Noise for the consistency
targets and for inference is drawn from this set, which avoids the occasional low-probability
draw that degrades a one-step sample. The entries are a persistent buffer, so they are saved in
``model.safetensors`` and the same codebook is used after loading.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn


class GaussianCodebook(nn.Module):
    def __init__(self, size: int, sample_shape: tuple[int, ...], seed: int):
        """``size`` = 0 disables the codebook: ``sample`` then draws fresh Gaussian noise."""
        super().__init__()
        if size < 0:
            raise ValueError(f"codebook size must be >= 0, got {size}")
        self.size = size
        self.sample_shape = tuple(sample_shape)
        generator = torch.Generator().manual_seed(seed)
        entries = torch.randn((size, *self.sample_shape), generator=generator)
        self.register_buffer("entries", entries)

    def sample(self, batch_size: int, generator: torch.Generator | None = None) -> Tensor:
        """Noise of shape (batch_size, *sample_shape) on the codebook's device."""
        device = self.entries.device
        if self.size == 0:
            return torch.randn(
                (batch_size, *self.sample_shape),
                generator=generator,
                device=generator.device if generator is not None else device,
            ).to(device)
        index = torch.randint(
            0,
            self.size,
            (batch_size,),
            generator=generator,
            device=generator.device if generator is not None else device,
        )
        return self.entries[index.to(device)]
