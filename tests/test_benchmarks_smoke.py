"""The benchmark commands run in a tiny smoke mode and produce their tables (no timing is asserted)."""

import json
import os
import shutil
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import aga_step_cost
import numpy as np
import pytest
import torch
from msci_bench import results, runs, stats, suites, tasks

from lerobot_policy_msci.envs.configs import TACTILE_PLACE_FRONT_FEATURE, TACTILE_PLACE_TACTILE_FEATURES


def test_aga_step_cost_smoke_writes_a_table(tmp_path):
    out = tmp_path / "aga.md"
    assert aga_step_cost.main(["--smoke", "--out", str(out)]) == 0
    text = out.read_text()
    assert "| method | median step (ms) | p95 step (ms) | x sum of losses |" in text
    for method in aga_step_cost.METHODS:
        assert f"| {method} |" in text
    assert "smoke run: not a measurement" in text
    raw = json.loads(out.with_suffix(".json").read_text())["raw_step_seconds"]
    assert set(raw) == set(aga_step_cost.METHODS) and all(len(v) == 2 for v in raw.values())
    assert out.with_suffix(".png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("name", ["curve", "curve.md"])
def test_results_are_markdown_and_json_whatever_out_is_named(tmp_path, name):
    results.write_results(tmp_path / name, ["# table"], {"raw": [1]})
    assert (tmp_path / "curve.md").read_text() == "# table\n"
    assert json.loads((tmp_path / "curve.json").read_text()) == {"raw": [1]}
    assert sorted(path.name for path in tmp_path.iterdir()) == ["curve.json", "curve.md"]


def test_example_aga_loop_runs():
    import runpy

    runpy.run_path(str(Path(__file__).parents[1] / "examples" / "aga_any_training_loop.py"))


def test_toy_bimodal_smoke_writes_table_json_and_plot(tmp_path):
    import toy_bimodal

    out = tmp_path / "toy.md"
    args = ["--smoke", "--jobs", "2", "--work-dir", str(tmp_path / "work"), "--out", str(out)]
    assert toy_bimodal.main(args) == 0
    text = out.read_text()
    assert (
        "| method | W1 to both modes, 1 NFE | W1 to both modes, 2 NFE | W1 to both modes, 10 NFE | hit rate, 1 NFE"
        in text
    )
    for method in toy_bimodal.METHODS:
        assert f"| {method} |" in text
    runs = json.loads(out.with_suffix(".json").read_text())["runs"]
    assert set(runs) == set(toy_bimodal.METHODS)
    assert out.with_suffix(".png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    # Resume: a finished run is read back, not trained again (a marked cache file shows which was used).
    cached = sorted((tmp_path / "work" / "smoke").glob("*.json"))
    assert len(cached) == len(toy_bimodal.METHODS)
    marked = json.loads(cached[0].read_text())
    marked["train_s"] = 12345.0
    cached[0].write_text(json.dumps(marked))
    assert toy_bimodal.main(args) == 0
    rerun = json.loads(out.with_suffix(".json").read_text())["runs"]
    assert 12345.0 in [r["train_s"] for runs_of_method in rerun.values() for r in runs_of_method]

    # A kept run whose policy settings are not what its method resolves to now (a default changed) is retrained.
    method = next(iter(toy_bimodal.METHODS))
    kept = toy_bimodal.run_path(tmp_path / "work" / "smoke", method, 0, 4, 8, 16)
    stale = {**json.loads(kept.read_text()), "train_s": 12345.0}
    stale["settings"]["consistency_loss_reduction"] = "what an earlier default was"
    kept.write_text(json.dumps(stale))
    assert toy_bimodal.main(args) == 0
    retrained = json.loads(kept.read_text())
    assert retrained["train_s"] != 12345.0
    assert retrained["settings"] == toy_bimodal.policy_settings(4, toy_bimodal.METHODS[method])


def test_toy_two_mode_w1_is_zero_only_for_both_modes_at_their_weights():
    import toy_bimodal

    mode = toy_bimodal.MODE
    both = torch.tensor([mode, -mode] * 50)
    assert toy_bimodal.two_mode_w1(both) == pytest.approx(0.0)
    assert toy_bimodal.two_mode_w1(torch.full((100,), mode)) == pytest.approx(mode)  # one mode kept
    assert toy_bimodal.two_mode_w1(torch.zeros(100)) == pytest.approx(mode)  # between the modes
    assert toy_bimodal.two_mode_w1(torch.tensor([mode] * 75 + [-mode] * 25)) == pytest.approx(mode / 2)


def test_inference_latency_smoke_writes_a_table(tmp_path):
    import inference_latency

    out = tmp_path / "latency.md"
    assert inference_latency.main(["--smoke", "--out", str(out)]) == 0
    text = out.read_text()
    for name in inference_latency.CONFIGS:
        assert f"| {name} |" in text
    raw = json.loads(out.with_suffix(".json").read_text())["raw"]
    assert all(len(r["chunk_ms"]) == 2 and len(r["queue_ms"]) == 2 * 7 for r in raw.values())
    assert out.with_suffix(".png").is_file()


def test_experts_smoke_writes_a_table(tmp_path):
    import experts

    out = tmp_path / "experts.md"
    assert experts.main(["--smoke", "--out", str(out)]) == 0
    text = out.read_text()
    assert "| Franka Kitchen (IK expert) |" in text and "| PushT (sampling planner" in text
    raw = json.loads(out.with_suffix(".json").read_text())
    assert len(raw["kitchen_episodes"]) == 1 and raw["kitchen_episodes"][0]["steps"] == 30
    assert len(raw["pusht_episodes"]) == 1
    assert "| Tactile place (waypoint expert" in text and raw["tactile_place_episodes"][0]["steps"] == 30


def test_side_by_side_smoke_trains_evaluates_and_tables_msci_and_diffusion(tmp_path, monkeypatch):
    """Records 2 Kitchen demos, trains msci and LeRobot's diffusion for 2 steps with lerobot-train, scores
    each with lerobot-eval and times select_action: the whole runner, at a size that proves nothing."""
    import side_by_side

    out = tmp_path / "sbs.md"
    assert side_by_side.main(["--smoke", "--work-dir", str(tmp_path / "work"), "--out", str(out)]) == 0
    text = out.read_text()
    assert "| method | variant | p1 | p2 | p3 | p4 | new chunk median (ms) |" in text
    assert "| msci | 1 NFE |" in text and "| diffusion | DDPM 100 |" in text
    raw = json.loads(out.with_suffix(".json").read_text())
    assert set(raw["eval"]) == {"msci/1 NFE/seed0", "diffusion/DDPM 100/seed0"}
    assert all(r["n_episodes"] == 1 for r in raw["eval"].values())
    assert raw["latency"]["msci/1 NFE"]["parameters"] < raw["latency"]["diffusion/DDPM 100"]["parameters"] * 2
    for plot in ("sbs_success_vs_nfe.png", "sbs_success.png", "sbs_latency.png"):
        assert (tmp_path / plot).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    # The finished runs are checked against what an invocation asks for, defaults included: a run of other
    # settings stops the runner with the setting named, or with --reuse-changed is reused and listed.
    work = tmp_path / "work"
    msci_command = raw["train"]["msci/seed0"]["command"].split()
    assert runs.run_differences(msci_command, work / "train" / "msci" / "seed0") == []
    changed = suites.Method(("--policy.hidden_dim=32",), suites.nfe_variants(1), "msci, narrower")
    with pytest.raises(RuntimeError, match="policy.hidden_dim is 128 in the run, 32 now"):
        runs.train("msci", changed, 0, "kitchen", work / "demos", work, runs.SMOKE_BUDGET, threads=1)
    monkeypatch.setitem(suites.SUITES["main"], "msci", changed)
    assert side_by_side.main(["--smoke", "--work-dir", str(work), "--out", str(out), "--reuse-changed"]) == 0
    text = out.read_text()
    assert "## Reused runs whose settings differ from this invocation's" in text
    assert "- msci seed 0: policy.hidden_dim is 128 in the run, 32 now" in text
    assert "diffusion seed 0" not in text


def test_side_by_side_touch_suite_smoke_trains_with_and_without_the_tactile_images(tmp_path):
    """The vision+tactile evidence run at smoke size: lerobot-train on recorded msci_tactile_place demos
    with the tactile pads and with them excluded, then lerobot-eval on the env type. With one observation
    step, through --train-arg, and a 32 x 32 camera, as the CPU-sized touch benchmarks train. A camera size
    other than the recorded demos' is refused, and the option is tactile_place's only."""
    import side_by_side

    out = tmp_path / "touch.md"
    argv = [
        "--smoke",
        "--task",
        "tactile_place",
        "--suite",
        "touch",
        "--work-dir",
        str(tmp_path / "work"),
        "--out",
        str(out),
        "--train-arg=--policy.n_obs_steps=1",
        "--observation-size",
        "32",
    ]
    assert side_by_side.main(argv) == 0
    text = out.read_text()
    assert "`msci-record-demos --task tactile_place --observation-size 32 --episodes 2`" in text
    assert "| vision_tactile | 1 NFE |" in text and "| vision_only | 1 NFE |" in text
    assert "--policy.drop_n_last_frames=3 --policy.n_obs_steps=1`" in text  # the smoke budget's, then ours
    assert "touch helps: vision + tactile > vision only" in text
    configs = {
        name: json.loads(
            (
                tmp_path
                / "work"
                / "train"
                / name
                / "seed0"
                / "checkpoints"
                / "last"
                / "pretrained_model"
                / "config.json"
            ).read_text()
        )
        for name in ("vision_tactile", "vision_only")
    }
    assert [configs[name]["n_obs_steps"] for name in configs] == [1, 1]
    tactile = set(TACTILE_PLACE_TACTILE_FEATURES)
    assert tactile <= set(configs["vision_tactile"]["input_features"])
    assert not tactile & set(configs["vision_only"]["input_features"])
    fronts = [configs[name]["input_features"][TACTILE_PLACE_FRONT_FEATURE]["shape"] for name in configs]
    assert fronts == [[3, 32, 32]] * 2
    eval_command = json.loads(
        next((tmp_path / "work" / "eval" / "vision_only").glob("*/seed0/eval_result.json")).read_text()
    )["command"]
    assert "--env.observation_width=32 --env.observation_height=32" in eval_command
    with pytest.raises(
        SystemExit, match=r"recorded at height x width \[32, 32\], this invocation asks for \[48, 48\]"
    ):
        side_by_side.main([*argv[:-1], "48"])
    with pytest.raises(SystemExit, match="--observation-size is for --task tactile_place"):
        side_by_side.main(
            ["--smoke", "--task", "pusht", "--observation-size", "32", "--work-dir", str(tmp_path / "w2")]
        )

    import tactile_place_stages  # its envs must take the checkpoints' 32 x 32 camera, not the default 96

    stages_out = tmp_path / "stages.md"
    assert (
        tactile_place_stages.main(["--work-dir", str(tmp_path / "work"), "--smoke", "--out", str(stages_out)])
        == 0
    )
    stages_text = stages_out.read_text()
    assert "| vision_tactile | 1 |" in stages_text and "| vision_only | 1 |" in stages_text
    assert "| scripted expert (privileged) | - |" in stages_text
    episodes = json.loads(stages_out.with_suffix(".json").read_text())["episodes"]
    assert {len(by_seed["0"]) for by_seed in episodes.values()} == {1}
    assert set(episodes) == {"vision_tactile", "vision_only", "scripted expert (privileged)"}
    # A cached rollout of an earlier version (without the reach error) is rolled out again, not reused.
    cached = next((tmp_path / "work" / "train" / "vision_only" / "seed0").glob("stages_*.json"))
    cached.write_text(json.dumps([{"seed": 200000, "success": True}]))
    assert (
        tactile_place_stages.main(["--work-dir", str(tmp_path / "work"), "--smoke", "--out", str(stages_out)])
        == 0
    )
    assert "reach_error_x_mm" in json.loads(cached.read_text())[0]
    import vision_sensitivity

    sensitivity_out = tmp_path / "sensitivity.md"
    assert (
        vision_sensitivity.main(
            ["--work-dir", str(tmp_path / "work"), "--episodes", "3", "--out", str(sensitivity_out)]
        )
        == 0
    )
    rows = json.loads(sensitivity_out.with_suffix(".json").read_text())["rows"]
    assert set(rows) == {"fresh ResNet-18 / scripted expert", "vision_tactile seed 0", "vision_only seed 0"}
    assert all(set(row["spreads"]) == set(vision_sensitivity.STAGES) for row in rows.values())
    assert rows["fresh ResNet-18 / scripted expert"]["spread_x_mm"] > 1  # the expert moves toward each box
    assert sensitivity_out.with_suffix(".png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # Checkpoints that need other scenes (another chunk length here) are refused, not given the first's.
    trained = (
        tmp_path / "work" / "train" / "vision_only" / "seed0" / "checkpoints" / "last" / "pretrained_model"
    )
    other = tmp_path / "other_chunk"
    shutil.copytree(trained, other)
    config = json.loads((other / "config.json").read_text())
    config["n_action_steps"] = 1 if config["n_action_steps"] != 1 else 2
    (other / "config.json").write_text(json.dumps(config))
    with pytest.raises(SystemExit, match="n_action_steps differ between checkpoints"):
        vision_sensitivity.main(["--checkpoint", str(trained), "--checkpoint", str(other), "--episodes", "3"])
    # The prior's noise is seeded by the batch's first env seed, so a rerun gives the same episodes.
    import torch

    torch.manual_seed(1)
    tactile_place_stages.rollout(cached.parent / "checkpoints" / "last" / "pretrained_model", [200003], 2)
    assert torch.initial_seed() == 200003
    assert stages_out.with_suffix(".png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("senses_in_hand_offset", [True, False])
def test_tactile_place_stages_of_expert_episodes(senses_in_hand_offset):
    """On seed 1 the expert succeeds; placing as if the box were centred in the grasp it lifts the box and
    puts it down 11 mm off: the stage counter must tell the two apart. Doing nothing reaches no stage."""
    import numpy as np
    from tactile_place_stages import STAGES, EpisodeStages

    from lerobot_policy_msci.envs.tactile_place import HOME, MsciTactilePlaceEnv
    from lerobot_policy_msci.envs.tactile_place_expert import TactilePlaceExpert

    env = MsciTactilePlaceEnv()
    env.reset(seed=1)
    expert = TactilePlaceExpert(np.random.default_rng(1), senses_in_hand_offset=senses_in_hand_offset)
    stages = EpisodeStages()
    for _ in range(200):
        terminated = env.step(expert.act(env))[2]
        stages.update(env, terminated)
        if terminated:
            break
    got = stages.as_dict()
    assert got["grasped"] and got["lifted"]
    # The expert comes down over the box at its chosen offset along the fingers, centred across them.
    assert got["reach_error_x_mm"] == pytest.approx(1000 * abs(expert.grasp_offset), abs=3)
    assert got["reach_error_y_mm"] < 3
    if senses_in_hand_offset:
        assert got["within_10mm"] and got["within_5mm"] and got["success"] and got["final_error_mm"] < 1
        assert abs(got["final_error_x_mm"]) < 1
        # Success ends the episode where the box was put down.
        assert got["put_down_error_x_mm"] == pytest.approx(got["final_error_x_mm"], abs=0.5)
    else:
        assert not (got["within_5mm"] or got["success"]) and got["final_error_mm"] > 10
        assert got["released"]
        # Placed as if centred: the box ends off the target by its offset in the hand.
        assert got["final_error_x_mm"] == pytest.approx(got["in_hand_x_mm"], abs=2)
        assert got["put_down_error_x_mm"] == pytest.approx(got["in_hand_x_mm"], abs=2)
    assert abs(got["in_hand_x_mm"]) > 10
    env.reset(seed=1)
    idle = EpisodeStages()
    for _ in range(20):
        idle.update(env, env.step(HOME)[2])
    assert not any(idle.as_dict()[stage] for stage in STAGES)
    assert idle.as_dict()["reach_error_x_mm"] is None  # the hand never came down
    env.close()


def test_offset_carry_over_is_the_slope_of_the_x_error_on_the_in_hand_offset():
    from tactile_place_stages import offset_carry_over

    def episode(offset, error, released=True):
        return {"released": released, "in_hand_x_mm": offset, "put_down_error_x_mm": error}

    centred = [episode(o, o + 0.5) for o in (-10, -4, 3, 9)]
    slope, r, n = offset_carry_over(
        centred + [episode(5, 99, released=False), episode(None, 0, released=False)]
    )
    assert (slope, r, n) == (pytest.approx(1.0), pytest.approx(1.0), 4)
    slope, r, _ = offset_carry_over([episode(o, -0.5 * o) for o in (-10, 0, 10)])
    assert (slope, r) == (pytest.approx(-0.5), pytest.approx(-1.0))
    # A box flung metres away does not move it.
    slope, _, n = offset_carry_over(centred + [episode(5, -3758)])
    assert slope == pytest.approx(1.0) and n == 5
    assert offset_carry_over(centred[:2]) is None
    assert offset_carry_over([episode(3, e) for e in (1, 2, 3)]) is None


def test_theil_sen_slope_is_the_median_pairwise_slope_and_ignores_an_outlier():
    x = [-10, -4, 0, 3, 9]
    assert stats.theil_sen_slope(x, [2 * v + 1 for v in x]) == pytest.approx(2.0)
    assert stats.theil_sen_slope([*x, 5], [*(2 * v + 1 for v in x), -3758]) == pytest.approx(2.0)
    assert stats.theil_sen_slope([3, 3, 3], [1, 2, 3]) is None


def test_tactile_probe_reads_the_in_hand_offset_from_the_pads_observations():
    """Mid-carry, the pads' images as the env observes them (uint8, as the demos store them) give the centre of
    the part of the box's side on the pads, along world x, as the expert left it in the grasp."""
    from tactile_probe import pads_offset_mm

    from lerobot_policy_msci.envs.tactile_place import PAD_HALF_WIDTH, MsciTactilePlaceEnv
    from lerobot_policy_msci.envs.tactile_place_expert import TactilePlaceExpert

    env = MsciTactilePlaceEnv()
    offsets = []
    for seed in (1, 2):
        env.reset(seed=seed)
        expert = TactilePlaceExpert(np.random.default_rng(seed))
        while expert.phase < 4:
            observation = env.step(expert.act(env))[0]
        pads = [
            torch.from_numpy(observation["pixels"][name]).permute(2, 0, 1).float() / 255
            for name in ("tactile_left", "tactile_right")
        ]
        in_hand = env.box_pose()[0][0] - env.hand_position()[0]
        half_x = env.box_half_size[0]
        patch = (max(in_hand - half_x, -PAD_HALF_WIDTH) + min(in_hand + half_x, PAD_HALF_WIDTH)) / 2
        offsets.append(pads_offset_mm(*pads))
        assert offsets[-1] == pytest.approx(1000 * patch, abs=1.5), seed
    assert abs(offsets[0] - offsets[1]) > 3  # two different grasps, told apart
    env.close()


def test_tactile_probe_cross_validated_r2_tells_a_readable_target_from_noise():
    from tactile_probe import ridge_cv_r2

    rng = np.random.default_rng(0)
    features = rng.normal(size=(200, 16))
    readable = features @ rng.normal(size=16) + 0.1 * rng.normal(size=200)
    assert ridge_cv_r2(features, readable) > 0.95
    assert ridge_cv_r2(features, rng.normal(size=200)) < 0.1


def test_touch_verdict_needs_more_successes_and_a_lower_offset_slope():
    """Touch helps only when vision + tactile succeeds more often beyond luck and carries less of the in-hand
    offset over (bootstrap); the lift target is checked for both inputs."""
    from tactile_place_stages import offset_carry_over, slope_lower_p, touch_lines

    rng = np.random.default_rng(0)

    def episodes(successes, carried, lifted=50):
        offsets = rng.uniform(-12, 12, 50)
        return [
            {
                "success": i < successes,
                "lifted": i < lifted,
                "released": True,
                "in_hand_x_mm": float(o),
                "put_down_error_x_mm": float(carried * o + rng.normal(0, 1)),
            }
            for i, o in enumerate(offsets)
        ]

    makes_up, places_centred = episodes(30, 0.0), episodes(5, 1.0, lifted=35)
    assert slope_lower_p(makes_up, places_centred) < 0.05
    assert slope_lower_p(places_centred, makes_up) > 0.95
    assert slope_lower_p(makes_up[:2], places_centred) is None
    text = "\n".join(
        touch_lines({"touch_vision_tactile": {0: makes_up}, "touch_vision_only": {0: places_centred}})
    )
    assert "- **met**: touch helps" in text and "success 30/50 vs 5/50 episodes" in text
    slopes = [offset_carry_over(eps)[0] for eps in (makes_up, places_centred)]
    assert slopes == [pytest.approx(0.0, abs=0.1), pytest.approx(1.0, abs=0.1)]
    assert f"(slope) {slopes[0]:.2f} vs {slopes[1]:.2f}, bootstrap" in text
    assert "lifted 1.00 vs 0.70: **missed**" in text
    # More successes alone are not enough; nor is a pair with one input missing.
    same_slope = "\n".join(
        touch_lines({"vision_tactile": {0: episodes(30, 1.0)}, "vision_only": {0: episodes(5, 1.0)}})
    )
    assert "- not shown: touch helps" in same_slope and "lifted 1.00 vs 1.00: met" in same_slope
    assert touch_lines({"vision_tactile": {0: makes_up}}) == []


def test_side_by_side_kitchen_tasks_score_the_subtasks_their_episodes_need():
    """The one-subtask Kitchen task records and evaluates with one subtask per episode and reports p1 only;
    the four-subtask task reports p1..p4 from the same per-episode counts of completed subtasks."""
    one = tasks.TASKS["kitchen_one_subtask"]
    assert one.record_args[-2:] == ("--num-subtasks", "1") and "--env.num_subtasks=1" in one.env_args
    eval_info = {"per_task": [{"metrics": {"sum_rewards": [1.0, 0.0, 1.0, 1.0]}}]}
    assert tasks.task_metrics("kitchen_one_subtask", eval_info) == {"p1": 0.75}
    assert tasks.task_metrics("kitchen", eval_info) == {"p1": 0.75, "p2": 0.0, "p3": 0.0, "p4": 0.0}
    with pytest.raises(ValueError, match="num_subtasks"):
        tasks.task_metrics("kitchen_one_subtask", {"per_task": [{"metrics": {"sum_rewards": [2.0]}}]})


def test_side_by_side_targets_are_checked_for_every_msci_objective_in_the_suite():
    """Each msci* method is held to the targets against the baselines present; the AGA step cost only where
    AGA trains; a miss is reported as one. The p values (pooled 40 episodes a side) agree with
    scipy.stats.fisher_exact(..., alternative="greater")."""
    methods = {name: suites.MAIN_METHODS[name] for name in ("msci", "shortcut", "flow_matching", "diffusion")}
    methods["msci_no_aga_mean_frac8"] = suites.CONSISTENCY_METHODS["msci_no_aga_mean_frac8"]
    seeds = [0, 1]
    p1 = {
        ("msci", "1 NFE"): [0.50, 0.40],
        ("msci_no_aga_mean_frac8", "1 NFE"): [0.30, 0.30],
        ("shortcut", "1 NFE"): [0.40, 0.40],
        ("diffusion", "DDPM 100"): [0.45, 0.45],
    }
    evaluated = {
        (name, label, s): {"p1": scores[i], "n_episodes": 20}
        for (name, label), scores in p1.items()
        for i, s in enumerate(seeds)
    }
    chunk_ms = {"msci": 4.0, "msci_no_aga_mean_frac8": 20.0, "diffusion": 400.0}
    latencies = {(name, label): {"chunk_ms": [chunk_ms[name]] * 3} for name, label in p1 if name in chunk_ms}
    update_s = {
        "msci": 0.6,
        "msci_no_aga_mean_frac8": 0.3,
        "shortcut": 0.3,
        "flow_matching": 0.2,
        "diffusion": 0.3,
    }
    trained = {(name, s): {"update_s": update_s[name]} for name in methods for s in seeds}

    lines = stats.target_lines(methods, trained, evaluated, latencies, seeds, ["p1"])
    targets = [line for line in lines if line.startswith("- ")]
    assert targets == [
        "- met: msci 1 NFE >= Shortcut 1 NFE: p1 0.450 vs 0.400 (18/40 vs 16/40 episodes, one-sided Fisher p 0.41)",
        "- met: msci 1 NFE within 2 points of diffusion DDPM 100: p1 0.450 vs 0.450 (18/40 vs 18/40 episodes,"
        " one-sided Fisher p 0.59)",
        "- met: msci chunk latency >= 30x lower than diffusion DDPM 100: 100x",
        "- **missed**: msci: an AGA training step <= 2.5x a plain flow-matching step: 3.00x",
        "- **missed**: msci_no_aga_mean_frac8 1 NFE >= Shortcut 1 NFE: p1 0.300 vs 0.400 (12/40 vs 16/40 episodes,"
        " one-sided Fisher p 0.88)",
        "- **missed**: msci_no_aga_mean_frac8 1 NFE within 2 points of diffusion DDPM 100: p1 0.300 vs 0.450"
        " (12/40 vs 18/40 episodes, one-sided Fisher p 0.95)",
        "- **missed**: msci_no_aga_mean_frac8 chunk latency >= 30x lower than diffusion DDPM 100: 20x",
    ]
    assert (
        stats.target_lines(
            {"flow_matching": methods["flow_matching"]}, trained, evaluated, latencies, seeds, ["p1"]
        )
        == []
    )
    # `--train-arg` comes after a method's own arguments: AGA turned off (or on) there decides the step-cost line.
    aga_off = stats.target_lines(
        methods, trained, evaluated, latencies, seeds, ["p1"], ("--policy.use_aga=false",)
    )
    assert not any("AGA training step" in line for line in aga_off)
    aga_on = stats.target_lines(
        methods, trained, evaluated, latencies, seeds, ["p1"], ("--policy.use_aga=true",)
    )
    assert (
        "- met: msci_no_aga_mean_frac8: an AGA training step <= 2.5x a plain flow-matching step: 1.50x"
        in aga_on
    )


@pytest.mark.parametrize(
    "touch_hits, no_touch_hits, verdict",
    [
        ((2, 1), (1, 0), "not shown (within noise"),  # 3 vs 1 of 100: what the 64 x 64 CPU run measured
        ((12, 10), (3, 2), "met"),
        ((1, 0), (6, 5), "**missed**"),
        ((0, 0), (0, 0), "not shown (both 0"),
    ],
)
def test_side_by_side_touch_target_is_met_only_beyond_noise(touch_hits, no_touch_hits, verdict):
    """ "Touch helps" claims a gain: a higher mean success is not enough, the pooled episodes must show it
    (one-sided Fisher p < 0.05); a loss is a miss only on the same test."""
    methods = dict(suites.TOUCH_METHODS)
    seeds = [0, 1]
    hits = {"vision_tactile": touch_hits, "vision_only": no_touch_hits}
    evaluated = {
        (name, "1 NFE", s): {"success": hits[name][i] / 50, "n_episodes": 50}
        for name in methods
        for i, s in enumerate(seeds)
    }
    lines = stats.target_lines(methods, {}, evaluated, {}, seeds, ["success"])
    targets = [line for line in lines if line.startswith("- ")]
    assert len(targets) == 1 and targets[0].startswith(f"- {verdict}"), targets
    assert f"({sum(touch_hits)}/100 vs {sum(no_touch_hits)}/100 episodes, one-sided Fisher p" in targets[0]


@pytest.mark.parametrize(
    "task, lr_args, lr",
    [
        ("tactile_place", [], 1e-4),  # its from-scratch ResNet-18s collapse at the state-only tasks' 5e-4
        ("pusht", [], 5e-4),
        ("kitchen_one_subtask", [], 5e-4),
        ("tactile_place", ["--lr", "3e-4"], 3e-4),  # an explicit --lr wins
    ],
)
def test_side_by_side_learning_rate_defaults_to_the_tasks(task, lr_args, lr, tmp_path, monkeypatch):
    import side_by_side

    class Recorded(Exception):  # noqa: N818 - a control-flow signal, not an error
        pass

    def record_demos(task, work, budget):
        raise Recorded(budget)

    monkeypatch.setattr(side_by_side, "record_demos", record_demos)
    with pytest.raises(Recorded) as recorded:
        side_by_side.main(
            [
                "--task",
                task,
                "--suite",
                "baselines" if task != "tactile_place" else "touch",
                "--work-dir",
                str(tmp_path),
                *lr_args,
            ]
        )
    assert recorded.value.args[0].lr == lr


def test_vision_sensitivity_measures():
    """Relative spread: 0 when every episode gives the same activations, std / mean |x| otherwise; the chunk
    columns: an action that follows the box at half its offset has half its spread and correlation 1, a
    constant one has none (correlation undefined: None, not a number)."""
    import numpy as np
    import torch
    from vision_sensitivity import chunk_sensitivity, relative_spread

    assert relative_spread(torch.ones(5, 2, 3)) == 0.0
    two = torch.tensor([[1.0, 3.0], [3.0, 1.0]])  # per unit: std sqrt(2), mean |x| 2
    assert relative_spread(two) == pytest.approx(2**0.5 / 2)
    boxes = np.array([[0.01, -0.02], [0.03, 0.0], [-0.02, 0.02]])
    follows = chunk_sensitivity(boxes / 2, boxes)
    assert follows["spread_x_mm"] == pytest.approx(1000 * boxes[:, 0].std() / 2)
    assert follows["corr_x"] == pytest.approx(1.0) and follows["corr_y"] == pytest.approx(1.0)
    blind = chunk_sensitivity(np.zeros((3, 2)), boxes)
    assert blind["spread_x_mm"] == 0.0 and blind["corr_x"] is None


def test_one_sided_sign_p_is_the_binomial_tail():
    assert stats.one_sided_sign_p(3, 0) == pytest.approx(1 / 8)
    assert stats.one_sided_sign_p(2, 1) == pytest.approx(4 / 8)
    assert stats.one_sided_sign_p(0, 3) == pytest.approx(1.0)
    assert stats.one_sided_sign_p(0, 0) == pytest.approx(1.0)
    with pytest.raises(ValueError, match="counts"):
        stats.one_sided_sign_p(-1, 2)


def test_one_sided_fisher_p_is_the_hypergeometric_tail():
    """Worked by hand: 2 of 2 against 0 of 2 pools 2 successes; a takes both in 1 of the C(4, 2) = 6 ways.
    The test is one-sided (a's gain), so swapping the sides gives the other tail, and bad counts are refused."""
    assert stats.one_sided_fisher_p(2, 2, 0, 2) == pytest.approx(1 / 6)
    assert stats.one_sided_fisher_p(0, 2, 2, 2) == pytest.approx(1.0)
    assert stats.one_sided_fisher_p(1, 2, 1, 2) == pytest.approx(5 / 6)  # P(a gets 1 or 2 of the 2 pooled)
    with pytest.raises(ValueError, match=r"successes_b must be in \[0, episodes_b=3\], got 4"):
        stats.one_sided_fisher_p(1, 2, 4, 3)


def test_side_by_side_pusht_metrics_and_every_task_plots_one_of_its_metrics():
    """PushT reports success and mean max coverage (gym-pusht's reward is coverage / 0.95, clipped); each task's
    plotted metric is one the task reports."""
    eval_info = {
        "per_task": [
            {"metrics": {"successes": [True, False], "max_rewards": [1.0, 0.2], "sum_rewards": [1.0, 0.0]}}
        ]
    }
    assert tasks.task_metrics("pusht", eval_info) == pytest.approx({"success": 0.5, "max_coverage": 0.57})
    for name, task in tasks.TASKS.items():
        assert task.headline in tasks.task_metrics(name, eval_info), name


def test_side_by_side_reuses_an_evaluation_only_with_the_same_lerobot_eval_arguments(tmp_path, monkeypatch):
    """A finished evaluation of 20 episodes is not reported as one of 50: another episode count runs again."""
    calls = []

    def fake_lerobot_eval(cmd, log, threads):
        calls.append(cmd)
        n_episodes = int(next(a for a in cmd if a.startswith("--eval.n_episodes=")).split("=")[1])
        out_dir = Path(next(a for a in cmd if a.startswith("--output_dir=")).split("=", 1)[1])
        out_dir.mkdir(parents=True, exist_ok=True)
        per_task = [{"metrics": {"successes": [True] * n_episodes, "max_rewards": [1.0] * n_episodes}}]
        (out_dir / "eval_info.json").write_text(
            json.dumps({"overall": {"n_episodes": n_episodes}, "per_task": per_task})
        )
        return 1.0, 0

    monkeypatch.setattr(runs, "run_logged", fake_lerobot_eval)
    variant = suites.nfe_variants(1)[0]
    budget = replace(runs.SMOKE_BUDGET, eval_episodes=20)
    first = runs.evaluate("msci", variant, 0, "pusht", tmp_path, budget, threads=1)
    assert runs.evaluate("msci", variant, 0, "pusht", tmp_path, budget, threads=1) == first
    assert len(calls) == 1
    more = runs.evaluate("msci", variant, 0, "pusht", tmp_path, replace(budget, eval_episodes=50), threads=1)
    assert (first["n_episodes"], more["n_episodes"], len(calls)) == (20, 50, 2)


def test_line_chart_dodges_only_the_points_that_series_share_and_keeps_their_order():
    """Nine one-NFE ablation points at NFE 1 hid each other: the points at a shared x are spread apart in series
    order, and an x only one series has (the default's 3, 5, 10 NFE) stays where it is."""
    from msci_bench.results import LOG_DODGE_SPAN, log_dodged_xs

    drawn = log_dodged_xs([[1, 3, 10], [1], [1], [1, 10]])
    at_one = [xs[0] for xs in drawn]
    assert at_one == sorted(at_one) and len(set(at_one)) == 4
    assert at_one[0] == pytest.approx(10 ** (-LOG_DODGE_SPAN / 2))
    assert at_one[-1] == pytest.approx(10 ** (LOG_DODGE_SPAN / 2))
    assert drawn[0][1] == 3
    assert drawn[0][2] == pytest.approx(10 * 10 ** (-LOG_DODGE_SPAN / 2))
    assert drawn[3][1] == pytest.approx(10 * 10 ** (LOG_DODGE_SPAN / 2))
    assert log_dodged_xs([[1, 2]]) == [[1, 2]]


def test_learning_curve_smoke_trains_resumes_and_scores_average_and_online_weights(tmp_path):
    """Two Kitchen demos, one 4-step lerobot-train run with a checkpoint every 2 steps and the weight average,
    each checkpoint scored with lerobot-eval, the last ones also with the online weights; then a cut-off run is
    scored as far as it got without training (--eval-only), and resumes from its last complete checkpoint, its
    half-written one deleted, not reused. A work dir that has lost the run reports it from the earlier results."""
    import learning_curve

    work, out = tmp_path / "work", tmp_path / "curve.md"
    argv = ["--smoke", "--variants", "fast_ema", "--work-dir", str(work), "--out", str(out)]
    assert learning_curve.main(argv) == 0
    text = out.read_text()
    first = tmp_path / "first.json"
    shutil.copy(out.with_suffix(".json"), first)
    first_table = [line for line in text.splitlines() if line.startswith("| fast_ema")]
    assert "| fast_ema | 2 |" in text and "| fast_ema | 4 |" in text
    assert "| fast_ema (online weights) | 4 |" in text
    assert (
        "| variant | p1 ≥ 0.5 | p1 ≥ 0.8 | p1 ≥ 0.95 | p1, mean of the last (up to) 3 checkpoints |" in text
    )
    raw = json.loads(out.with_suffix(".json").read_text())["points"]
    assert all(r[0]["episodes"] == 1 for r in raw["fast_ema"].values())
    for plot in ("curve_vs_minutes.png", "curve_vs_steps.png"):
        assert (tmp_path / plot).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    run = work / "train" / "fast_ema" / "seed0"
    online = json.loads(
        (run / "checkpoints" / "000004" / "pretrained_model_online" / "config.json").read_text()
    )
    assert online["use_ema_weights"] is False

    # Cut the run back: the step-4 checkpoint half-written (its weights truncated), `last` pointing at it.
    weights = run / "checkpoints" / "000004" / "pretrained_model" / "model.safetensors"
    weights.write_bytes(weights.read_bytes()[:100])
    timing = work / "train" / "fast_ema" / "seed0.timing.json"
    saved = json.loads(timing.read_text())
    saved["segments"][0]["checkpoints"].pop("4")
    timing.write_text(json.dumps(saved))
    # --eval-only scores what is there and trains nothing: the half-written checkpoint goes, none replaces it.
    assert learning_curve.main([*argv, "--eval-only"]) == 0
    assert (
        not (run / "checkpoints" / "000004").exists() and len(json.loads(timing.read_text())["segments"]) == 1
    )
    text = out.read_text()
    assert "| fast_ema | 2 |" in text and "| fast_ema | 4 |" not in text
    assert (
        "unfinished (--eval-only or --train-minutes; scored as far as trained): fast_ema seed 0 to step 2 of 4"
        in text
    )
    assert "1 torch thread(s) per training (None: not recorded), 1 per evaluation" in text
    # Under a time budget the newest checkpoint of a run it cut short is scored even where --eval-steps skips it.
    assert learning_curve.main([*argv, "--eval-only", "--train-minutes", "60", "--eval-steps", "4"]) == 0
    assert "| fast_ema | 2 |" in out.read_text() and "at most 60 minutes each" in out.read_text()
    with pytest.raises(SystemExit, match="no run has been trained"):
        learning_curve.main([*argv, "--eval-only", "--seeds", "1"])
    assert learning_curve.main([*argv, "--train-only"]) == 0
    assert learning_curve.is_complete_checkpoint(run / "checkpoints" / "000004")
    assert (run / "checkpoints" / "last").resolve().name == "000004"
    segments = json.loads(timing.read_text())["segments"]
    assert len(segments) == 2 and set(segments[1]["checkpoints"]) == {"4"}
    assert segments[1]["offset_s"] == segments[0]["checkpoints"]["2"]
    assert (work / "train" / "fast_ema" / "seed0.train1.log").is_file()

    # A work dir without the run (its checkpoints gone) takes it from the earlier results, neither trained nor
    # scored; only the same budget and evaluation seeds are taken, and a run in no file is still missing.
    gone, merged = tmp_path / "gone", tmp_path / "merged.md"
    again = [
        "--smoke",
        "--variants",
        "fast_ema",
        "--work-dir",
        str(gone),
        "--out",
        str(merged),
        "--eval-only",
    ]
    assert learning_curve.main([*again, "--earlier-results", str(first)]) == 0
    assert not (gone / "train").exists()
    assert [line for line in merged.read_text().splitlines() if line.startswith("| fast_ema")] == first_table
    assert "fast_ema seed(s) 0" in merged.read_text()
    assert "1 torch thread(s) per training" in merged.read_text()
    with pytest.raises(SystemExit, match="budget differs: train_minutes None there, 60.0 here"):
        learning_curve.main([*again, "--earlier-results", str(first), "--train-minutes", "60"])
    with pytest.raises(SystemExit, match="scored with lerobot-eval --seed=200000, not --seed=7"):
        learning_curve.main([*again, "--earlier-results", str(first), "--eval-seed", "7"])
    # Runs trained with other settings (a variant's, or the base settings since changed) are refused.
    other_settings = tmp_path / "other_settings.json"
    recorded = json.loads(first.read_text())
    recorded["train_args"]["fast_ema"] = recorded["train_args"]["fast_ema"][:-1]
    other_settings.write_text(json.dumps(recorded))
    with pytest.raises(SystemExit, match="fast_ema was trained with other settings"):
        learning_curve.main([*again, "--earlier-results", str(other_settings)])
    # A run in neither is reported as not trained (unfinished at step 0).
    assert learning_curve.main([*again, "--earlier-results", str(first), "--seeds", "0", "1"]) == 0
    assert "fast_ema seed 1 to step 0 of 4" in merged.read_text()
    with pytest.raises(SystemExit, match="no run has been trained"):
        learning_curve.main([*again, "--seeds", "0"])


def test_learning_curve_smoke_trains_and_scores_lerobots_diffusion_baseline(tmp_path):
    import learning_curve

    work, out = tmp_path / "work", tmp_path / "curve.md"
    argv = ["--smoke", "--variants", "diffusion", "--work-dir", str(work), "--out", str(out)]
    assert learning_curve.main(argv) == 0
    text = out.read_text()
    assert "| diffusion | 4 |" in text and "instead of the base: --policy.type=diffusion" in text
    kept = json.loads((work / "demos" / "meta" / "info.json").read_text())["total_episodes"]
    assert f"demos: {kept} kept of 2 " in text
    model = work / "train" / "diffusion" / "seed0" / "checkpoints" / "000004" / "pretrained_model"
    assert json.loads((model / "config.json").read_text())["type"] == "diffusion"


def test_learning_curve_smoke_with_joint_targets_and_one_demo_subtask_records_trains_and_evaluates(tmp_path):
    import learning_curve

    work, out = tmp_path / "work", tmp_path / "curve.md"
    argv = ["--smoke", "--variants", "one_obs", "--action-mode", "joint_position", "--work-dir", str(work)]
    argv += ["--demo-subtask", "light switch"]
    assert learning_curve.main([*argv, "--out", str(out)]) == 0
    info = json.loads((work / "demos" / "meta" / "info.json").read_text())
    assert info["features"]["action"]["names"][0] == "joint_position_0"
    settings = json.loads((work / "demos.json").read_text())
    assert settings["action_mode"] == "joint_position" and settings["subtasks"] == ["light switch"]
    record_log = (work / "record.log").read_text()  # the recorder counts the kept demos per subtask
    assert "; light switch: " in record_log and "slide cabinet: " not in record_log
    result = json.loads((work / "eval" / "one_obs" / "seed0" / "000004" / "eval_result.json").read_text())
    assert "--env.action_mode=joint_position" in result["command"]
    text = out.read_text()
    assert (
        "--action-mode joint_position --subtasks 'light switch'" in text and "does the light switch" in text
    )
    # Other evaluation episodes go to their own folder; the trained run and the first scores stay.
    assert learning_curve.main([*argv, "--eval-seed", "123", "--out", str(out)]) == 0
    again = json.loads((work / "eval_123" / "one_obs" / "seed0" / "000004" / "eval_result.json").read_text())
    assert "--seed=123" in again["command"] and (work / "eval" / "one_obs" / "seed0" / "000004").is_dir()
    with pytest.raises(SystemExit, match="holds demos recorded with"):
        learning_curve.main(["--smoke", "--variants", "one_obs", "--work-dir", str(work), "--out", str(out)])


def test_learning_curve_smoke_on_the_four_subtask_chain_in_a_fixed_order(tmp_path):
    import learning_curve

    work, out = tmp_path / "work", tmp_path / "chain.md"
    order = ["microwave", "kettle", "light switch", "slide cabinet"]
    argv = ["--smoke", "--variants", "one_obs", "--num-subtasks", "4", "--demo-subtasks", *order]
    assert learning_curve.main([*argv, "--work-dir", str(work), "--out", str(out)]) == 0
    settings = json.loads((work / "demos.json").read_text())
    assert settings["num_subtasks"] == 4 and settings["subtasks"] == order
    assert "microwave: " in (work / "record.log").read_text()
    result = json.loads((work / "eval" / "one_obs" / "seed0" / "000004" / "eval_result.json").read_text())
    assert "--env.num_subtasks=4" in result["command"] and {"p1", "p4"} <= result.keys()
    text = out.read_text()
    assert "four-subtask Kitchen chain, p4 at 1 NFE" in text and "| p4 per seed |" in text
    assert "| variant | step | p1 | p2 | p3 | p4 |" in text and "| one_obs | 4 | " in text
    assert "--num-subtasks 4" in text and "the microwave then the kettle then the light switch" in text
    # An order shorter than the task is refused before anything runs.
    with pytest.raises(SystemExit):
        learning_curve.main([*argv[:-1], "--work-dir", str(tmp_path / "short"), "--out", str(out)])
    assert not (tmp_path / "short").exists()


def test_learning_curve_smoke_on_pusht_records_trains_and_scores_coverage(tmp_path):
    import learning_curve

    work, out = tmp_path / "work", tmp_path / "pusht.md"
    argv = ["--smoke", "--task", "pusht", "--variants", "one_obs", "--work-dir", str(work), "--out", str(out)]
    assert learning_curve.main(argv) == 0
    assert json.loads((work / "demos.json").read_text())["task"] == "pusht"
    info = json.loads((work / "demos" / "meta" / "info.json").read_text())
    assert "observation.environment_state" in info["features"]
    result = json.loads((work / "eval" / "one_obs" / "seed0" / "000004" / "eval_result.json").read_text())
    assert "--env.type=pusht" in result["command"] and 0.0 <= result["max_coverage"] <= 0.95
    text = out.read_text()
    assert "PushT (state observations), max_coverage at 1 NFE" in text
    assert "| max_coverage ≥ 0.9 |" in text and "| one_obs | 4 | " in text
    assert "--task pusht --obs-type environment_state_agent_pos" in text
    # Kitchen's options are refused for PushT, and Kitchen demos are not reused for it.
    with pytest.raises(SystemExit):
        learning_curve.main([*argv, "--num-subtasks", "4"])
    kitchen = ["--smoke", "--variants", "one_obs", "--work-dir", str(work), "--out", str(out)]
    with pytest.raises(SystemExit, match="holds demos recorded with"):
        learning_curve.main(kitchen)
    # The planner's top_k is a demo setting: other demos are not reused for it, and Kitchen refuses it.
    with pytest.raises(SystemExit, match="holds demos recorded with"):
        learning_curve.main([*argv, "--demo-expert-top-k", "1"])
    with pytest.raises(SystemExit):
        learning_curve.main([*kitchen, "--demo-expert-top-k", "1"])
    top_1 = learning_curve.Budget(4, 2, 4, 2, 1, 1, 0, task="pusht", demo_expert_top_k=1)
    assert learning_curve.record_args(top_1)[-2:] == ["--expert-top-k", "1"]
    # inference_settings reads the task from the demos: PushT's episode length, its coverage, a paired sign test.
    import inference_settings

    settings_out = tmp_path / "settings.md"
    assert (
        inference_settings.main(
            [
                *("--variant", "one_obs", "--step", "4", "--eval-episodes", "1", "--eval-jobs", "1"),
                *("--settings", "as_trained", "chunk1", "--work-dir", str(work), "--out", str(settings_out)),
            ]
        )
        == 0
    )
    text = settings_out.read_text()
    assert "Inference settings: PushT (state observations), max_coverage" in text
    assert "| chunk1 | `--policy.n_action_steps=1` |" in text and " episodes) |" in text
    result = json.loads(
        (work / "eval" / "one_obs_chunk1" / "seed0" / "000004" / "eval_result.json").read_text()
    )
    assert "--env.episode_length=300" in result["command"] and "--env.type=pusht" in result["command"]


def test_inference_settings_smoke_scores_one_checkpoint_under_each_setting(tmp_path):
    import inference_settings

    work, out = tmp_path / "work", tmp_path / "settings.md"
    argv = ["--smoke", "--settings", "as_trained", "ensemble", "--work-dir", str(work), "--out", str(out)]
    assert inference_settings.main(argv) == 0
    text = out.read_text()
    assert "| as_trained | `(none)` |" in text
    assert "| ensemble | `--policy.n_action_steps=1 --policy.temporal_ensemble_coeff=0.01` |" in text
    # lerobot-eval applied the overrides to the checkpoint's config.
    log = (work / "eval" / "demo_ensemble" / "seed0" / "000004.eval.log").read_text()
    assert "'temporal_ensemble_coeff': 0.01" in log and "'n_action_steps': 1" in log
    assert out.with_suffix(".png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_every_learning_curve_variant_is_a_valid_lerobot_train_command(tmp_path):
    import learning_curve
    from msci_bench.overrides import train_config

    budget = learning_curve.Budget(28, 14, 8, 2, 1, 1, 0)
    for name, variant in learning_curve.VARIANTS.items():
        cmd = learning_curve.train_command(variant, 0, tmp_path / "demos", tmp_path / name, budget)
        config = train_config(cmd[1:])
        assert config.steps == 28, name
        if variant.base == suites.DIFFUSION_SIZE:
            assert config.policy.type == "diffusion" and list(config.policy.down_dims) == [48, 96, 192]
        else:  # the consistency schedule is spread over the run's steps
            assert config.policy.type == "msci" and config.policy.consistency_schedule_steps == 28, name


def make_demo_train_args(tmp_path: Path, **env: str) -> set[str]:
    """The --policy arguments examples/demo.sh hands lerobot-train, read from stand-ins for the recorder and
    lerobot-train on the PATH (the stand-in trainer stops the script)."""
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir(exist_ok=True)
    (bin_dir / "msci-record-demos").write_text(
        '#!/bin/bash\nwhile [ "$1" != --root ]; do shift; done; mkdir -p "$2/meta"; echo {} > "$2/meta/info.json"\n'
    )
    (bin_dir / "lerobot-train").write_text(f'#!/bin/bash\nprintf "%s\\n" "$@" > {tmp_path}/args; exit 3\n')
    for stub in bin_dir.iterdir():
        stub.chmod(0o755)
    out = tmp_path / f"demo_{len(list(tmp_path.iterdir()))}"
    proc = subprocess.run(
        ["bash", str(Path(__file__).parents[1] / "examples" / "demo.sh")],
        env={**os.environ, "PATH": f"{bin_dir}:{os.environ['PATH']}", "OUT": str(out), **env},
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 3, proc.stdout + proc.stderr
    args = set((tmp_path / "args").read_text().split())
    return {a for a in args if a.startswith("--policy.")} - {
        "--policy.push_to_hub=false",
        "--policy.device=cpu",
    }


def test_make_demo_trains_with_the_learning_curve_variants_that_measure_it(tmp_path):
    import learning_curve

    def variant_args(name: str) -> set[str]:
        variant = learning_curve.VARIANTS[name]
        return {*variant.base, *variant.train_args, "--policy.consistency_schedule_steps=2800"}

    # The default (slide-cabinet demos, every frame, widened state ranges) is demo_all_frames_state_range; random
    # one-subtask demos keep Diffusion Policy's 7 dropped frames and LeRobot's ranges, the `demo` variant.
    assert make_demo_train_args(tmp_path) == variant_args("demo_all_frames_state_range")
    assert make_demo_train_args(tmp_path, DEMO_SUBTASKS="random") == {
        *variant_args("demo"),
        "--policy.drop_n_last_frames=7",
        "--policy.min_state_range=0",
    }


def test_learning_curve_smoke_on_tactile_place_with_and_without_touch(tmp_path, capsys, monkeypatch):
    """The touch issue's curves: tactile-place demos at the camera size asked for, one run with the finger pads
    and one without, scored by lerobot-eval on the env type at that size; then their stages at a step of
    the curve. Touch variants are refused on the state tasks and the state variants on tactile place."""
    import learning_curve
    import tactile_place_stages

    work, out = tmp_path / "work", tmp_path / "touch.md"
    variants = ["--variants", "touch_vision_tactile", "touch_vision_only"]
    argv = ["--smoke", "--task", "tactile_place", *variants, "--observation-size", "32"]
    argv += ["--work-dir", str(work), "--out", str(out)]
    assert learning_curve.main(argv) == 0
    assert json.loads((work / "demos.json").read_text())["observation_size"] == 32
    configs = {
        name: json.loads(
            (
                work
                / "train"
                / name
                / "seed0"
                / "checkpoints"
                / "000004"
                / "pretrained_model"
                / "config.json"
            ).read_text()
        )
        for name in ("touch_vision_tactile", "touch_vision_only")
    }
    tactile = set(TACTILE_PLACE_TACTILE_FEATURES)
    assert tactile <= set(configs["touch_vision_tactile"]["input_features"])
    assert not tactile & set(configs["touch_vision_only"]["input_features"])
    for config in configs.values():
        assert config["input_features"][TACTILE_PLACE_FRONT_FEATURE]["shape"] == [3, 32, 32]
        assert (config["optimizer_lr"], config["n_obs_steps"], config["tactile_min_size"]) == (1e-4, 1, 32)
        assert config["center_trunk_gradients"]
    result = json.loads(
        (work / "eval" / "touch_vision_only" / "seed0" / "000004" / "eval_result.json").read_text()
    )
    assert "--env.type=msci_tactile_place" in result["command"]
    assert "--env.observation_width=32" in result["command"] and 0.0 <= result["success"] <= 1.0
    text = out.read_text()
    assert "tactile place, success at 1 NFE" in text and "| touch_vision_only | 4 | " in text
    assert "`msci-record-demos --task tactile_place --observation-size 32`" in text
    # The variants' arguments are shown against the touch settings, not make demo's.
    assert "base settings (the touch settings): `" + " ".join(learning_curve.TOUCH_TRAIN_ARGS) + "`" in text
    assert "| touch_vision_tactile | `--policy.drop_n_last_frames=0 --policy.min_state_range=0.05` —" in text
    # Demos at another camera size are not reused; the option and the variants belong to tactile place.
    with pytest.raises(SystemExit, match="holds demos recorded with"):
        learning_curve.main([*argv[:6], "--observation-size", "48", *argv[8:]])
    for wrong in (
        ["--smoke", "--variants", "touch_vision_only"],
        ["--smoke", "--task", "tactile_place", "--variants", "one_obs"],
        ["--smoke", "--variants", "one_obs", "--observation-size", "32"],
    ):
        with pytest.raises(SystemExit):
            learning_curve.main([*wrong, "--work-dir", str(tmp_path / "w2")])
    assert "its inputs are for tactile_place, not --task kitchen" in capsys.readouterr().err
    stages_out = tmp_path / "stages.md"
    stages = ["--work-dir", str(work), "--step", "4", "--smoke", "--out", str(stages_out)]
    assert tactile_place_stages.main(stages) == 0
    stages_text = stages_out.read_text()
    assert "| touch_vision_tactile | 1 |" in stages_text and "| touch_vision_only | 1 |" in stages_text
    assert "checkpoints: step 4 of every run" in stages_text
    assert list((work / "train" / "touch_vision_only" / "seed0" / "checkpoints" / "000004").glob("stages_*"))
    with pytest.raises(SystemExit, match="no checkpoints"):
        tactile_place_stages.main([*stages[:3], "6", *stages[4:]])
    # The probe of what the pads' tokens carry and what the actions use.
    import tactile_probe

    probe_out = tmp_path / "probe" / "probe.md"
    probe = ["--smoke", "--work-dir", str(work), "--threads", "1", "--out", str(probe_out)]
    assert tactile_probe.main(probe) == 0
    probe_text = probe_out.read_text()
    rows = {
        line.split(" | ")[0].strip("| "): [cell.strip() for cell in line.strip("|").split("|")[3:]]
        for line in probe_text.splitlines()
        if line.startswith(("| touch_vision_tactile | 0 | 4 |", "| touch_vision_only | 0 | 4 |"))
    }
    # The pads' measures exist only with the pads; the own slope for both.
    assert not any("n/a" in cell for cell in rows["touch_vision_tactile"])
    assert rows["touch_vision_only"][:2] == ["n/a / n/a"] * 2 and rows["touch_vision_only"][3] == "n/a"
    float(rows["touch_vision_only"][2])
    probed = json.loads(probe_out.with_suffix(".json").read_text())
    assert probed["demo_slope"] is not None
    assert probe_out.with_name("probe_slopes.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    monkeypatch.setattr(
        tactile_probe, "probe_checkpoint", lambda *args: pytest.fail("a probed checkpoint was probed again")
    )
    assert tactile_probe.main(probe) == 0
    with pytest.raises(SystemExit, match="no complete checkpoints"):
        tactile_probe.main([*probe, "--steps", "6"])
    # A run whose checkpoints are gone is taken from the earlier results, if they rolled out the same episodes.
    earlier = tmp_path / "stages_before.json"
    shutil.copy(stages_out.with_suffix(".json"), earlier)
    shutil.rmtree(work / "train" / "touch_vision_only")
    assert tactile_place_stages.main([*stages, "--earlier-results", str(earlier)]) == 0
    row = next(line for line in stages_text.splitlines() if line.startswith("| touch_vision_only |"))
    assert row in stages_out.read_text() and "touch_vision_only seed(s) 0" in stages_out.read_text()
    with pytest.raises(SystemExit, match="--first-seed 200000 there, 5 here"):
        tactile_place_stages.main([*stages, "--first-seed", "5", "--earlier-results", str(earlier)])
    # The same demos time the touch variants' training loop.
    import training_throughput

    throughput_out = tmp_path / "throughput.md"
    throughput = ["--smoke", "--task", "tactile_place", "--dataset-root", str(work / "demos")]
    assert training_throughput.main([*throughput, "--out", str(throughput_out)]) == 0
    throughput_text = throughput_out.read_text()
    assert "| vision + tactile | `" in throughput_text and "| vision only | `" in throughput_text
    assert "base settings: `" + " ".join(learning_curve.TOUCH_TRAIN_ARGS) in throughput_text
    with pytest.raises(SystemExit):
        training_throughput.main([*throughput, "--settings", "demo"])
    assert "--task tactile_place has ['vision + tactile', 'vision only']" in capsys.readouterr().err
    # And the trunk-collapse probe, with and without centred trunk gradients.
    import trunk_collapse

    collapse_out = tmp_path / "collapse" / "collapse.md"  # a folder that does not exist yet
    collapse = ["--smoke", "--work-dir", str(work), "--threads", "1", "--out", str(collapse_out)]
    assert trunk_collapse.main(collapse) == 0
    collapse_text = collapse_out.read_text()
    for centred in (False, True):
        assert f"| touch_vision_tactile | {centred} | 0 | observation.images.tactile_left | " in collapse_text
        assert f"| touch_vision_only | {centred} | 0 | {TACTILE_PLACE_FRONT_FEATURE} | " in collapse_text
    assert "--policy.center_trunk_gradients=false" in collapse_text
    assert collapse_out.with_name("collapse_front.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    runs = json.loads(collapse_out.with_suffix(".json").read_text())["runs"]
    assert [point["step"] for point in next(iter(runs.values()))["points"]] == [0, 2, 4]
    # Finished runs are reused, not trained again.
    monkeypatch.setattr(
        trunk_collapse, "probe_run", lambda *args: pytest.fail("a finished run was trained again")
    )
    assert trunk_collapse.main(collapse) == 0
    with pytest.raises(SystemExit, match="one_obs is for the state tasks, the demos for tactile_place"):
        trunk_collapse.main([*collapse, "--variants", "touch_vision_only", "one_obs"])


def test_learning_curve_stops_at_the_first_failed_training(tmp_path, monkeypatch):
    import learning_curve

    started = []

    def failing_train(name, variant, seed, *args):
        started.append(seed)
        raise RuntimeError(f"seed {seed} failed")

    monkeypatch.setattr(learning_curve, "record_demos", lambda work, budget: work / "demos")
    monkeypatch.setattr(learning_curve, "train", failing_train)
    argv = ["--variants", "one_obs", "--seeds", "0", "1", "2", "--work-dir", str(tmp_path), "--train-only"]
    with pytest.raises(RuntimeError, match="seed 0 failed"):
        learning_curve.main(argv)
    assert started == [0]


def write_checkpoints(run: Path, steps: tuple[int, ...], with_weights: tuple[int, ...]) -> None:
    """lerobot-train checkpoint folders holding every file it writes, with readable weights at ``with_weights``
    (the weights' write time at 1000 s + the step)."""
    import learning_curve
    import torch
    from safetensors.torch import save_file

    for step in steps:
        checkpoint = run / "checkpoints" / f"{step:06d}"
        for name in learning_curve.CHECKPOINT_FILES:
            (checkpoint / name).parent.mkdir(parents=True, exist_ok=True)
            (checkpoint / name).write_text("{}")
        if step in with_weights:
            weights = checkpoint / "pretrained_model" / "model.safetensors"
            save_file({"w": torch.zeros(3)}, str(weights))
            os.utime(weights, (1000.0 + step, 1000.0 + step))


def test_learning_curve_drops_partial_checkpoints(tmp_path):
    import learning_curve

    run = tmp_path / "run"
    write_checkpoints(run, (2, 4, 6), with_weights=(2, 4))
    (run / "checkpoints" / "000004" / "training_state" / "optimizer_state.safetensors").unlink()  # cut off
    (run / "checkpoints" / "last").symlink_to("000006")
    assert learning_curve.drop_partial_checkpoints(run) == 2
    assert sorted(p.name for p in (run / "checkpoints").iterdir()) == ["000002", "last"]
    assert (run / "checkpoints" / "last").resolve().name == "000002"


def test_learning_curve_time_budget_stops_a_training_at_its_newest_complete_checkpoint(tmp_path, monkeypatch):
    """--train-minutes: lerobot-train gets the time left as its timeout; when it is killed mid-checkpoint the
    half-written checkpoint goes and the run ends at the complete one; a run whose budget is spent is not
    resumed."""
    import learning_curve

    calls, run = [], tmp_path / "train" / "demo" / "seed0"

    def killed_training(cmd, log, *, threads, timeout):
        calls.append(timeout)
        write_checkpoints(run, (2, 4), with_weights=(2,))  # killed while step 4's weights were written
        weights = run / "checkpoints" / "000002" / "pretrained_model" / "model.safetensors"
        os.utime(weights, (time.time() + 30, time.time() + 30))  # 30 s into the segment
        raise subprocess.TimeoutExpired(cmd, timeout)

    monkeypatch.setattr(learning_curve, "run_cli", killed_training)
    variant, demos = learning_curve.VARIANTS["demo"], tmp_path / "demos"
    budget = replace(learning_curve.SMOKE, train_minutes=1.0)
    seconds = learning_curve.train("demo", variant, 0, demos, tmp_path, budget, threads=2)
    assert calls == [60.0] and set(seconds) == {2} and 29 < seconds[2] < 40
    assert sorted(p.name for p in (run / "checkpoints").iterdir()) == ["000002", "last"]
    assert learning_curve.training_threads(tmp_path, "demo", 0) == [2]
    # Half a minute left: resumed with that as its timeout. None left: not resumed.
    learning_curve.train(
        "demo", variant, 0, demos, tmp_path, replace(budget, train_minutes=seconds[2] / 60 + 0.5), 1
    )
    assert len(calls) == 2 and calls[1] == pytest.approx(30.0)
    assert learning_curve.train(
        "demo", variant, 0, demos, tmp_path, replace(budget, train_minutes=0.1), 1
    ) == {2: seconds[2]}
    assert len(calls) == 2


def test_learning_curve_recovers_the_times_of_a_killed_runners_checkpoints(tmp_path):
    import learning_curve

    run = tmp_path / "run"
    write_checkpoints(run, (2, 4, 6), with_weights=(2, 4, 6))
    # Segment 0 trained steps 2 and 4 from scratch and was killed; segment 1 resumed at 4, wrote 6, was killed too.
    timing = {
        "segments": [
            {"start": 1000.0, "offset_s": 0.0, "resume_step": None, "checkpoints": None},
            {"start": 1005.0, "offset_s": 4.0, "resume_step": 4, "checkpoints": None},
        ]
    }
    learning_curve.recover_interrupted_segments(timing, run)
    assert timing["segments"][0]["checkpoints"] == {"2": 2.0, "4": 4.0}
    assert timing["segments"][1]["checkpoints"] == {"6": 5.0}
    assert learning_curve.checkpoint_seconds(timing) == {2: 2.0, 4: 4.0, 6: 5.0}
    # A killed segment followed by a restart from scratch wrote nothing that is left.
    timing = {
        "segments": [
            {"start": 1000.0, "offset_s": 0.0, "resume_step": None, "checkpoints": None},
            {"start": 1005.0, "offset_s": 0.0, "resume_step": None, "checkpoints": {"2": 1.0}},
        ]
    }
    learning_curve.recover_interrupted_segments(timing, run)
    assert timing["segments"][0]["checkpoints"] == {}


def test_training_throughput_smoke_times_the_loop_the_loader_and_the_step(tmp_path, state_image_dataset):
    import training_throughput

    out = tmp_path / "throughput.md"
    assert (
        training_throughput.main(
            ["--smoke", "--dataset-root", str(state_image_dataset.root), "--out", str(out)]
        )
        == 0
    )
    text = out.read_text()
    assert (
        "| demo | `(none)` | 1 | 1 |" in text
        and "| demo, 2 actions per token | `--policy.actions_per_token=2` | 1 | 1 |" in text
    )
    rows = json.loads(out.with_suffix(".json").read_text())["rows"]
    assert len(rows) == 2 and all(r["samples_per_s"] > 0 and len(r["raw_step_s"]) == 2 for r in rows)
    assert out.with_suffix(".png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_throughput_settings_parse_booleans_and_numbers_as_lerobot_train_would():
    import training_throughput

    cfg = training_throughput.setting_config(
        ("--policy.use_ema_weights=true", "--policy.actions_per_token=2", "--policy.use_aga=false")
    )
    assert cfg.use_ema_weights is True and cfg.actions_per_token == 2 and cfg.use_aga is False
    assert cfg.optimizer_lr == 5e-4 and cfg.n_action_steps == 1


def test_latency_overrides_are_read_by_lerobots_parser(tmp_path):
    # "--policy.x=false" must be False, not the truthy string "false".
    from msci_bench.latency import load_checkpoint
    from test_policy import _policy

    from lerobot_policy_msci import MsciConfig

    policy = _policy(crop_is_random=True)
    policy.save_pretrained(tmp_path)
    loaded = load_checkpoint(tmp_path, ["--policy.crop_is_random=false", "--policy.n_action_steps=2"])
    assert isinstance(loaded.config, MsciConfig)
    assert loaded.config.crop_is_random is False and loaded.config.n_action_steps == 2


def test_rtc_kitchen_smoke_runs_every_engine_and_delay_in_simulated_time(tmp_path):
    import rtc_kitchen

    work, out = tmp_path / "work", tmp_path / "rtc.md"
    assert rtc_kitchen.main(["--smoke", "--work-dir", str(work), "--out", str(out)]) == 0
    results = json.loads(out.with_suffix(".json").read_text())["results"]
    assert set(results) == set(rtc_kitchen.ENGINES)
    assert all(set(by_delay) == {str(d) for d in rtc_kitchen.DELAYS} for by_delay in results.values())
    # sync blocks while a chunk is generated: no idle tick without delay, idle ticks with one.
    assert results["sync"]["0"]["idle_ticks"] == 0 < results["sync"]["3"]["idle_ticks"]
    # rtc without added delay: a new chunk takes over at every tick, so no action comes from inside a chunk.
    assert results["rtc"]["0"]["inside_jump"]["n"] == 0 < results["rtc"]["0"]["boundary_jump"]["n"]
    assert out.with_name("rtc_success.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # Finished jobs are reused: a second run reads them instead of running episodes.
    cached = sorted((work / "rtc_kitchen").rglob("*.json"))
    assert len(cached) == len(rtc_kitchen.ENGINES) * len(rtc_kitchen.DELAYS)
    mtimes = [p.stat().st_mtime_ns for p in cached]
    assert rtc_kitchen.main(["--smoke", "--work-dir", str(work), "--out", str(out)]) == 0
    assert [p.stat().st_mtime_ns for p in cached] == mtimes


def test_rtc_sim_arm_smoke_times_lerobot_rollout_under_both_engines(tmp_path):
    import rtc_sim_arm

    out = tmp_path / "arm.md"
    assert rtc_sim_arm.main(["--smoke", "--work-dir", str(tmp_path / "work"), "--out", str(out)]) == 0
    results = json.loads(out.with_suffix(".json").read_text())["results"]
    assert set(results) == {"sync", "rtc"}
    for by_delay in results.values():
        assert by_delay["1"]["commands"] > 0 and by_delay["1"]["chunks"] > 0
    # A sync chunk generation sleeps a period inside the control tick, so that tick is late.
    assert results["sync"]["1"]["late_ticks"] >= 1
    assert "| rtc | 1 |" in out.read_text()


def test_gpu_suite_smoke_installs_its_bundle_in_a_fresh_venv_and_runs_the_learning_curve_there(tmp_path):
    """The GPU script's smoke mode on this CPU: a bundle of wheels (LeRobot's, fetched from the package index, and
    this plugin's) is installed with no network into a fresh venv that also sees this environment's packages,
    and the learning-curve smokes (Kitchen, and the touch comparison beside it) run from that venv's console
    scripts, two trainings at a time each."""
    import gpu_bundle
    import lerobot

    wheels = tmp_path / "wheels"
    pip = [sys.executable, "-m", "pip"]
    subprocess.run(
        [*pip, "download", "-q", "--no-deps", "-d", wheels, f"lerobot=={lerobot.__version__}"], check=True
    )
    subprocess.run(
        [*pip, "wheel", "-q", "--no-deps", "--no-build-isolation", "-w", wheels, gpu_bundle.REPO], check=True
    )
    gpu_bundle.pack(sorted(wheels.glob("*.whl")), tmp_path / "bundle" / "wheels.tar.xz")
    out, venv = tmp_path / "out", tmp_path / "venv"
    env = {
        **os.environ,
        "PYTHON": sys.executable,
        "MSCI_BUNDLE": str(tmp_path / "bundle"),
        "MSCI_VENV": str(venv),
        "MSCI_WORK": str(tmp_path / "work"),
    }
    suite = gpu_bundle.REPO / "benchmarks" / "gpu_suite.sh"
    subprocess.run(["bash", suite, out, "--smoke"], env=env, check=True)
    machine = (out / "machine.txt").read_text()
    site = next((venv / "lib").glob("python3*/site-packages"))
    assert f"lerobot {lerobot.__version__}" in machine
    assert f"plugin imported from {site / 'lerobot_policy_msci'}" in machine
    assert (venv / "bin" / "lerobot-train").is_file() and (venv / "bin" / "msci-record-demos").is_file()
    # The trainings ran from the venv's console scripts.
    for suite, variant in (("kitchen", "demo"), ("touch", "touch_vision_only")):
        timing = json.loads((tmp_path / "work" / suite / "train" / variant / "seed0.timing.json").read_text())
        assert timing["command"][0] == str(venv / "bin" / "lerobot-train")
    text = (out / "kitchen_learning_curve.md").read_text()
    assert "| demo | 4 |" in text and "| fast_ema | 4 |" in text and "2 training(s) at a time" in text
    # The touch comparison ran beside it: both inputs, on tactile place.
    text = (out / "tactile_place_touch_learning_curve.md").read_text()
    assert "| touch_vision_tactile | 4 |" in text and "| touch_vision_only | 4 |" in text
    for name in ("kitchen_learning_curve", "tactile_place_touch_learning_curve"):
        for plot in (f"{name}_vs_minutes.png", f"{name}_vs_steps.png"):
            assert (out / plot).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
