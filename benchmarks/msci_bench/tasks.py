"""The simulated tasks the benchmarks train and evaluate on: how their demos are recorded
(`msci-record-demos`), their `lerobot-eval` env arguments and the metrics read from its eval_info.json."""

from __future__ import annotations

import statistics
from dataclasses import dataclass

from lerobot_policy_msci.envs.kitchen import SUBTASKS, kitchen_metrics_from_eval_info


@dataclass(frozen=True)
class Task:
    """A simulated task: how its demos are recorded, its `lerobot-eval` env arguments and its metrics."""

    record_args: tuple[str, ...]
    env_args: tuple[str, ...]
    headline: str  # the metric on the success-vs-NFE plot
    episode_length: int
    title: str  # the task in a results heading, lower case unless a name
    lr: float = 5e-4  # --lr's default for the task


# Sync envs: 2 cores gain nothing from 10 worker processes. Small renders: lerobot-eval always renders 10
# episodes to video, in software GL here.
KITCHEN_ENV_ARGS = (
    "--env.type=msci_kitchen",
    "--env.render_width=96",
    "--env.render_height=96",
    "--eval.use_async_envs=false",
)
# The Kitchen tasks and the subtasks an episode needs (the metrics are p1..p<that>).
KITCHEN_SUBTASKS = {"kitchen": len(SUBTASKS), "kitchen_one_subtask": 1}
TASKS = {
    "kitchen": Task(("--task", "kitchen"), KITCHEN_ENV_ARGS, "p4", 450, "four-subtask Kitchen chain"),
    # Any one of the four subtasks, the expert's random pick: `make demo`'s task. At the suites' budgets the
    # four-subtask chain leaves every method at p2 near 0, so only its p1 tells them apart.
    "kitchen_one_subtask": Task(
        ("--task", "kitchen", "--num-subtasks", "1"),
        (*KITCHEN_ENV_ARGS, "--env.num_subtasks=1"),
        "p1",
        200,
        "one-subtask Kitchen",
    ),
    # Plotted by mean max coverage: few PushT episodes succeed (coverage > 0.95) at the budgets measured, and
    # coverage still tells policies apart.
    "pusht": Task(
        ("--task", "pusht", "--obs-type", "environment_state_agent_pos"),
        ("--env.type=pusht", "--env.obs_type=environment_state_agent_pos", "--eval.use_async_envs=false"),
        "max_coverage",
        300,
        "PushT (state observations)",
    ),
    # lr 1e-4 (msci's default): at 5e-4 the camera's ResNet-18, trained from scratch, maps every image to the
    # same features within 250 steps and never recovers
    # (benchmarks/results/vision_sensitivity/vision_sensitivity_lr.md).
    "tactile_place": Task(
        ("--task", "tactile_place"),
        ("--env.type=msci_tactile_place", "--eval.use_async_envs=false"),
        "success",
        200,
        "tactile place",
        lr=1e-4,
    ),
}
# Metrics that are a mean over episodes rather than a fraction of them: no success count to test.
MEAN_METRICS = {"max_coverage"}


def task_metrics(task: str, eval_info: dict) -> dict[str, float]:
    """The task's metrics from a `lerobot-eval` eval_info.json."""
    if task in KITCHEN_SUBTASKS:
        return kitchen_metrics_from_eval_info(eval_info, KITCHEN_SUBTASKS[task])
    successes = episode_successes(eval_info)
    metrics = {"success": sum(successes) / len(successes)}
    if task == "pusht":
        metrics["max_coverage"] = statistics.fmean(pusht_max_coverage(eval_info))
    return metrics


def episode_successes(eval_info: dict) -> list[bool]:
    """Whether each episode of a `lerobot-eval` eval_info.json succeeded, in episode order."""
    return [bool(s) for entry in eval_info["per_task"] for s in entry["metrics"]["successes"]]


def pusht_max_coverage(eval_info: dict) -> list[float]:
    """Each PushT episode's best coverage, in episode order: gym-pusht's reward is coverage / 0.95 clipped to 1,
    so the max reward is the episode's best coverage."""
    return [0.95 * float(r) for entry in eval_info["per_task"] for r in entry["metrics"]["max_rewards"]]
