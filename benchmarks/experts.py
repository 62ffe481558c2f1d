"""Scripted experts' success rates on many seeded episodes (the suite checks only a few).

python benchmarks/experts.py                 # Kitchen, PushT and tactile place, 50 episodes each from seed 1000
python benchmarks/experts.py --smoke         # seconds; what the test suite runs
"""

from __future__ import annotations

import argparse
import sys
import time
from functools import partial
from pathlib import Path

import gymnasium as gym
import numpy as np
from msci_bench.results import bar_chart, command_line, header_lines, write_results
from tqdm import tqdm

from lerobot_policy_msci.envs import KITCHEN_GYM_ID
from lerobot_policy_msci.envs.configs import MsciTactilePlaceEnvConfig
from lerobot_policy_msci.envs.kitchen import SUBTASKS, kitchen_metrics
from lerobot_policy_msci.envs.record_demos import (
    run_kitchen_expert,
    run_pusht_expert,
    run_tactile_place_expert,
)

RESULTS = Path(__file__).parent / "results"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--smoke", action="store_true")
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--seed", type=int, default=1000, help="first seed (the suite uses 0..2)")
    parser.add_argument("--episode-length", type=int, default=450)
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args(argv)
    if args.smoke:
        args.episodes, args.episode_length = 1, 30
    out = args.out or RESULTS / "experts" / ("experts" + ("_smoke" if args.smoke else "") + ".md")

    env = gym.make(KITCHEN_GYM_ID, max_episode_steps=args.episode_length)
    rng = np.random.default_rng(args.seed)
    episodes, start = [], time.perf_counter()
    for seed in tqdm(range(args.seed, args.seed + args.episodes), desc="kitchen expert", unit="episode"):
        frames, info = run_kitchen_expert(env, seed, rng)
        episodes.append(
            {"seed": seed, "order": info["order"], "completed": info["completed"], "steps": len(frames)}
        )
    seconds = time.perf_counter() - start
    env.close()

    import gym_pusht  # noqa: F401  (registers gym_pusht/PushT-v0)
    from lerobot.envs.configs import PushtEnv

    pusht_cfg = PushtEnv(
        obs_type="environment_state_agent_pos", episode_length=args.episode_length if args.smoke else 300
    )
    pusht = gym.make(pusht_cfg.gym_id, disable_env_checker=True, **pusht_cfg.gym_kwargs)
    pusht_rng = np.random.default_rng(args.seed)
    pusht_episodes = []
    for seed in tqdm(range(args.seed, args.seed + args.episodes), desc="pusht planner", unit="episode"):
        frames, info = run_pusht_expert(pusht, seed, pusht_rng)
        pusht_episodes.append(
            {
                "seed": seed,
                "success": bool(info["is_success"]),
                "max_coverage": info["max_coverage"],
                "steps": len(frames),
            }
        )
    pusht.close()
    pusht_success = float(np.mean([e["success"] for e in pusht_episodes]))
    pusht_coverage = float(np.mean([e["max_coverage"] for e in pusht_episodes]))

    tactile_cfg = MsciTactilePlaceEnvConfig(episode_length=args.episode_length if args.smoke else 200)
    tactile = gym.make(tactile_cfg.gym_id, disable_env_checker=True, **tactile_cfg.gym_kwargs)
    tactile_rng = np.random.default_rng(args.seed)
    tactile_episodes, tactile_start = [], time.perf_counter()
    for seed in tqdm(
        range(args.seed, args.seed + args.episodes), desc="tactile place expert", unit="episode"
    ):
        frames, info = run_tactile_place_expert(tactile, seed, tactile_rng)
        tactile_episodes.append(
            {
                "seed": seed,
                "success": bool(info["is_success"]),
                "target_side": info["target_side"],
                "grasp_offset": info["grasp_offset"],
                "steps": len(frames),
            }
        )
    tactile_seconds = time.perf_counter() - tactile_start
    # The same episodes placed as if the box were centred in the grasp: what not sensing it costs.
    blind_rng = np.random.default_rng(args.seed)
    blind = partial(run_tactile_place_expert, senses_in_hand_offset=False)
    tactile_blind_success = float(
        np.mean(
            [
                blind(tactile, seed, blind_rng)[1]["is_success"]
                for seed in tqdm(
                    range(args.seed, args.seed + args.episodes), desc="offset-blind expert", unit="episode"
                )
            ]
        )
    )
    tactile.close()
    tactile_success = float(np.mean([e["success"] for e in tactile_episodes]))
    tactile_left = float(np.mean([e["target_side"] == "left" for e in tactile_episodes]))

    per_subtask = {t: float(np.mean([t in e["completed"] for e in episodes])) for t in SUBTASKS}
    p = kitchen_metrics([len(e["completed"]) for e in episodes])
    command = command_line(__file__, argv)
    lines = header_lines(
        "Scripted experts",
        args.smoke,
        command,
        [
            f"budget: Kitchen, {args.episodes} episodes, seeds {args.seed}..{args.seed + args.episodes - 1}, random "
            f"subtask order per episode, start noise 0.03 rad, {args.episode_length} steps; {seconds / args.episodes:.2f} "
            "s per episode",
            f"budget: PushT, {args.episodes} episodes, seeds {args.seed}..{args.seed + args.episodes - 1}, state "
            "observations (the planner reads the simulator, so the observation type does not matter), "
            f"{pusht_cfg.episode_length} steps",
            f"budget: tactile place, {args.episodes} episodes, seeds {args.seed}..{args.seed + args.episodes - 1}, "
            f"{tactile_cfg.episode_length} steps, {tactile_cfg.observation_width} x {tactile_cfg.observation_height} "
            f"front camera and two 16 x 16 touch grids; {tactile_seconds / sum(e['steps'] for e in tactile_episodes) * 1e3:.1f} "
            "ms per step (physics, images and expert)",
        ],
    ) + [
        "| task | " + " | ".join(SUBTASKS) + " | p1 | p2 | p3 | p4 | mean steps |",
        "|---|" + "---|" * (len(SUBTASKS) + 5),
        "| Franka Kitchen (IK expert) | "
        + " | ".join(f"{per_subtask[t]:.2f}" for t in SUBTASKS)
        + " | "
        + " | ".join(f"{p[f'p{k}']:.2f}" for k in range(1, 5))
        + f" | {np.mean([e['steps'] for e in episodes]):.0f} |",
        "",
        "Per-subtask columns: the fraction of episodes in which that subtask was completed. The kettle is lifted by",
        "its handle, not pushed.",
        "",
        "| task | success (coverage > 0.95) | mean max coverage | mean steps |",
        "|---|---|---|---|",
        f"| PushT (sampling planner, LeRobot's pusht env) | {pusht_success:.2f} | {pusht_coverage:.3f} | "
        f"{np.mean([e['steps'] for e in pusht_episodes]):.0f} |",
        "",
        "| task | success | success placing as if centred in the grasp | episodes on the left target | mean steps |",
        "|---|---|---|---|---|",
        f"| Tactile place (waypoint expert, msci_tactile_place) | {tactile_success:.2f} | {tactile_blind_success:.2f} | "
        f"{tactile_left:.2f} | {np.mean([e['steps'] for e in tactile_episodes]):.0f} |",
        "",
        "The tactile expert draws the target (left or right) and a grasp offset along the fingers (+-12 mm) per",
        "episode, and reads the box's true place in the grasp; the third column repeats the episodes with the",
        "expert placing as if the box were centred (target tolerance +-5 mm), what a policy that cannot tell",
        "where the box sits in the grasp would do.",
        "",
        "Per-episode results are in the JSON file beside this one.",
    ]
    write_results(
        out,
        lines,
        {
            "command": command,
            "kitchen_episodes": episodes,
            "pusht_episodes": pusht_episodes,
            "tactile_place_episodes": tactile_episodes,
        },
    )
    bar_chart(
        {**per_subtask, **p, "PushT success": pusht_success, "Tactile place success": tactile_success},
        None,
        "fraction of episodes",
        "Scripted experts",
        out.with_suffix(".png"),
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
