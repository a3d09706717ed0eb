"""Benchmark of the perception pipeline on rendered orbits: ``python -m perception.bench``.

An entry point, not a library module: it composes perception with the simulator
(``sim_stubs``, MuJoCo), imported lazily inside the functions that render, so importing
``perception`` never needs MuJoCo.

Per object × texture level: the orbit (36 views on 2 rings at 640×480 by default, arm-pose
errors σ = 1 mm / 0.2°, the support plane z = 0 given as the arm knows it), then each
pipeline variant:

- ``ours``: the default options;
- ``before``: the settings of the pipeline before issue 9 (COLMAP's doubled SIFT octave,
  pairs within 50°, one thread, stereo-pair normals, no multi-view consistency, the table
  found in the data only, no coverage rule): the "before" column;
- normals study (``--normals``): the ``ours`` reconstruction re-fused with every normal
  method of :data:`perception.fusion.NORMAL_METHODS`, to measure which wins.

Measures (docs/perception.md, "Benchmark"): median and p90 distance to the true surface
(mm), completeness at 2 and 5 mm (% of the visible true surface), normal error median and
p90 (°) overall and away from edges, table points (% of the model), the model's own
coverage estimate, time per stage (s). ``--json`` prints one JSON object on stdout (and
``--out FILE`` writes it); progress goes to stderr. Not a timed test.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from grasp.cloud import OrientedCloud
from perception.cloud import Roi
from perception.dense import DenseOptions
from perception.evaluation import Evaluation, evaluate, smooth_mask, visible_mask
from perception.fusion import NORMAL_METHODS, FusionOptions, surface_normals
from perception.geometry import CameraIntrinsics
from perception.pipeline import PerceptionResult, PipelineOptions, build_model
from perception.sfm import ReconstructionError, SfmOptions

OBJECTS = ("box", "big_box", "flat_box", "tall", "container", "cylinder", "mug", "bowl",
           "fruit", "pan", "bracket")
TEXTURES = ("rich", "medium", "weak", "none")
TABLE = (0.0, 0.0, 1.0, 0.0)
"""The simulator's table top, z = 0, as the arm knows it."""

VARIANTS: dict[str, PipelineOptions] = {
    "ours": PipelineOptions(),
    "before": PipelineOptions(
        sfm=SfmOptions(first_octave=-1, pair_angle=float(np.radians(50.0)), threads=1,
                       min_keypoints=80),
        dense=DenseOptions(workers=1),
        fusion=FusionOptions(consistency=False, normals="stereo", voxel=0.0003),
        min_coverage=0.0, max_thickness=float("inf")),
}


def _scene_truth(obj: str, texture: str, views: int, seed: int) -> dict[str, Any]:
    """Render the orbit and the ground truth (lazy simulator imports)."""
    from sim_stubs.camera import capture_orbit
    from sim_stubs.scene import Scene, SceneConfig

    k = CameraIntrinsics.default()
    with Scene(SceneConfig(obj, seed=seed, texture=texture), k) as scene:
        capture = capture_orbit(obj, views, 2, 0.30, position_noise=0.001,
                                angle_noise=np.radians(0.2), seed=seed, scene=scene)
        depths = [scene.render_depth(p) for p in capture.true_poses]
        surface = scene.object_surface(300000, seed, include_bottom=False)
        lo, hi = scene.mesh.vertices.min(0), scene.mesh.vertices.max(0)
    visible = visible_mask(surface, capture.true_poses, depths, k)
    centre = (lo + hi) / 2
    radius = float(max(0.12, 0.5 * np.linalg.norm(hi - lo) + 0.03))
    return {"capture": capture, "surface": surface, "visible": visible,
            "smooth": smooth_mask(surface), "roi": Roi(tuple(float(v) for v in centre), radius)}


def _scores(score: Evaluation) -> dict[str, Any]:
    deg = np.degrees
    return {"points": score.points,
            "median_error_mm": round(score.median_error * 1e3, 3),
            "p90_error_mm": round(score.p90_error * 1e3, 3),
            "complete_2mm_pct": round(score.completeness * 100, 1),
            "complete_5mm_pct": round(score.completeness_wide * 100, 1),
            "normal_median_deg": round(float(deg(score.normal_error)), 2),
            "normal_p90_deg": round(float(deg(score.normal_p90)), 2),
            "normal_median_flat_deg": round(float(deg(score.normal_median_flat)), 2),
            "normal_p90_flat_deg": round(float(deg(score.normal_p90_flat)), 2),
            "table_pct": round(score.table_fraction * 100, 2)}


def run_variant(truth: dict[str, Any], variant: str) -> tuple[dict[str, Any],
                                                              PerceptionResult | None]:
    """One row: the pipeline with the variant's options on one rendered orbit."""
    capture = truth["capture"]
    table = None if variant == "before" else TABLE
    start = time.perf_counter()
    try:
        result = build_model(capture.images, capture.names, capture.intrinsics, capture.poses,
                             truth["roi"], VARIANTS[variant], table=table)
    except ReconstructionError as exc:
        return {"status": "refused", "reason": exc.reason, "message": str(exc),
                "total_s": round(time.perf_counter() - start, 2)}, None
    score = evaluate(result.cloud, truth["surface"], truth["visible"], smooth=truth["smooth"])
    row = {"status": "model", **_scores(score),
           "coverage_estimate_pct": round(result.coverage * 100, 1),
           "timing_s": {name: round(v, 2) for name, v in result.timing.items()},
           "total_s": round(result.timing["total_s"], 2)}
    return row, result


def normals_study(truth: dict[str, Any], result: PerceptionResult) -> dict[str, Any]:
    """The same model points with the normals of each method, scored."""
    out = {}
    cleaned = result.cleanup.cloud
    for method in NORMAL_METHODS:
        options = replace(PipelineOptions().fusion, normals=method)
        normals = surface_normals(cleaned.points, cleaned.normals, result.fused, options)
        score = evaluate(OrientedCloud(cleaned.points, normals), truth["surface"],
                         truth["visible"], smooth=truth["smooth"])
        s = _scores(score)
        out[method] = {key: s[key] for key in ("normal_median_deg", "normal_p90_deg",
                                               "normal_median_flat_deg", "normal_p90_flat_deg")}
    return out


def _line(r: dict[str, Any]) -> str:
    head = f"{r['object']:9s} {r['texture']:6s} {r['variant']:6s} "
    if r["status"] != "model":
        return head + f"refused ({r['reason']}): {r['message']}  [{r['total_s']:.1f} s]"
    return head + (f"{r['points']:6d} pts  median {r['median_error_mm']:.2f}  "
                   f"p90 {r['p90_error_mm']:.2f} mm  complete {r['complete_2mm_pct']:.1f}/"
                   f"{r['complete_5mm_pct']:.1f} %  normals {r['normal_median_deg']:.1f}/"
                   f"{r['normal_p90_deg']:.1f}° (flat {r['normal_median_flat_deg']:.1f}/"
                   f"{r['normal_p90_flat_deg']:.1f}°)  table {r['table_pct']:.2f} %  "
                   f"cover~{r['coverage_estimate_pct']:.0f} %  {r['total_s']:.1f} s")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m perception.bench",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", action="store_true", help="machine output on stdout")
    parser.add_argument("--out", type=Path, help="also write the JSON to this file")
    parser.add_argument("--objects", default=",".join(OBJECTS),
                        help=f"comma-separated, of {', '.join(OBJECTS)}")
    parser.add_argument("--textures", default=",".join(TEXTURES))
    parser.add_argument("--variants", default="ours,before", help="of ours, before")
    parser.add_argument("--normals", action="store_true",
                        help="normals study on the rich and medium scenes")
    parser.add_argument("--views", type=int, default=36)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    objects, textures = args.objects.split(","), args.textures.split(",")
    variants = args.variants.split(",")
    bad = ([o for o in objects if o not in OBJECTS] + [t for t in textures if t not in TEXTURES]
           + [v for v in variants if v not in VARIANTS])
    if bad:
        parser.error(f"unknown object, texture or variant: {', '.join(bad)}")
    rows, study = [], []
    for obj in objects:
        for texture in textures:
            print(f"{obj} / {texture}: rendering …", file=sys.stderr)
            truth = _scene_truth(obj, texture, args.views, args.seed)
            for variant in variants:
                row, result = run_variant(truth, variant)
                row = {"object": obj, "texture": texture, "variant": variant, **row}
                rows.append(row)
                print("  " + _line(row), file=sys.stderr)
                if (args.normals and variant == "ours" and result is not None
                        and texture in ("rich", "medium")):
                    study.append({"object": obj, "texture": texture,
                                  **normals_study(truth, result)})
    report = {"views": args.views, "size": [640, 480], "pose_noise": [0.001, 0.2],
              "rows": rows, "normals_study": study}
    if args.out is not None:
        args.out.write_text(json.dumps(report, indent=1))
    if args.json:
        print(json.dumps(report, indent=1))
    else:
        for r in rows:
            print(_line(r))
    return 0


if __name__ == "__main__":
    sys.exit(main())
