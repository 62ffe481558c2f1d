"""msci against the policies users would pick instead, trained and evaluated side by side with the stock
LeRobot CLIs, on the same demos and seeds.

One runner; every method is a configuration (the `lerobot-train` arguments it adds, and the
`lerobot-eval` variants of each checkpoint):

    python benchmarks/side_by_side.py --task kitchen --suite main --seeds 0 1 2 --steps 4000 --eval-episodes 50
    python benchmarks/side_by_side.py --task kitchen --suite ablations --seeds 0 1 2
    python benchmarks/side_by_side.py --task kitchen_one_subtask --suite baselines --seeds 0 1 2   # make demo's task
    python benchmarks/side_by_side.py --task tactile_place --suite touch --seeds 0 1 2   # does touch help?
    python benchmarks/side_by_side.py --task tactile_place --suite touch --device cuda --jobs 6 --num-workers 2
    python benchmarks/side_by_side.py --task tactile_place --suite touch --observation-size 64   # a cheaper camera
    python benchmarks/side_by_side.py --smoke        # a minute; what the test suite runs (2 methods, 2 steps)

For each task it records the scripted expert's demos (`msci-record-demos`), then for each method and
seed runs `lerobot-train`, then `lerobot-eval` once per variant (NFE, sampler) with the checkpoint, and
times `select_action` on that checkpoint. Finished runs are reused, so an interrupted benchmark picks up
where it stopped (`--fresh` starts over); an evaluation is reused only for the same lerobot-eval
arguments. A finished run is checked against the invocation first: if its data, budget or any policy
setting differs, a changed default included, the runner stops and names the setting (`--reuse-changed`
reuses it and lists the difference in the results file). Writes
`benchmarks/results/side_by_side_<task>_<suite>/side_by_side_<task>_<suite>.md` with the table, the raw
numbers as JSON beside it, and PNG plots: success vs NFE, success per variant (bars, ± std over seeds) and
latency bars.
"""

from __future__ import annotations

import argparse
import shlex
import shutil
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace
from pathlib import Path

import torch
from msci_bench.report import write_report
from msci_bench.runs import SMOKE_BUDGET, Budget, evaluate, measure_latency, record_demos, train
from msci_bench.suites import SUITES, Method
from msci_bench.tasks import TASKS
from tqdm import tqdm

RESULTS = Path(__file__).parent / "results"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--task", choices=list(TASKS), default="kitchen")
    parser.add_argument("--suite", choices=list(SUITES), default="main")
    parser.add_argument("--methods", nargs="*", default=None, help="a subset of the suite's methods")
    parser.add_argument(
        "--variants",
        nargs="*",
        default=None,
        help='evaluate only the variants with these labels, e.g. "1 NFE" "DDPM 100"',
    )
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--steps", type=int, default=4000)
    parser.add_argument("--batch-size", type=int, default=64)
    parser.add_argument(
        "--lr",
        type=float,
        default=None,
        help="peak learning rate; default: the task's (5e-4 for the state-only tasks, 1e-4 for "
        "tactile_place, whose from-scratch camera ResNet-18 collapses at 5e-4)",
    )
    parser.add_argument("--warmup", type=int, default=200)
    parser.add_argument(
        "--demo-episodes", type=int, default=40, help="expert episodes (failed ones are dropped)"
    )
    parser.add_argument("--eval-episodes", type=int, default=50)
    parser.add_argument("--eval-batch-size", type=int, default=10)
    parser.add_argument("--latency-chunks", type=int, default=100)
    parser.add_argument(
        "--train-arg",
        action="append",
        default=[],
        metavar="ARG",
        help="an extra lerobot-train argument for every method, e.g. --train-arg=--policy.n_obs_steps=1"
        " (repeat it for several; they come last, so they override a method's own)",
    )
    parser.add_argument(
        "--jobs", type=int, default=2, help="trainings / evaluations run at once, 1 thread each"
    )
    parser.add_argument(
        "--device",
        default="cpu",
        help="where lerobot-train and lerobot-eval run (cpu, cuda); "
        "select_action latency is timed on the CPU either way",
    )
    parser.add_argument(
        "--num-workers", type=int, default=0, help="lerobot-train's data-loader processes per training"
    )
    parser.add_argument(
        "--observation-size",
        type=int,
        default=None,
        help="tactile_place only: width and height of the front camera image, for the demos and "
        "the evaluation env (default the env's 96)",
    )
    parser.add_argument("--work-dir", type=Path, default=None, help="default outputs/side_by_side/<task>")
    parser.add_argument("--fresh", action="store_true", help="delete the work dir's runs first")
    parser.add_argument(
        "--reuse-changed",
        action="store_true",
        help="reuse finished runs whose settings differ from this invocation's (a default changed "
        "since), and list the differences in the results file, instead of stopping",
    )
    parser.add_argument("--smoke", action="store_true", help="2 methods, 2 training steps, 1 short episode")
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args(argv)

    methods = SUITES[args.suite]
    budget = Budget(
        args.steps,
        args.batch_size,
        args.eval_episodes,
        args.eval_batch_size,
        args.demo_episodes,
        args.latency_chunks,
        TASKS[args.task].lr if args.lr is None else args.lr,
        args.warmup,
        extra_train_args=tuple(args.train_arg),
        device=args.device,
        num_workers=args.num_workers,
        observation_size=args.observation_size,
    )
    if args.observation_size is not None and args.task != "tactile_place":
        raise SystemExit(
            f"--observation-size is for --task tactile_place (its front camera), not {args.task!r}"
        )
    if args.smoke:
        # Two methods (msci and diffusion for the main suite), their first variant, one seed, 2 steps,
        # one 20-step episode.
        names = ("msci", "diffusion") if args.suite == "main" else tuple(methods)[:2]
        methods = {
            k: Method(
                methods[k].train_args, methods[k].variants[:1], methods[k].description, methods[k].family
            )
            for k in names
        }
        args.seeds = [0]
        budget = replace(
            SMOKE_BUDGET,
            extra_train_args=(*SMOKE_BUDGET.extra_train_args, *args.train_arg),
            device=args.device,
            num_workers=args.num_workers,
            observation_size=args.observation_size,
        )
    if args.methods:
        unknown = sorted(set(args.methods) - set(methods))
        if unknown:
            raise SystemExit(f"--methods: {unknown} are not in suite {args.suite!r}: {list(methods)}")
        methods = {k: methods[k] for k in args.methods}
    if args.variants:
        methods = {
            k: Method(
                m.train_args,
                tuple(v for v in m.variants if v.label in args.variants),
                m.description,
                m.family,
            )
            for k, m in methods.items()
        }
        empty = sorted(k for k, m in methods.items() if not m.variants)
        if empty:
            raise SystemExit(f"--variants {args.variants}: methods {empty} have none of them")
    work = args.work_dir or Path("outputs/side_by_side") / (args.task + ("_smoke" if args.smoke else ""))
    if args.fresh:
        for stage in ("train", "eval", "latency"):
            shutil.rmtree(work / stage, ignore_errors=True)
    work.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    demos = record_demos(args.task, work, budget)
    jobs = [(name, seed) for name in methods for seed in args.seeds]
    with ThreadPoolExecutor(args.jobs) as pool, tqdm(total=len(jobs), desc="training") as bar:

        def train_one(job):
            name, seed = job
            result = train(
                name,
                methods[name],
                seed,
                args.task,
                demos,
                work,
                budget,
                threads=1,
                reuse_changed=args.reuse_changed,
            )
            bar.update()
            return job, result

        trained = dict(pool.map(train_one, jobs))
    eval_jobs = [
        (name, variant, seed) for name in methods for variant in methods[name].variants for seed in args.seeds
    ]
    with ThreadPoolExecutor(args.jobs) as pool, tqdm(total=len(eval_jobs), desc="evaluation") as bar:

        def eval_one(job):
            name, variant, seed = job
            result = evaluate(name, variant, seed, args.task, work, budget, threads=1)
            bar.update()
            return (name, variant.label, seed), result

        evaluated = dict(pool.map(eval_one, eval_jobs))
    torch.set_num_threads(1)
    latencies = {}
    for name in tqdm(methods, desc="latency"):
        for variant in methods[name].variants:
            latencies[(name, variant.label)] = measure_latency(name, variant, args.seeds[0], work, budget)
    elapsed = time.perf_counter() - started
    suffix = f"{args.task}_{args.suite}" + ("_smoke" if args.smoke else "")
    out = args.out or RESULTS / f"side_by_side_{args.task}_{args.suite}" / f"side_by_side_{suffix}.md"
    command = "python benchmarks/side_by_side.py " + shlex.join(argv if argv is not None else sys.argv[1:])
    write_report(out, command, args, methods, budget, trained, evaluated, latencies, elapsed)
    return 0


if __name__ == "__main__":
    sys.exit(main())
