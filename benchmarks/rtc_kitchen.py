"""Real-Time Chunking against synchronous inference on one-subtask Kitchen, under an inference delay.

    python benchmarks/rtc_kitchen.py --variant one_obs --seeds 0 1 2 --step 2800 --work-dir /tmp/msci_work/ema3
    python benchmarks/rtc_kitchen.py --smoke      # a minute or two; what the test suite runs

The checkpoints are those of `benchmarks/learning_curve.py` (same --work-dir; RTC needs `n_obs_steps=1`, the
`one_obs` variant). Each is run under every engine and every delay of 0, 1, 3 and 6 control periods, on the
same evaluation episodes (seeds 500,000 + 1,000 x training seed + episode, never used to choose anything).

Time is simulated, so that the numbers do not depend on this machine's load: the env advances one control
period per tick, and a chunk asked for at tick t is ready at tick t + delay. What each engine does meanwhile
follows LeRobot 0.6.1's rollout engines, whose queue (`ActionQueue`) and prefix padding this loop reuses:
- sync (`--inference.type=sync`): the control loop blocks while a chunk is generated, so `delay` ticks pass
  with no new command (the actuators keep the last one: MuJoCo keeps `ctrl`) and the chunk starts from an
  observation `delay` ticks old; a chunk executes `n_action_steps` actions.
- rtc (`--inference.type=rtc`): a background thread generates a chunk whenever at most `queue_threshold`
  actions are queued (LeRobot's default of 30 exceeds msci's 16-action chunks, so chunks follow each other
  back to back) while the robot executes the previous chunk's actions; the new chunk's
  first actions, those the delay used up, are dropped, and its prefix is guided toward the previous chunk's
  left-over. LeRobot measures the delay as the inference latency rounded up to whole periods, so an added
  delay of k periods is k + 1 periods under rtc (the chunk's own few milliseconds round up to one period).
  A tick with an empty queue sends nothing.

Reports, per engine and delay: Kitchen success (p1), the ticks with no new command, and the jump between
consecutive executed actions (L2 norm in the env's action units) where a new chunk takes over against inside
a chunk. Writes `<out>.md`, `<out>.json` and PNG plots.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import learning_curve
import numpy as np
import torch
from lerobot.envs.utils import preprocess_observation
from lerobot.policies import make_pre_post_processors
from lerobot.policies.rtc import ActionQueue
from lerobot.policies.rtc.configuration_rtc import RTCConfig
from lerobot.rollout.inference.rtc import _normalize_prev_actions_length
from msci_bench.results import command_line, header_lines, line_chart, write_results
from msci_bench.stats import mean_p95, mean_std, one_sided_fisher_p
from msci_bench.tasks import TASKS
from tqdm import tqdm

from lerobot_policy_msci import MsciPolicy
from lerobot_policy_msci.envs.configs import MsciKitchenEnvConfig
from lerobot_policy_msci.envs.kitchen import DEFAULT_ACTION_MODE

OUT = Path(__file__).parent / "results" / "rtc_kitchen" / "rtc_kitchen.md"
DELAYS = (0, 1, 3, 6)
EVAL_SEED = 500_000
# LeRobot's RTCConfig default; the test suite's sim-arm run uses 8.
EXECUTION_HORIZON = 10


@dataclass(frozen=True)
class Engine:
    description: str
    rtc: bool  # LeRobot's RTC queue and timing; else the sync engine's
    guided: bool = True  # rtc: the prefix guided toward the left-over (else plain chunks replace the queue)
    n_action_steps: int | None = None  # sync: actions executed per chunk (None: the checkpoint's)
    num_inference_steps: int | None = None  # None: the checkpoint's
    # rtc: a chunk is asked for when at most this many actions are queued (`--inference.queue_threshold`;
    # LeRobot's 30 exceeds msci's 16-action chunk, so chunks follow each other back to back).
    queue_threshold: int = 30
    execution_horizon: int = EXECUTION_HORIZON  # rtc: `--inference.rtc.execution_horizon`


ENGINES = {
    "sync": Engine("sync, the checkpoint's n_action_steps (a new chunk every tick)", rtc=False),
    "sync_chunk8": Engine("sync, 8 actions of each chunk", rtc=False, n_action_steps=8),
    "rtc": Engine("rtc, guided prefix, 1 NFE", rtc=True),
    "rtc_unguided": Engine("rtc's queue and timing with unguided chunks: what guidance adds", True, False),
    "rtc_4nfe": Engine("rtc, guided prefix, 4 Euler steps", rtc=True, num_inference_steps=4),
    "rtc_every8": Engine(
        "rtc asking for a chunk when 8 actions are left (queue_threshold=8, execution_horizon=8)",
        rtc=True,
        queue_threshold=8,
        execution_horizon=8,
    ),
}


@dataclass
class Episodes:
    successes: list[bool] = dataclasses.field(default_factory=list)
    ticks: int = 0
    idle_ticks: int = 0
    boundary_jumps: list[float] = dataclasses.field(default_factory=list)
    inside_jumps: list[float] = dataclasses.field(default_factory=list)
    chunks: int = 0
    p1_per_seed: list[float] = dataclasses.field(default_factory=list)

    def summary(self) -> dict:
        return {
            "episodes": len(self.successes),
            "successes": sum(self.successes),
            "p1": sum(self.successes) / len(self.successes),
            "p1_per_seed": self.p1_per_seed,
            "ticks": self.ticks,
            "idle_ticks": self.idle_ticks,
            "idle_fraction": self.idle_ticks / self.ticks,
            "chunks": self.chunks,
            "boundary_jump": mean_p95(self.boundary_jumps),
            "inside_jump": mean_p95(self.inside_jumps),
        }


class KitchenBatch:
    """A batch of one-subtask Kitchen episodes stepped in lockstep; a finished episode's env stops."""

    def __init__(self, seeds: list[int], episode_length: int):
        config = MsciKitchenEnvConfig(num_subtasks=1, episode_length=episode_length)  # lerobot-eval's env
        self.envs = [gym.make(config.gym_id, **config.gym_kwargs) for _ in seeds]
        self.observations = [env.reset(seed=seed)[0] for env, seed in zip(self.envs, seeds, strict=True)]
        self.done = np.zeros(len(seeds), dtype=bool)
        self.success = np.zeros(len(seeds), dtype=bool)

    def batch(self) -> dict:
        stacked = {key: np.stack([obs[key] for obs in self.observations]) for key in self.observations[0]}
        observation = preprocess_observation(stacked)
        observation["task"] = [self.envs[0].unwrapped.task_description] * len(self.envs)
        return observation

    def step(self, actions: np.ndarray) -> None:
        for i, env in enumerate(self.envs):
            if self.done[i]:
                continue
            self.observations[i], _, terminated, truncated, info = env.step(actions[i])
            self.success[i] |= bool(info["is_success"])
            self.done[i] = terminated or truncated

    def close(self) -> None:
        for env in self.envs:
            env.close()


def load_policy(checkpoint: Path, engine: Engine):
    """The checkpoint's policy and processors set up for ``engine``, and the RTC queue's config (None: sync)."""
    policy = MsciPolicy.from_pretrained(checkpoint)
    overrides = {}
    if engine.num_inference_steps is not None:
        overrides["num_inference_steps"] = engine.num_inference_steps
    if engine.n_action_steps is not None:
        overrides["n_action_steps"] = engine.n_action_steps
    rtc_config = None
    if engine.rtc:
        # The smoke run's chunks are shorter than the execution horizon.
        rtc_config = RTCConfig(execution_horizon=min(engine.execution_horizon, policy.config.horizon))
        if not engine.guided:  # the whole chunk, as RTC's policy call returns it, with no guidance
            overrides["n_action_steps"] = policy.config.horizon
    if overrides:  # run_batch resets the policy, which sizes its queues from the new config
        policy.config = dataclasses.replace(policy.config, **overrides)
    if engine.rtc and engine.guided:
        policy.config.rtc_config = rtc_config  # what lerobot-rollout --inference.type=rtc does
        policy.init_rtc_processor()
    policy.eval()
    preprocessor, postprocessor = make_pre_post_processors(policy.config, pretrained_path=str(checkpoint))
    return policy, preprocessor, postprocessor, rtc_config


def run_batch(policy, preprocessor, postprocessor, engine, rtc_config, seeds, delay, episode_length, record):
    """Run one lockstep batch of episodes under one engine and delay, adding to ``record``."""
    env = KitchenBatch(seeds, episode_length)
    n = len(seeds)
    action_dim = policy.config.output_features["action"].shape[0]
    policy.reset()
    preprocessor.reset()
    postprocessor.reset()
    last_sent = np.zeros((n, action_dim), dtype=np.float32)  # the actuators' ctrl before the first command
    last_chunk = np.full(n, -1)  # which chunk each env's last command came from
    chunk_id = 0

    def generate(**rtc_kwargs):
        # no_grad, not inference_mode, as LeRobot's RTC thread: the guidance differentiates through the step.
        with torch.no_grad():
            normalized = policy.predict_action_chunk(preprocessor(env.batch()), **rtc_kwargs)
        return normalized, postprocessor(normalized).numpy()

    def send(actions: np.ndarray | None, chunk_ids: np.ndarray) -> None:
        nonlocal last_sent
        live = ~env.done
        record.ticks += int(live.sum())
        if actions is None:
            record.idle_ticks += int(live.sum())
            env.step(last_sent)
            return
        jumps = np.linalg.norm(actions - last_sent, axis=1)
        for i in np.flatnonzero(live & (last_chunk >= 0)):
            (record.boundary_jumps if chunk_ids[i] != last_chunk[i] else record.inside_jumps).append(
                float(jumps[i])
            )
        last_sent = actions
        last_chunk[:] = chunk_ids
        env.step(actions)

    tick = 0
    if rtc_config is None:
        queue: list[np.ndarray] = []
        while tick < episode_length and not env.done.all():
            if not queue:
                _, processed = generate()
                for _ in range(delay):  # the loop is blocked in the policy call
                    send(None, last_chunk)
                    tick += 1
                queue = list(processed.transpose(1, 0, 2))
                record.chunks += 1
                chunk_id += 1
            send(queue.pop(0), np.full(n, chunk_id))
            tick += 1
    else:
        queues = [ActionQueue(rtc_config) for _ in range(n)]
        rtc_delay = delay + 1
        pending = None  # (ready tick, normalized chunk, processed chunk, queue indices when asked)
        latency_known = False
        while tick < episode_length and not env.done.all():
            if pending is not None and tick >= pending[0]:
                _, normalized, processed, before = pending
                for i, q in enumerate(queues):
                    q.merge(normalized[i], torch.from_numpy(processed[i]), rtc_delay, before[i])
                pending, latency_known = None, True
                chunk_id += 1
                record.chunks += 1
            if pending is None and queues[0].qsize() <= engine.queue_threshold:
                before = [q.get_action_index() for q in queues]
                left_over = [q.get_left_over() for q in queues]
                prev = None
                if left_over[0] is not None:
                    prev = torch.stack(
                        [_normalize_prev_actions_length(a, rtc_config.execution_horizon) for a in left_over]
                    )
                normalized, processed = generate(
                    inference_delay=rtc_delay if latency_known else 0, prev_chunk_left_over=prev
                )
                pending = (tick + rtc_delay, normalized, processed, before)
            popped = [q.get() for q in queues]
            if popped[0] is None:
                send(None, last_chunk)
            else:
                send(torch.stack(popped).numpy(), np.full(n, chunk_id))
            tick += 1
    record.successes.extend(env.success.tolist())
    env.close()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--variant", default="one_obs", choices=sorted(learning_curve.VARIANTS))
    parser.add_argument("--seeds", nargs="+", type=int, default=[0])
    parser.add_argument("--step", type=int, default=2800, help="the checkpoint (training step) to run")
    parser.add_argument("--engines", nargs="+", default=list(ENGINES), choices=list(ENGINES))
    parser.add_argument("--delays", nargs="+", type=int, default=list(DELAYS), help="in control periods")
    parser.add_argument("--episodes", type=int, default=50, help="per checkpoint, engine and delay")
    parser.add_argument("--batch-size", type=int, default=10, help="episodes stepped in lockstep")
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    parser.add_argument("--work-dir", type=Path, default=Path("outputs/learning_curve"))
    parser.add_argument("--out", type=Path, default=OUT)
    parser.add_argument("--smoke", action="store_true")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    # LeRobot's queue warns whenever fewer actions were executed during a chunk's generation than its delay:
    # at every episode start, and whenever the queue ran dry (counted here as ticks with no new command).
    logging.getLogger("lerobot.policies.rtc.action_queue").setLevel(logging.ERROR)
    episode_length = TASKS["kitchen_one_subtask"].episode_length
    if args.smoke:
        learning_curve.main(
            ["--smoke", "--train-only", "--variants", args.variant, "--seeds", *map(str, args.seeds)]
            + ["--work-dir", str(args.work_dir)]
        )
        args.step, args.episodes, args.batch_size = learning_curve.SMOKE.steps, 2, 2
        episode_length = learning_curve.SMOKE.episode_length

    action_mode = learning_curve.demos_action_mode(args.work_dir)
    if action_mode != DEFAULT_ACTION_MODE:
        raise SystemExit(
            f"{args.work_dir} holds {action_mode} demos; this benchmark runs velocity-action policies only"
        )
    results: dict[str, dict[int, Episodes]] = {
        name: {d: Episodes() for d in args.delays} for name in args.engines
    }
    jobs = [(name, seed, d) for name in args.engines for seed in args.seeds for d in args.delays]
    for name, seed, delay in tqdm(jobs, desc="engine x seed x delay"):
        run_dir = args.work_dir / "train" / args.variant / f"seed{seed}"
        checkpoint = run_dir / "checkpoints" / f"{args.step:06d}"
        if not learning_curve.is_complete_checkpoint(checkpoint):
            raise SystemExit(f"{checkpoint} is not a complete checkpoint; train it with learning_curve.py")
        # A finished job is reused; the cache key holds every setting of the job.
        cache = args.work_dir / "rtc_kitchen" / f"{args.variant}_seed{seed}_step{args.step}"
        cache = cache / f"{name}_delay{delay}_{args.episodes}x{episode_length}.json"
        if cache.is_file():
            done = Episodes(**json.loads(cache.read_text()))
        else:
            policy, preprocessor, postprocessor, rtc_config = load_policy(
                checkpoint / "pretrained_model", ENGINES[name]
            )
            seeds = [EVAL_SEED + 1000 * seed + e for e in range(args.episodes)]
            done = Episodes()
            for start in range(0, len(seeds), args.batch_size):
                batch = seeds[start : start + args.batch_size]
                run_batch(
                    policy,
                    preprocessor,
                    postprocessor,
                    ENGINES[name],
                    rtc_config,
                    batch,
                    delay,
                    episode_length,
                    done,
                )
            cache.parent.mkdir(parents=True, exist_ok=True)
            cache.write_text(json.dumps(dataclasses.asdict(done)))
        merged = results[name][delay]
        for field in dataclasses.fields(Episodes):
            setattr(merged, field.name, getattr(merged, field.name) + getattr(done, field.name))
        merged.p1_per_seed.append(sum(done.successes) / len(done.successes))
    write_report(args, results, argv, episode_length)
    return 0


def write_report(args, results: dict[str, dict[int, Episodes]], argv, episode_length: int) -> None:
    summaries = {name: {d: r.summary() for d, r in by_delay.items()} for name, by_delay in results.items()}
    command = command_line(__file__, argv)
    lines = header_lines(
        "Real-Time Chunking against sync inference under delay: one-subtask Kitchen, simulated time",
        args.smoke,
        command,
        [
            f"checkpoints: learning_curve.py variant `{args.variant}`, step {args.step}, training seeds "
            f"{args.seeds}, work dir {args.work_dir}",
            f"episodes: {args.episodes} per checkpoint, engine and delay, {episode_length} ticks at most, "
            f"evaluation seeds {EVAL_SEED} + 1000 x training seed + episode (never used to choose anything)",
            f"RTC: LeRobot's RTCConfig (linear prefix schedule), execution_horizon {EXECUTION_HORIZON}",
            "delay: added control periods (rtc: +1, LeRobot's rounding up of the chunk's own latency)",
        ],
    )
    lines += [
        "| engine | delay (periods) | p1 | p1 per seed | successes | ticks with no new command | jump at chunk start, mean / p95 "
        "| jump inside a chunk, mean / p95 |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, by_delay in summaries.items():
        for delay, s in by_delay.items():
            b, i = s["boundary_jump"], s["inside_jump"]
            lines.append(
                f"| {name} | {delay} | {s['p1']:.2f} | {' / '.join(f'{p:.2f}' for p in s['p1_per_seed'])} | "
                f"{s['successes']}/{s['episodes']} | "
                f"{100 * s['idle_fraction']:.0f}% | {b['mean']:.3f} / {b['p95']:.3f} | "
                f"{i['mean']:.3f} / {i['p95']:.3f} |"
            )
    if "rtc" in summaries:
        lines += [
            "",
            "rtc against each other engine, successes over all seeds, with one-sided Fisher exact p both ways:",
            "",
            "| delay | other engine | rtc | other | p (rtc higher) | p (other higher) |",
            "|---|---|---|---|---|---|",
        ]
        for delay in args.delays:
            rtc = summaries["rtc"][delay]
            for other in (n for n in summaries if n != "rtc"):
                o = summaries[other][delay]
                rtc_higher = one_sided_fisher_p(
                    rtc["successes"], rtc["episodes"], o["successes"], o["episodes"]
                )
                other_higher = one_sided_fisher_p(
                    o["successes"], o["episodes"], rtc["successes"], rtc["episodes"]
                )
                lines.append(
                    f"| {delay} | {other} | {rtc['successes']}/{rtc['episodes']} | {o['successes']}/{o['episodes']} "
                    f"| {rtc_higher:.3g} | {other_higher:.3g} |"
                )
    lines += ["", "Engines:", ""] + [f"- `{n}`: {ENGINES[n].description}" for n in summaries]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    stem = args.out.with_suffix("")
    line_chart(
        {
            n: (list(d), [d[k]["p1"] for k in d], [mean_std(d[k]["p1_per_seed"])[1] for k in d])
            for n, d in summaries.items()
        },
        "added inference delay (control periods)",
        "p1 (mean over training seeds, whiskers: std)",
        "One-subtask Kitchen success under inference delay",
        Path(f"{stem}_success.png"),
        ylim=(0, 1),
    )
    line_chart(
        {
            n: (list(d), [d[k]["boundary_jump"]["mean"] for k in d], [0.0] * len(d))
            for n, d in summaries.items()
        },
        "added inference delay (control periods)",
        "mean jump at a chunk start",
        "Jump between consecutive executed actions where a new chunk takes over",
        Path(f"{stem}_jumps.png"),
    )
    lines += ["", f"Plots: `{stem.name}_success.png`, `{stem.name}_jumps.png`."]
    write_results(args.out, lines, {"args": {k: str(v) for k, v in vars(args).items()}, "results": summaries})


if __name__ == "__main__":
    raise SystemExit(main())
