"""UDiT1d: a U-shaped 1-D diffusion transformer over an action chunk.

One token per ``actions_per_token`` consecutive time steps of the chunk (one by default, as in the
paper). The blocks are DiT blocks (self-attention with rotary position encoding, then an MLP), each
conditioned by adaLN-Zero on the sum of embeddings of the flow time t, the step size d and the
observation features. The network is U-shaped in the U-ViT sense: each encoder block's output is
carried by a long skip connection to its mirror decoder block, which fuses it with a linear layer.
The output projection is zero-initialised, so training starts from v = 0.

This is the architecture of the authors' earlier UDiT1d without its sliding decoder, as the
MSCI paper uses it; no public code exists, so this is a clean implementation of that
description.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F  # noqa: N812
from torch import Tensor, nn


def sinusoidal_embedding(x: Tensor, dim: int, max_period: float = 10000.0) -> Tensor:
    """Sinusoidal features of a (B,) tensor of scalars in [0, 1], scaled by 1000 first so that
    the fine differences between flow times and step sizes are resolved."""
    half = dim // 2
    freqs = torch.exp(-math.log(max_period) * torch.arange(half, device=x.device, dtype=torch.float32) / half)
    args = 1000.0 * x.float()[:, None] * freqs[None]
    emb = torch.cat([torch.cos(args), torch.sin(args)], dim=-1)
    if dim % 2:
        emb = F.pad(emb, (0, 1))
    return emb


class ScalarEmbedding(nn.Module):
    """Sinusoidal features followed by an MLP, for t and for d."""

    def __init__(self, hidden_dim: int, frequency_dim: int = 256):
        super().__init__()
        self.frequency_dim = frequency_dim
        self.mlp = nn.Sequential(
            nn.Linear(frequency_dim, hidden_dim), nn.SiLU(), nn.Linear(hidden_dim, hidden_dim)
        )

    def forward(self, x: Tensor) -> Tensor:
        return self.mlp(sinusoidal_embedding(x, self.frequency_dim))


def rotary_tables(
    length: int, head_dim: int, device: torch.device, base: float = 10000.0
) -> tuple[Tensor, Tensor]:
    """cos and sin tables of shape (length, head_dim) for rotary position encoding."""
    inv_freq = 1.0 / (base ** (torch.arange(0, head_dim, 2, device=device, dtype=torch.float32) / head_dim))
    angles = torch.arange(length, device=device, dtype=torch.float32)[:, None] * inv_freq[None]
    angles = torch.cat([angles, angles], dim=-1)
    return angles.cos(), angles.sin()


def apply_rotary(x: Tensor, cos: Tensor, sin: Tensor) -> Tensor:
    """Rotate (B, heads, L, head_dim) queries or keys by their position."""
    first, second = x.chunk(2, dim=-1)
    rotated = torch.cat([-second, first], dim=-1)
    return x * cos.to(x.dtype) + rotated * sin.to(x.dtype)


class RotarySelfAttention(nn.Module):
    def __init__(self, hidden_dim: int, num_heads: int, dropout: float):
        super().__init__()
        self.num_heads = num_heads
        self.qkv = nn.Linear(hidden_dim, 3 * hidden_dim)
        self.proj = nn.Linear(hidden_dim, hidden_dim)
        self.dropout = dropout

    def forward(self, x: Tensor, cos: Tensor, sin: Tensor) -> Tensor:
        b, length, width = x.shape
        q, k, v = (
            self.qkv(x).reshape(b, length, 3, self.num_heads, width // self.num_heads).permute(2, 0, 3, 1, 4)
        )
        q, k = apply_rotary(q, cos, sin), apply_rotary(k, cos, sin)
        out = F.scaled_dot_product_attention(q, k, v, dropout_p=self.dropout if self.training else 0.0)
        return self.proj(out.transpose(1, 2).reshape(b, length, width))


def modulate(x: Tensor, shift: Tensor, scale: Tensor) -> Tensor:
    return x * (1 + scale[:, None]) + shift[:, None]


class DiTBlock(nn.Module):
    """Self-attention and MLP, each with adaLN-Zero: shift, scale and a gate from the
    conditioning vector, the gate initialised to zero so each block starts as the identity."""

    def __init__(self, hidden_dim: int, num_heads: int, mlp_ratio: float, dropout: float):
        super().__init__()
        self.norm1 = nn.LayerNorm(hidden_dim, elementwise_affine=False, eps=1e-6)
        self.attn = RotarySelfAttention(hidden_dim, num_heads, dropout)
        self.norm2 = nn.LayerNorm(hidden_dim, elementwise_affine=False, eps=1e-6)
        mlp_dim = int(hidden_dim * mlp_ratio)
        self.mlp = nn.Sequential(
            nn.Linear(hidden_dim, mlp_dim),
            nn.GELU(approximate="tanh"),
            nn.Dropout(dropout),
            nn.Linear(mlp_dim, hidden_dim),
        )
        self.ada_ln = nn.Sequential(nn.SiLU(), nn.Linear(hidden_dim, 6 * hidden_dim))
        nn.init.zeros_(self.ada_ln[-1].weight)
        nn.init.zeros_(self.ada_ln[-1].bias)

    def forward(self, x: Tensor, cond: Tensor, cos: Tensor, sin: Tensor) -> Tensor:
        shift1, scale1, gate1, shift2, scale2, gate2 = self.ada_ln(cond).chunk(6, dim=-1)
        x = x + gate1[:, None] * self.attn(modulate(self.norm1(x), shift1, scale1), cos, sin)
        return x + gate2[:, None] * self.mlp(modulate(self.norm2(x), shift2, scale2))


def check_udit1d_sizes(hidden_dim: int, num_heads: int, actions_per_token: int) -> None:
    """Raise if the sizes cannot build a UDiT1d: RoPE rotates pairs of channels, so heads need an even size."""
    if actions_per_token < 1:
        raise ValueError(f"actions_per_token must be >= 1, got {actions_per_token}")
    if num_heads < 1 or hidden_dim % num_heads or (hidden_dim // num_heads) % 2:
        raise ValueError(
            f"hidden_dim={hidden_dim} must split over num_heads={num_heads} into heads of an even size (RoPE)"
        )


class UDiT1d(nn.Module):
    """v(x_t, t, d | obs) for action chunks x_t of shape (B, horizon, action_dim).

    ``num_encoder_layers`` encoder blocks, one middle block and as many decoder blocks, with a
    long skip from encoder block i to decoder block (n − 1 − i). With ``actions_per_token`` = p, each
    token carries p consecutive actions (the horizon must be a multiple of p), which divides the cost
    of every block by about p.
    """

    def __init__(
        self,
        action_dim: int,
        cond_dim: int,
        hidden_dim: int = 256,
        num_heads: int = 8,
        num_encoder_layers: int = 3,
        mlp_ratio: float = 4.0,
        dropout: float = 0.0,
        actions_per_token: int = 1,
    ):
        super().__init__()
        check_udit1d_sizes(hidden_dim, num_heads, actions_per_token)
        self.action_dim = action_dim
        self.actions_per_token = actions_per_token
        self.head_dim = hidden_dim // num_heads
        self.input_proj = nn.Linear(action_dim * actions_per_token, hidden_dim)
        self.time_embed = ScalarEmbedding(hidden_dim)
        self.step_size_embed = ScalarEmbedding(hidden_dim)
        self.cond_proj = nn.Sequential(
            nn.Linear(cond_dim, hidden_dim), nn.SiLU(), nn.Linear(hidden_dim, hidden_dim)
        )

        def block() -> DiTBlock:
            return DiTBlock(hidden_dim, num_heads, mlp_ratio, dropout)

        self.encoder = nn.ModuleList([block() for _ in range(num_encoder_layers)])
        self.middle = block()
        self.decoder = nn.ModuleList([block() for _ in range(num_encoder_layers)])
        self.skip_fuse = nn.ModuleList(
            [nn.Linear(2 * hidden_dim, hidden_dim) for _ in range(num_encoder_layers)]
        )

        self.final_norm = nn.LayerNorm(hidden_dim, elementwise_affine=False, eps=1e-6)
        self.final_ada_ln = nn.Sequential(nn.SiLU(), nn.Linear(hidden_dim, 2 * hidden_dim))
        self.output_proj = nn.Linear(hidden_dim, action_dim * actions_per_token)
        for layer in (self.final_ada_ln[-1], self.output_proj):
            nn.init.zeros_(layer.weight)
            nn.init.zeros_(layer.bias)

    def forward(self, x: Tensor, t: Tensor, d: Tensor, obs_cond: Tensor) -> Tensor:
        if x.dim() != 3 or x.shape[-1] != self.action_dim:
            raise ValueError(
                f"UDiT1d expects x of shape (B, horizon, {self.action_dim}), got {tuple(x.shape)}"
            )
        batch_size, horizon, _ = x.shape
        if horizon % self.actions_per_token:
            raise ValueError(
                f"UDiT1d: horizon {horizon} is not a multiple of actions_per_token={self.actions_per_token}"
            )
        n_tokens = horizon // self.actions_per_token
        cond = self.time_embed(t) + self.step_size_embed(d) + self.cond_proj(obs_cond)
        cos, sin = rotary_tables(n_tokens, self.head_dim, x.device)
        h = self.input_proj(x.reshape(batch_size, n_tokens, -1))
        skips = []
        for blk in self.encoder:
            h = blk(h, cond, cos, sin)
            skips.append(h)
        h = self.middle(h, cond, cos, sin)
        for blk, fuse in zip(self.decoder, self.skip_fuse, strict=True):
            h = fuse(torch.cat([h, skips.pop()], dim=-1))
            h = blk(h, cond, cos, sin)
        shift, scale = self.final_ada_ln(cond).chunk(2, dim=-1)
        out = self.output_proj(modulate(self.final_norm(h), shift, scale))
        return out.reshape(batch_size, horizon, self.action_dim)
