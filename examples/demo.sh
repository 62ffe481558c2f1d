#!/usr/bin/env bash
# The main job, with the stock LeRobot CLIs: record Franka Kitchen demos with the scripted expert,
# train msci with lerobot-train, score it with lerobot-eval, then print the success rate (p1..pN) and
# the per-chunk latency. `make demo` runs it inside the project's .venv (built first if missing).
#
# By default each episode asks for one subtask, any of the four, and the demos all open the slide cabinet
# (DEMO_SUBTASKS=random: the expert picks one at random per demo, so the demos are multimodal; a
# comma-separated list fixes the expert's order). The full four-subtask chain needs more training than
# 30 CPU minutes allow (docs/findings.md): NUM_SUBTASKS=4 EPISODE_LENGTH=450 runs Diffusion Policy's
# benchmark task, with a random order per demo.
#
#   bash examples/demo.sh                      # defaults measured in the README (2-core CPU)
#   STEPS=500 EVAL_EPISODES=10 bash examples/demo.sh   # a quicker, weaker run
#   TRAIN_ARGS="--policy.use_aga=true --policy.consistency_loss_reduction=sum" bash examples/demo.sh   # the paper's exact training
#   DEMO_SUBTASKS=random bash examples/demo.sh   # a random subtask per demo
#   (also DEMO_EPISODES, DROP_N_LAST_FRAMES, MIN_STATE_RANGE, N_ACTION_STEPS, LATENCY_CHUNKS, OUT)
set -euo pipefail

OUT=${OUT:-outputs/demo}
DEMO_EPISODES=${DEMO_EPISODES:-80}
STEPS=${STEPS:-2800}
EVAL_EPISODES=${EVAL_EPISODES:-50}
NUM_SUBTASKS=${NUM_SUBTASKS:-1}
EPISODE_LENGTH=${EPISODE_LENGTH:-200}
# One-subtask demos that all open the slide cabinet master the task, random ones do not (docs/findings.md,
# 2026-12-20); longer tasks get a random order per demo.
DEMO_SUBTASKS=${DEMO_SUBTASKS:-$([ "$NUM_SUBTASKS" = 1 ] && echo "slide cabinet" || echo random)}
# Each demo stops the moment its subtask succeeds, so its last frames are the ones that complete it: they are
# training samples (0 frames dropped). One-subtask random demos score higher with Diffusion Policy's 7 last frames
# dropped (100/150 against 81/150 on the same episodes). Both: docs/findings.md, 2026-12-20.
DROP_N_LAST_FRAMES=${DROP_N_LAST_FRAMES:-$([ "$NUM_SUBTASKS$DEMO_SUBTASKS" = 1random ] && echo 7 || echo 0)}
# Slide-cabinet demos move 4 of the 21 object joints: LeRobot's min-max ranges would stretch the other joints'
# observation noise over [-1, 1]. Ranges of at least 0.05 score 0.97 against 0.91 on the same episodes
# (docs/findings.md, 2026-12-20, evening); random-subtask demos did not gain (2026-12-19).
MIN_STATE_RANGE=${MIN_STATE_RANGE:-$([ "$NUM_SUBTASKS" = 1 ] && [ "$DEMO_SUBTASKS" != random ] && echo 0.05 || echo 0)}
# One-step chunks are cheap, so the policy replans at every control step (measured: docs/findings.md).
N_ACTION_STEPS=${N_ACTION_STEPS:-1}
LATENCY_CHUNKS=${LATENCY_CHUNKS:-100}
TRAIN_ARGS=${TRAIN_ARGS:-}
export MUJOCO_GL=${MUJOCO_GL:-egl} HF_HUB_OFFLINE=1
# Two cores: one for the training loop, one for the data-loading worker.
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1}

start=$(date +%s)
say() { echo -e "\n=== [$(( $(date +%s) - start ))s] $*"; }

say "1/4 recording $DEMO_EPISODES scripted-expert Kitchen episodes of $NUM_SUBTASKS subtask(s) ($DEMO_SUBTASKS; failures are dropped)"
ORDER=()
if [ "$DEMO_SUBTASKS" != random ]; then IFS=, read -r -a names <<< "$DEMO_SUBTASKS"; ORDER=(--subtasks "${names[@]}"); fi
# Demos of an earlier run are reused only if they were recorded for the same subtasks.
DEMOS="$OUT/demos_${NUM_SUBTASKS}_subtasks_$(echo "$DEMO_SUBTASKS" | tr ' ,' '_-')"
if [ ! -f "$DEMOS/meta/info.json" ]; then
  rm -rf "$DEMOS"
  msci-record-demos --task kitchen --episodes "$DEMO_EPISODES" --num-subtasks "$NUM_SUBTASKS" "${ORDER[@]}" \
    --root "$DEMOS" --repo-id local/msci_kitchen_demo
fi

say "2/4 training msci for $STEPS steps with lerobot-train (the last $DROP_N_LAST_FRAMES frames of each demo dropped, state ranges of at least $MIN_STATE_RANGE)"
rm -rf "$OUT/train"
lerobot-train \
  --dataset.repo_id=local/msci_kitchen_demo --dataset.root="$DEMOS" \
  --policy.type=msci --policy.push_to_hub=false --policy.device=cpu \
  --policy.hidden_dim=128 --policy.num_heads=4 --policy.obs_token_dim=128 --policy.fusion_num_layers=1 \
  --policy.use_aga=false --policy.consistency_loss_reduction=mean \
  --policy.optimizer_lr=5e-4 --policy.scheduler_warmup_steps=200 --policy.n_action_steps="$N_ACTION_STEPS" \
  --policy.drop_n_last_frames="$DROP_N_LAST_FRAMES" --policy.min_state_range="$MIN_STATE_RANGE" \
  --policy.consistency_schedule_steps="$STEPS" --steps="$STEPS" --batch_size=64 \
  --num_workers=1 --save_freq="$STEPS" --log_freq=200 --wandb.enable=false \
  --output_dir="$OUT/train" $TRAIN_ARGS

CKPT="$OUT/train/checkpoints/last/pretrained_model"
say "3/4 evaluating $EVAL_EPISODES episodes at 1 NFE with lerobot-eval"
rm -rf "$OUT/eval"
lerobot-eval --policy.path="$CKPT" --policy.device=cpu \
  --env.type=msci_kitchen --env.num_subtasks="$NUM_SUBTASKS" --env.episode_length="$EPISODE_LENGTH" \
  --env.render_width=96 --env.render_height=96 \
  --eval.n_episodes="$EVAL_EPISODES" --eval.batch_size=$(( EVAL_EPISODES < 10 ? EVAL_EPISODES : 10 )) --eval.use_async_envs=false \
  --output_dir="$OUT/eval"

say "4/4 results"
echo "Kitchen, $EVAL_EPISODES episodes, 1 NFE (p_k = fraction of episodes completing at least k of $NUM_SUBTASKS subtask(s)):"
msci-kitchen-metrics "$OUT/eval/eval_info.json" --num-subtasks "$NUM_SUBTASKS"
python "$(dirname "$0")/../benchmarks/inference_latency.py" --checkpoint "$CKPT" --chunks "$LATENCY_CHUNKS"
say "done in $(( ($(date +%s) - start) / 60 )) min; videos of 10 episodes in $OUT/eval/videos"
