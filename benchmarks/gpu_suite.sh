#!/usr/bin/env bash
# The Kitchen learning curves and the touch comparison on one GPU machine without network, in one command:
#
#   make gpu-bundle                              # here, with network: .gpu/ (wheels and EGL libraries)
#   bash benchmarks/gpu_suite.sh OUT_DIR         # there: about 10 minutes on one H100 with 16 cores
#   bash benchmarks/gpu_suite.sh OUT_DIR --smoke # a few minutes on a CPU; what the test suite runs
#   bash benchmarks/gpu_suite.sh OUT_DIR --variants demo --steps 1400   # learning_curve.py arguments (Kitchen's)
#   MSCI_TOUCH=0 bash benchmarks/gpu_suite.sh OUT_DIR ...                # Kitchen only, with all the cores
#
# The machine needs Python >= 3.12 with torch. Everything else comes from the bundle ($MSCI_BUNDLE, default .gpu;
# benchmarks/gpu_bundle.py): its wheels are installed with no network into a fresh venv ($MSCI_VENV) that also
# sees the machine's own packages, the wheels taking precedence. Without a bundle the suite runs in $PYTHON's
# environment as it is. The bundle's EGL libraries (lerobot-eval renders 10 episodes to video) are unpacked when
# the machine lacks libEGL. With the device tool: carry [".gpu"].
# Results (markdown tables, JSON, plots, the runners' logs) go to OUT_DIR; checkpoints stay in $MSCI_WORK.
set -euo pipefail

out=${1:?usage: benchmarks/gpu_suite.sh OUT_DIR [--smoke | learning_curve.py arguments]}
shift
repo=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
py=${PYTHON:-python3}
bundle=${MSCI_BUNDLE:-$repo/.gpu}
venv=${MSCI_VENV:-/tmp/msci_gpu_venv}
work=${MSCI_WORK:-/tmp/msci_gpu_work}
mkdir -p "$out"
out=$(cd "$out" && pwd)

# grep without -q reads all of ldconfig's output: -q's early exit would fail the pipeline under pipefail.
if [ -d "$bundle/gl" ] && ! ldconfig -p | grep libEGL.so.1 >/dev/null; then
  for deb in "$bundle"/gl/*.deb; do dpkg -x "$deb" /; done
  ldconfig
fi
# Where the device tool's machines keep NVIDIA's EGL vendor file (its README).
nvidia_egl=/usr/local/nvidia/share/glvnd/egl_vendor.d/10_nvidia.json
if [ -f "$nvidia_egl" ] && [ -z "${__EGL_VENDOR_LIBRARY_FILENAMES:-}" ]; then
  export __EGL_VENDOR_LIBRARY_FILENAMES=$nvidia_egl
fi

if [ -f "$bundle/wheels.tar.xz" ]; then
  rm -rf "$venv"
  mkdir -p "$venv/wheels"
  tar -xJf "$bundle/wheels.tar.xz" -C "$venv/wheels"
  "$py" -m venv --without-pip "$venv"
  machine_site=$("$py" -c 'import sysconfig; print(sysconfig.get_path("purelib"))')
  venv_site=$("$venv/bin/python" -c 'import sysconfig; print(sysconfig.get_path("purelib"))')
  # A path line would skip the machine's own .pth files; addsitedir processes them.
  echo "import site; site.addsitedir('$machine_site')" >"$venv_site/machine_packages.pth"
  # --ignore-installed: a distribution the machine already has is still installed into the venv, in its version.
  "$venv/bin/python" -m pip install --quiet --no-index --no-deps --ignore-installed --no-compile \
    --no-cache-dir "$venv"/wheels/*.whl
  py=$venv/bin/python
fi

# From another folder than the repo's, so that the plugin is imported as installed.
(cd /tmp && "$py" -) <<'EOF' | tee "$out/machine.txt"
import os, platform, torch, lerobot, lerobot_policy_msci
gpu = torch.cuda.get_device_name(0) if torch.cuda.is_available() else "none"
print(f"{platform.node()}: {os.cpu_count()} cores, GPU {gpu}, torch {torch.__version__}, lerobot {lerobot.__version__}")
print(f"plugin imported from {os.path.dirname(lerobot_policy_msci.__file__)}")
EOF

cd "$repo/benchmarks"
export MUJOCO_GL=egl HF_HUB_OFFLINE=1 PYTHONUNBUFFERED=1
touch_suite=${MSCI_TOUCH:-1}
if [ "${1:-}" = "--smoke" ]; then
  kitchen=(--smoke --train-jobs 2)
  touch=(--smoke --train-jobs 2)
else
  # make demo's recipe (slide-cabinet demos), three seeds trained side by side on the one GPU. LeRobot's loader
  # (about 6 ms a sample with one observation step, 13 with two) is what limits a step there, so each training gets
  # 3 of the 16 cores for its workers (4 when Kitchen runs alone); then its 12 evaluations run at once.
  # --train-minutes: a training still short of its steps then stops at its newest checkpoint, so that the suite
  # ends within the device's 10-minute call whatever the machine's speed.
  workers=3
  [ "$touch_suite" = 0 ] && workers=4
  kitchen=(
    --variants demo_all_frames_state_range --demo-subtask 'slide cabinet' --demo-episodes 80 --seeds 0 1 2
    --steps 2800 --save-every 280 --eval-steps 1400 2240 2520 2800 --eval-seed 1700000 --device cuda
    --train-minutes 4.5 --train-jobs 3 --num-workers "$workers" --threads 1 --eval-jobs 12 "$@"
  )
  # The touch comparison beside it: vision + tactile against vision only, three seeds each, the six trainings at
  # once with no loader worker (a core each: LeRobot 0.6.1 decodes every image of a sample's action rows,
  # results/training_throughput/tactile_place.md). A fifth of the CPU runs' 6000 steps: the start of the curves.
  touch=(
    --demo-episodes 60 --batch-size 16 --seeds 0 1 2
    --steps 1200 --save-every 200 --eval-steps 800 1000 1200 --eval-seed 1700000 --device cuda
    --train-minutes 3.5 --train-jobs 6 --num-workers 0 --threads 1 --eval-jobs 12
  )
fi
touch_pid=
if [ "$touch_suite" != 0 ]; then
  "$py" learning_curve.py --task tactile_place --variants touch_vision_tactile touch_vision_only "${touch[@]}" \
    --work-dir "$work/touch" \
    --out "$out/tactile_place_touch_learning_curve.md" >"$out/touch_runner.log" 2>&1 &
  touch_pid=$!
  # A failed Kitchen runner (set -e) does not leave the touch runner behind.
  trap 'kill "$touch_pid" 2>/dev/null || true' EXIT
fi
"$py" learning_curve.py "${kitchen[@]}" --work-dir "$work/kitchen" --out "$out/kitchen_learning_curve.md" \
  2>&1 | tee "$out/runner.log"
if [ -n "$touch_pid" ] && ! wait "$touch_pid"; then
  tail -n 30 "$out/touch_runner.log"
  exit 1
fi
