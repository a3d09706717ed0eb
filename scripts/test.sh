#!/usr/bin/env bash
# Set up (scripts/setup.sh) and run the whole test suite. pytest's exit 5 ("no tests
# collected") is turned into a failure: a suite that runs nothing must not pass.
set -uo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh --browser || exit 1
export MUJOCO_GL=${MUJOCO_GL:-egl}
.venv/bin/python -m pytest "$@"
rc=$?
if [ "$rc" -eq 5 ]; then echo "test.sh: pytest collected no tests" >&2; exit 1; fi
exit "$rc"
