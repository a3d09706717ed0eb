#!/usr/bin/env bash
# Set up (scripts/setup.sh) and run the main job. Until the robot's pick task exists, that
# is the grasp planner's demonstration on the seed paper's shapes: it prints Table 1 beside
# the paper's numbers and writes pictures (best grasps per shape, the Fig. 6/7 profile) and
# the clouds to out/demo/ (or the folder given as the first argument).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export MUJOCO_GL=${MUJOCO_GL:-egl}
exec .venv/bin/python -m grasp.bench demo --out "${1:-out/demo}"
