"""`lerobot-rollout` on the simulated arm: sync against Real-Time Chunking, with an artificial inference delay.

    python benchmarks/rtc_sim_arm.py --camera 128x96 --delays 0 1 3 6 --work-dir /tmp/msci_work/rtc_arm
    python benchmarks/rtc_sim_arm.py --camera 320x240 --delays 0 --out benchmarks/results/rtc_sim_arm/cpu_30hz_240x320.md
    python benchmarks/rtc_sim_arm.py --smoke      # a minute or two; what the test suite runs

docs/real_arm.md's recipe for the simulated arm, with the camera size given: `lerobot-record` of scripted-leader
episodes, `lerobot-train --policy.n_obs_steps=1` (what RTC needs), then `lerobot-rollout
--inference.type=sync` and `--inference.type=rtc` at `--fps`, each for `--duration` seconds. The recording
and the training are reused when complete. The rollouts run in real time on this machine: run it alone.

The delay is a benchmark knob, off in the plugin: each rollout runs in a probe process (this file with
`--probe`) that makes the policy's chunk generation sleep `delay` control periods first, times the control
loop (`robot.get_observation`, called once per tick), the commands (`robot.send_action`) and when each new
chunk took over (sync: its generation; rtc: LeRobot's queue merge), then runs LeRobot's own rollout main.

Reports, per engine and delay: the tick interval (median, p95, max), ticks late by more than 10 % of a
period, ticks that sent no command, and the jump between consecutive commands (L2 over the joints, degrees)
where a new chunk takes over against inside a chunk. The scripted leader does not look at the scene, so
there is no success to score. Writes `<out>.md`, `<out>.json` and a PNG plot.
"""

from __future__ import annotations

import argparse
import bisect
import json
import sys
import time
from pathlib import Path

import numpy as np
from msci_bench.results import bar_chart, command_line, header_lines, write_results
from msci_bench.runs import BIN, run_cli
from msci_bench.stats import mean_p95, percentile
from tqdm import tqdm

RESULTS = Path(__file__).parent / "results" / "rtc_sim_arm"
ENGINES = ("sync", "rtc")
# Late: a tick that started more than this fraction of a period after it was due.
LATE_FRACTION = 0.1


def robot_args(camera: tuple[int, int], fps: int) -> list[str]:
    width, height = camera
    return [
        "--robot.type=msci_sim_arm",
        "--robot.id=follower",
        "--robot.max_relative_target=10",
        f"--robot.cameras={{front: {{type: msci_mujoco, width: {width}, height: {height}, fps: {fps}}}}}",
        f"--robot.control_period_s={1 / fps}",
    ]


def record(work: Path, camera, fps: int, episodes: int, episode_s: float) -> Path:
    root = work / "data"
    if (root / "meta" / "info.json").is_file():
        return root
    run_cli(
        [
            str(BIN / "lerobot-record"),
            *robot_args(camera, fps),
            "--teleop.type=msci_scripted_leader",
            "--teleop.id=leader",
            "--dataset.repo_id=local/sim_arm",
            f"--dataset.root={root}",
            f"--dataset.num_episodes={episodes}",
            f"--dataset.episode_time_s={episode_s}",
            "--dataset.reset_time_s=0",
            f"--dataset.fps={fps}",
            "--dataset.single_task=reach the cube",
            "--dataset.push_to_hub=false",
            "--display_data=false",
            "--play_sounds=false",
        ],
        work / "record.log",
    )
    return root


def train(work: Path, data: Path, steps: int, batch_size: int, threads: int, extra: list[str]) -> Path:
    policy = work / "train" / "checkpoints" / f"{steps:06d}" / "pretrained_model"
    if (policy / "model.safetensors").is_file():
        return policy
    run_cli(
        [
            str(BIN / "lerobot-train"),
            "--policy.type=msci",
            "--dataset.repo_id=local/sim_arm",
            f"--dataset.root={data}",
            "--policy.push_to_hub=false",
            "--policy.device=cpu",
            "--policy.n_obs_steps=1",
            *extra,
            f"--steps={steps}",
            f"--batch_size={batch_size}",
            f"--save_freq={steps}",
            "--num_workers=1",
            "--wandb.enable=false",
            f"--output_dir={work / 'train'}",
        ],
        work / "train.log",
        threads=threads,
    )
    return policy


def rollout(work: Path, policy: Path, camera, fps: int, engine: str, delay: int, duration: float, threads):
    events = work / "rollouts" / f"{engine}_delay{delay}.jsonl"
    events.parent.mkdir(parents=True, exist_ok=True)
    events.unlink(missing_ok=True)
    engine_args = ["--inference.type=rtc", "--inference.rtc.execution_horizon=8"] if engine == "rtc" else []
    run_cli(
        [
            sys.executable,
            __file__,
            "--probe",
            f"--probe-delay-s={delay / fps}",
            f"--probe-events={events}",
            "--",
            "--strategy.type=base",
            *engine_args,
            f"--policy.path={policy}",
            *robot_args(camera, fps),
            "--task=reach the cube",
            f"--duration={duration}",
            f"--fps={fps}",
            "--return_to_initial_position=false",
            "--play_sounds=false",
        ],
        events.with_suffix(".log"),
        threads=threads,
    )
    return [json.loads(line) for line in events.read_text().splitlines()]


def probe(delay_s: float, events_path: Path, rollout_argv: list[str]) -> int:
    """Run lerobot-rollout in this process with the timing hooks and the artificial delay."""
    from lerobot.policies.rtc import action_queue
    from lerobot.scripts import lerobot_rollout

    from lerobot_policy_msci import MsciPolicy
    from lerobot_policy_msci.sim_arm import MsciSimArm

    events = events_path.open("a")

    def log(kind: str, **fields) -> None:
        events.write(json.dumps({"kind": kind, "t": time.perf_counter(), **fields}) + "\n")

    def wrap(cls, name, before=None, after=None):
        original = getattr(cls, name)

        def wrapped(self, *args, **kwargs):
            if before:
                before(*args)
            result = original(self, *args, **kwargs)
            if after:
                after(*args)
            return result

        setattr(cls, name, wrapped)

    # A chunk generation that takes `delay_s` longer; its end is when a sync chunk takes over.
    wrap(MsciPolicy, "_chunk", before=lambda *_: time.sleep(delay_s), after=lambda *_: log("generated"))
    wrap(action_queue.ActionQueue, "merge", after=lambda *_: log("merged"))  # an rtc chunk takes over
    wrap(MsciSimArm, "get_observation", before=lambda *_: log("tick"))
    wrap(MsciSimArm, "send_action", before=lambda action: log("send", action=list(action.values())))
    sys.argv = ["lerobot-rollout", *rollout_argv]
    try:
        return lerobot_rollout.main() or 0
    finally:
        events.close()


def tick_stats(events: list[dict], fps: int, engine: str) -> dict:
    period = 1 / fps
    ticks = [e["t"] for e in events if e["kind"] == "tick"]
    sends = [e for e in events if e["kind"] == "send"]
    takeovers = [e["t"] for e in events if e["kind"] == ("merged" if engine == "rtc" else "generated")]
    # From the first command on: before it the engine is still producing its first chunk.
    first = sends[0]["t"]
    ticks = [t for t in ticks if t >= first - period]
    intervals = np.diff(ticks)
    sent_per_tick = np.histogram([s["t"] for s in sends], bins=[*ticks, float("inf")])[0]
    boundary, inside = [], []
    for before, after in zip(sends, sends[1:], strict=False):
        jump = float(np.linalg.norm(np.subtract(after["action"], before["action"])))
        new_chunk = bisect.bisect(takeovers, after["t"]) != bisect.bisect(takeovers, before["t"])
        (boundary if new_chunk else inside).append(jump)

    return {
        "ticks": len(ticks),
        "commands": len(sends),
        "rate_hz": (len(ticks) - 1) / (ticks[-1] - ticks[0]),
        "interval_ms": {
            "median": 1000 * float(np.median(intervals)),
            "p95": 1000 * percentile(list(intervals), 0.95),
            "max": 1000 * float(intervals.max()),
        },
        "late_ticks": int((intervals > (1 + LATE_FRACTION) * period).sum()),
        "ticks_without_command": int((sent_per_tick == 0).sum()),
        "chunks": len(takeovers),
        "boundary_jump": mean_p95(boundary),
        "inside_jump": mean_p95(inside),
    }


def parse_camera(text: str) -> tuple[int, int]:
    width, height = (int(v) for v in text.lower().split("x"))
    return width, height


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if "--probe" in argv:
        split = argv.index("--")
        probe_parser = argparse.ArgumentParser()
        probe_parser.add_argument("--probe", action="store_true")
        probe_parser.add_argument("--probe-delay-s", type=float, required=True)
        probe_parser.add_argument("--probe-events", type=Path, required=True)
        probe_args = probe_parser.parse_args(argv[:split])
        return probe(probe_args.probe_delay_s, probe_args.probe_events, argv[split + 1 :])

    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--camera", type=parse_camera, default=(128, 96), help="WIDTHxHEIGHT")
    parser.add_argument("--fps", type=int, default=30)
    parser.add_argument("--delays", nargs="+", type=int, default=[0, 1, 3, 6], help="in control periods")
    parser.add_argument("--engines", nargs="+", default=list(ENGINES), choices=ENGINES)
    parser.add_argument("--duration", type=float, default=20.0, help="seconds of each rollout")
    parser.add_argument("--episodes", type=int, default=5, help="recorded scripted-leader episodes")
    parser.add_argument("--episode-s", type=float, default=10.0)
    parser.add_argument("--train-steps", type=int, default=100)
    parser.add_argument("--batch-size", type=int, default=8)
    parser.add_argument("--threads", type=int, default=1, help="torch threads of training and rollout")
    parser.add_argument("--work-dir", type=Path, default=Path("outputs/rtc_sim_arm"))
    parser.add_argument("--out", type=Path, default=None, help="default: results/rtc_sim_arm/<camera>.md")
    parser.add_argument("--smoke", action="store_true")
    args = parser.parse_args(argv)
    network = []
    if args.smoke:
        from msci_bench.tiny_policy import SMALL_NETWORK_ARGS

        network = list(SMALL_NETWORK_ARGS)
        args.camera, args.fps, args.delays, args.duration = (64, 48), 10, [1], 2.0
        args.episodes, args.episode_s, args.train_steps, args.batch_size = 1, 2.0, 2, 2
    out = args.out or RESULTS / f"sim_arm_{args.camera[0]}x{args.camera[1]}_{args.fps}hz.md"
    work = args.work_dir / f"{args.camera[0]}x{args.camera[1]}_{args.fps}hz"
    work.mkdir(parents=True, exist_ok=True)
    data = record(work, args.camera, args.fps, args.episodes, args.episode_s)
    policy = train(work, data, args.train_steps, args.batch_size, args.threads, network)
    results = {}
    jobs = [(engine, delay) for delay in args.delays for engine in args.engines]
    for engine, delay in tqdm(jobs, desc="lerobot-rollout"):
        events = rollout(work, policy, args.camera, args.fps, engine, delay, args.duration, args.threads)
        results.setdefault(engine, {})[delay] = tick_stats(events, args.fps, engine)
    write_report(args, out, results, argv)
    return 0


def write_report(args, out: Path, results: dict, argv: list[str]) -> None:
    lines = header_lines(
        f"lerobot-rollout on the simulated arm, sync against rtc: {args.camera[0]}x{args.camera[1]} camera, "
        f"{args.fps} Hz",
        args.smoke,
        command_line(__file__, argv),
        [
            f"policy: msci, --policy.n_obs_steps=1, {args.train_steps} lerobot-train steps at batch "
            f"{args.batch_size} on {args.episodes} scripted-leader episodes of {args.episode_s:.0f} s (timing and "
            "joins, not a task: the leader does not look at the scene)",
            f"rollouts: {args.duration:.0f} s each, --fps={args.fps}, rtc with --inference.rtc.execution_horizon=8, "
            f"{args.threads} torch thread(s)",
            "delay: control periods slept at the start of every chunk generation (a benchmark-side probe)",
        ],
    )
    lines += [
        "| engine | delay (periods) | rate (Hz) | tick interval median / p95 / max (ms) | late ticks | ticks with no "
        "command | chunks | jump at chunk start, mean / p95 (deg) | jump inside a chunk, mean / p95 (deg) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for engine, by_delay in results.items():
        for delay, s in by_delay.items():
            iv, b, i = s["interval_ms"], s["boundary_jump"], s["inside_jump"]
            lines.append(
                f"| {engine} | {delay} | {s['rate_hz']:.1f} | {iv['median']:.1f} / {iv['p95']:.1f} / "
                f"{iv['max']:.0f} | {s['late_ticks']}/{s['ticks']} | {s['ticks_without_command']} | {s['chunks']} | "
                f"{b['mean']:.2f} / {b['p95']:.2f} | {i['mean']:.2f} / {i['p95']:.2f} |"
            )
    out.parent.mkdir(parents=True, exist_ok=True)
    stem = out.with_suffix("")
    bar_chart(
        {f"{e} +{d}": s["rate_hz"] for e, by_delay in results.items() for d, s in by_delay.items()},
        None,
        "control rate (Hz)",
        f"lerobot-rollout rate at --fps={args.fps} by engine and added delay (periods)",
        Path(f"{stem}_rate.png"),
    )
    lines += ["", f"Plot: `{stem.name}_rate.png`."]
    write_results(out, lines, {"args": {k: str(v) for k, v in vars(args).items()}, "results": results})


if __name__ == "__main__":
    raise SystemExit(main())
