#!/usr/bin/env bash
# Train msci on a LeRobotDataset with the stock lerobot-train, then resume it.
#   bash examples/train_msci.sh <user>/<dataset> [steps]
set -euo pipefail
DATASET=${1:?usage: $0 <user>/<dataset> [steps]}
STEPS=${2:-100000}
OUT=outputs/train/msci_$(echo "$DATASET" | tr / _)

lerobot-train \
  --policy.type=msci \
  --dataset.repo_id="$DATASET" \
  --policy.push_to_hub=false \
  --policy.consistency_schedule_steps="$STEPS" \
  --steps="$STEPS" --batch_size=64 --save_freq=10000 \
  --output_dir="$OUT"

# After an interruption, continue from the last checkpoint (schedule, codebook and any AGA state included):
#   lerobot-train --config_path="$OUT/checkpoints/last/pretrained_model/train_config.json" --resume=true
