"""`select_action` latency of any LeRobot policy with an action queue: batch 1, on the CPU."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from pathlib import Path

import torch
from lerobot.policies.factory import get_policy_class

from msci_bench.overrides import pretrained_policy_config


def measure(policy, make_frame: Callable[[], dict], chunks: int) -> dict:
    """Per-call select_action times of any LeRobot policy with an action queue, in ms: the calls that
    generate a new chunk and the ones that pop the queue, after 3 warm-up chunks."""
    chunk_ms, queue_ms = [], []
    policy.reset()
    with torch.inference_mode():
        for _ in range(3):  # warm-up chunks
            for _ in range(policy.config.n_action_steps):
                policy.select_action(make_frame())
        for _ in range(chunks):
            for call in range(policy.config.n_action_steps):
                obs = make_frame()
                start = time.perf_counter()
                policy.select_action(obs)
                elapsed = (time.perf_counter() - start) * 1000
                (chunk_ms if call == 0 else queue_ms).append(elapsed)
    n = policy.config.n_action_steps
    return {
        "chunk_ms": chunk_ms,
        "queue_ms": queue_ms,
        "amortised_ms": (sum(chunk_ms) + sum(queue_ms)) / (len(chunk_ms) * n),
    }


def load_checkpoint(checkpoint: Path, overrides: Sequence[str] = ()):
    """Any LeRobot policy from a ``pretrained_model`` folder, in eval mode on the CPU, with
    ``--policy.<field>=<value>`` overrides applied as lerobot-eval applies them."""
    cfg = pretrained_policy_config(checkpoint, overrides)
    cfg.device = "cpu"
    return get_policy_class(cfg.type).from_pretrained(checkpoint, config=cfg).eval()


def checkpoint_latency(checkpoint: Path, overrides: Sequence[str], chunks: int) -> dict:
    """select_action times of a trained policy, batch 1, on random observations of its input shapes."""
    policy = load_checkpoint(checkpoint, overrides)
    shapes = {key: tuple(ft.shape) for key, ft in policy.config.input_features.items()}
    generator = torch.Generator().manual_seed(0)
    result = measure(
        policy, lambda: {k: torch.rand(1, *s, generator=generator) for k, s in shapes.items()}, chunks
    )
    result["parameters"] = sum(p.numel() for p in policy.parameters())
    return result
