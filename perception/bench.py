"""Benchmark of the perception pipeline on rendered orbits: ``python -m perception.bench``.

Per object: views, time per stage, points, accuracy (median and p90 distance to the true
surface, mm), completeness (% of the visible true surface within 2 mm of a point) and
normal error (median, degrees), with arm-pose errors of 1 mm / 0.2° (σ) in the given poses.
The last row maps the poses from the images (incremental SfM) and uses the given poses
only for scale and place.
``--json`` prints one JSON object on stdout; progress goes to stderr. Not a timed test.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from perception.cloud import Roi
from perception.dense import METHODS, DenseOptions
from perception.evaluation import evaluate, visible_mask
from perception.geometry import CameraIntrinsics
from perception.pipeline import PipelineOptions, build_model
from perception.sfm import SfmOptions
from sim_stubs.camera import capture_orbit
from sim_stubs.objects import BUILTIN_OBJECTS
from sim_stubs.scene import Scene, SceneConfig


def run(obj: str, views: int, method: str, known_poses: bool, seed: int = 0) -> dict:
    """One benchmark row (see the module docstring)."""
    k = CameraIntrinsics.default()
    with Scene(SceneConfig(obj, seed=seed), k) as scene:
        capture = capture_orbit(obj, views, 2, 0.30, position_noise=0.001,
                                angle_noise=np.radians(0.2), seed=seed, scene=scene)
        depths = [scene.render_depth(p) for p in capture.true_poses]
        surface = scene.object_surface(400000, seed, include_bottom=False)
    visible = visible_mask(surface, capture.true_poses, depths, k)
    centre = (scene.mesh.vertices.min(0) + scene.mesh.vertices.max(0)) / 2
    roi = Roi(tuple(float(v) for v in centre), 0.12)
    options = PipelineOptions(sfm=SfmOptions(use_known_poses=known_poses),
                              dense=DenseOptions(method=method))
    start = time.perf_counter()
    result = build_model(capture.images, capture.names, k,
                         capture.poses, roi, options,
                         lambda s: None if s.startswith("dense ") else print(
                             f"  {obj}/{method}: {s}", file=sys.stderr))
    wall = time.perf_counter() - start
    score = evaluate(result.cloud, surface, visible)
    return {"object": obj, "method": method, "poses": "known" if known_poses else "mapped+centres",
            "views": views, "points": score.points,
            "median_error_mm": round(score.median_error * 1e3, 3),
            "p90_error_mm": round(score.p90_error * 1e3, 3),
            "completeness_pct": round(score.completeness * 100, 1),
            "normal_error_deg": round(float(np.degrees(score.normal_error)), 2),
            "timing_s": {k: round(v, 2) for k, v in result.timing.items()},
            "wall_s": round(wall, 2)}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m perception.bench", description=__doc__)
    parser.add_argument("--json", action="store_true", help="machine output on stdout")
    parser.add_argument("--objects", default="box,mug,container",
                        help=f"comma-separated, of {', '.join(BUILTIN_OBJECTS)}")
    parser.add_argument("--methods", default=",".join(METHODS))
    parser.add_argument("--views", type=int, default=36)
    args = parser.parse_args(argv)
    rows = []
    for obj in args.objects.split(","):
        for method in args.methods.split(","):
            print(f"{obj} / {method} …", file=sys.stderr)
            rows.append(run(obj, args.views, method, known_poses=True))
    rows.append(run(args.objects.split(",")[0], args.views, METHODS[0], known_poses=False))
    if args.json:
        print(json.dumps({"rows": rows}, indent=1))
    else:
        for r in rows:
            print(f"{r['object']:10s} {r['method']:8s} {r['poses']:9s} {r['views']:3d} views "
                  f"{r['points']:6d} pts  median {r['median_error_mm']:.2f} mm  "
                  f"p90 {r['p90_error_mm']:.2f} mm  complete {r['completeness_pct']:.1f} %  "
                  f"normals {r['normal_error_deg']:.1f}°  total {r['timing_s']['total_s']:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
