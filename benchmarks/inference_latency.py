"""Can one-step msci keep up with a 30 Hz robot on this CPU? Latency of `select_action` for a
vision policy with the default network, at the sizes a LeRobot arm records.

A new chunk is generated every `n_action_steps` calls; the other calls pop the action queue. With
LeRobot's synchronous rollout a chunk call must finish within one control period (33.3 ms at 30 Hz)
for that tick to be on time.

    python benchmarks/inference_latency.py            # 100 chunks per configuration
    python benchmarks/inference_latency.py --smoke    # seconds; what the test suite runs
    python benchmarks/inference_latency.py --checkpoint outputs/train/x/checkpoints/last/pretrained_model \
        [--override --policy.num_inference_steps=4]   # a trained policy of any type; prints one line
"""

from __future__ import annotations

import argparse
import statistics
import sys
from collections.abc import Sequence
from functools import partial
from pathlib import Path

import torch
from msci_bench.latency import checkpoint_latency, measure
from msci_bench.results import bar_chart, command_line, header_lines, write_results
from msci_bench.stats import percentile
from msci_bench.tiny_policy import DEFAULT_NETWORK, TINY_NETWORK, msci_policy
from tqdm import tqdm

from lerobot_policy_msci import MsciPolicy

RESULTS = Path(__file__).parent / "results"
CONTROL_HZ = 30
# Name -> (camera (C, H, W) or None, NFE).
CONFIGS = {
    "state only, 1 NFE": (None, 1),
    "96x128 camera, 1 NFE": ((3, 96, 128), 1),
    "240x320 camera, 1 NFE": ((3, 240, 320), 1),
    "240x320 camera, 10 NFE": ((3, 240, 320), 10),
}


def make_policy(camera, nfe: int, network: dict) -> MsciPolicy:
    inputs = {"observation.state": (6,), **({"observation.images.front": camera} if camera else {})}
    return msci_policy(inputs, 6, network, num_inference_steps=nfe).eval()


def frame(camera) -> dict:
    obs = {"observation.state": torch.randn(1, 6)}
    if camera:
        obs["observation.images.front"] = torch.rand(1, *camera)
    return obs


def print_checkpoint_latency(checkpoint: Path, overrides: Sequence[str], chunks: int) -> dict:
    result = checkpoint_latency(checkpoint, overrides, chunks)
    chunk = result["chunk_ms"]
    print(
        f"select_action latency of {checkpoint} ({result['parameters']:,} parameters, batch 1, "
        f"{torch.get_num_threads()} threads, {chunks} chunks): new chunk median {statistics.median(chunk):.1f} ms, "
        f"p95 {percentile(chunk, 0.95):.1f} ms; amortised {result['amortised_ms']:.2f} ms per control step"
    )
    return result


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--smoke", action="store_true", help="a tiny run that finishes in seconds")
    parser.add_argument("--chunks", type=int, default=100)
    parser.add_argument(
        "--out", type=Path, default=None, help="results file (markdown); JSON and PNG beside it"
    )
    parser.add_argument(
        "--checkpoint",
        type=Path,
        default=None,
        help="time this trained policy (any LeRobot type) instead of the configurations",
    )
    parser.add_argument(
        "--override", action="append", default=[], help="--policy.<field>=<value>, repeatable"
    )
    args = parser.parse_args(argv)
    if args.checkpoint is not None:
        print_checkpoint_latency(args.checkpoint, args.override, args.chunks)
        return 0
    network = DEFAULT_NETWORK
    configs = CONFIGS
    if args.smoke:
        args.chunks = 2
        network = TINY_NETWORK
        configs = {k: ((3, 32, 32) if v[0] else None, v[1]) for k, v in CONFIGS.items()}
    out = args.out or RESULTS / "inference_latency" / (
        "inference_latency" + ("_smoke" if args.smoke else "") + ".md"
    )

    torch.manual_seed(0)
    raw, rows, n_params = {}, [], {}
    for name, (camera, nfe) in tqdm(configs.items(), desc="configurations"):
        policy = make_policy(camera, nfe, network)
        n_params[name] = sum(p.numel() for p in policy.parameters())
        raw[name] = measure(policy, partial(frame, camera), args.chunks)
        chunk = raw[name]["chunk_ms"]
        median, p95 = statistics.median(chunk), percentile(chunk, 0.95)
        rows.append((name, median, p95, raw[name]["amortised_ms"], p95 <= 1000 / CONTROL_HZ))

    command = command_line(__file__, argv)
    lines = header_lines(
        "select_action latency on this CPU",
        args.smoke,
        command,
        [
            f"budget: 3 warm-up + {args.chunks} chunks per configuration, batch 1, n_obs_steps 2, horizon 16, "
            "n_action_steps 8, default network unless smoke",
            "parameters: " + ", ".join(f"{k}: {v:,}" for k, v in n_params.items()),
        ],
    ) + [
        "| configuration | new chunk, median (ms) | new chunk, p95 (ms) | amortised per control step (ms) | chunk p95 within 33.3 ms (30 Hz) |",
        "|---|---|---|---|---|",
        *[f"| {n} | {m:.1f} | {p:.1f} | {a:.1f} | {'yes' if ok else 'no'} |" for n, m, p, a, ok in rows],
        "",
        "A chunk call encodes the observation history (ResNet-18 per frame) and runs UDiT1d NFE times; the",
        "other calls pop the queue. Raw per-call times are in the JSON file beside this one.",
    ]
    write_results(out, lines, {"command": command, "raw": raw})
    bar_chart(
        {n: m for n, m, *_ in rows},
        {n: (0.0, p - m) for n, m, p, *_ in rows},
        "new chunk latency (ms), median; bar to p95",
        "msci select_action, batch 1, CPU",
        out.with_suffix(".png"),
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
