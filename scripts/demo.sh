#!/usr/bin/env bash
# The main job: set up (scripts/setup.sh), start the simulated robot (the MuJoCo world, the
# Katana and base emulators on their wire protocols, the real drivers and their Zenoh nodes,
# the daemon), pick the object on the table and place it elsewhere, as the tablet would ask.
# Progress goes to stderr; the pictures (the world at the grasp and at the place, the model
# with the chosen grasp) and report.json land in out/demo/ (or the folder given first).
# Exit 0 only when the object is placed within 2 cm of the place target.
# More arguments go to `python -m app demo --sim` (e.g. --object mug --seed 3).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export MUJOCO_GL=${MUJOCO_GL:-egl}
out=${1:-out/demo}
shift || true
rc=0
.venv/bin/python -m app demo --sim --out "$out" "$@" || rc=$?
echo "pictures and report in $out/" >&2
exit $rc
