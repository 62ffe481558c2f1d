#!/usr/bin/env bash
# The main job, with the stock LeRobot CLIs: record Franka Kitchen demos with the scripted expert,
# train msci with lerobot-train, score it with lerobot-eval, then print p1..p4 and the per-chunk
# latency. `make demo` runs it inside the project's .venv (built first if missing).
#
#   bash examples/demo.sh                      # defaults measured in the README (2-core CPU)
#   STEPS=500 EVAL_EPISODES=10 bash examples/demo.sh   # a quicker, weaker run
#   TRAIN_ARGS="--policy.use_aga=true" bash examples/demo.sh   # extra lerobot-train arguments
#   (also DEMO_EPISODES, EPISODE_LENGTH, LATENCY_CHUNKS, OUT)
set -euo pipefail

OUT=${OUT:-outputs/demo}
DEMO_EPISODES=${DEMO_EPISODES:-80}
STEPS=${STEPS:-2800}
EVAL_EPISODES=${EVAL_EPISODES:-50}
NUM_SUBTASKS=${NUM_SUBTASKS:-4}
EPISODE_LENGTH=${EPISODE_LENGTH:-450}
LATENCY_CHUNKS=${LATENCY_CHUNKS:-100}
TRAIN_ARGS=${TRAIN_ARGS:-}
export MUJOCO_GL=${MUJOCO_GL:-egl} HF_HUB_OFFLINE=1
# Two cores: one for the training loop, one for the data-loading worker.
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1}

start=$(date +%s)
say() { echo -e "\n=== [$(( $(date +%s) - start ))s] $*"; }

say "1/4 recording $DEMO_EPISODES scripted-expert Kitchen episodes (failures are dropped)"
if [ ! -f "$OUT/demos/meta/info.json" ]; then
  rm -rf "$OUT/demos"
  msci-record-demos --task kitchen --episodes "$DEMO_EPISODES" --num-subtasks "$NUM_SUBTASKS" \
    --root "$OUT/demos" --repo-id local/msci_kitchen_demo
fi

say "2/4 training msci for $STEPS steps with lerobot-train"
rm -rf "$OUT/train"
lerobot-train \
  --dataset.repo_id=local/msci_kitchen_demo --dataset.root="$OUT/demos" \
  --policy.type=msci --policy.push_to_hub=false --policy.device=cpu \
  --policy.hidden_dim=128 --policy.num_heads=4 --policy.obs_token_dim=128 --policy.fusion_num_layers=1 \
  --policy.use_aga=false --policy.consistency_loss_reduction=mean \
  --policy.optimizer_lr=5e-4 --policy.scheduler_warmup_steps=200 \
  --policy.consistency_schedule_steps="$STEPS" --steps="$STEPS" --batch_size=64 \
  --num_workers=1 --save_freq="$STEPS" --log_freq=200 --wandb.enable=false \
  --output_dir="$OUT/train" $TRAIN_ARGS

CKPT="$OUT/train/checkpoints/last/pretrained_model"
say "3/4 evaluating $EVAL_EPISODES episodes at 1 NFE with lerobot-eval"
rm -rf "$OUT/eval"
lerobot-eval --policy.path="$CKPT" --policy.device=cpu \
  --env.type=msci_kitchen --env.num_subtasks="$NUM_SUBTASKS" --env.episode_length="$EPISODE_LENGTH" --env.render_width=96 --env.render_height=96 \
  --eval.n_episodes="$EVAL_EPISODES" --eval.batch_size=$(( EVAL_EPISODES < 10 ? EVAL_EPISODES : 10 )) --eval.use_async_envs=false \
  --output_dir="$OUT/eval"

say "4/4 results"
echo "Kitchen, $EVAL_EPISODES episodes, 1 NFE (p_k = fraction of episodes completing at least k of the 4 subtasks):"
msci-kitchen-metrics "$OUT/eval/eval_info.json"
python "$(dirname "$0")/../benchmarks/inference_latency.py" --checkpoint "$CKPT" --chunks "$LATENCY_CHUNKS"
say "done in $(( ($(date +%s) - start) / 60 )) min; videos of 10 episodes in $OUT/eval/videos"
