#!/usr/bin/env bash
# The grasp planner's demonstration on the seed paper's shapes (Table 1 beside the paper's
# numbers, pictures of each shape's best grasps with and without the Katana, the Fig. 6/7
# profile), then the chain the robot runs through the user's command lines: a rendered
# wrist-camera orbit of the paper's box -> the oriented cloud from the images -> the grasp
# for the Katana 200 mm away. Everything lands in out/planner-demo/ (or the folder given).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export MUJOCO_GL=${MUJOCO_GL:-egl}
out=${1:-out/planner-demo}
py=.venv/bin/python

$py -m grasp.bench demo --out "$out"

echo "== orbit, model, plan: the paper's box seen by the wrist camera" >&2
$py -m sim_stubs.camera "$out/orbit" --object box --views 36 --rings 2 --pose-noise 0.001,0.0035
$py -m perception model "$out/orbit" --camera "$out/orbit/CAMERA.json" \
    --poses "$out/orbit/POSES.json" --roi=0,0,0.03,0.12 --out "$out/box-seen.ply" \
    --debug-dir "$out/orbit-debug"
$py -m grasp plan "$out/box-seen.ply" --table 0 --arm-base=-0.2,0,0.2015,0 \
    --render "$out/box-seen-katana.png"
echo "pictures and clouds in $out/" >&2
