"""Render an orbit of a built-in object: ``python -m sim_stubs.camera OUT_DIR``.

Writes OUT_DIR/view_NNN.png, CAMERA.json and POSES.json in the formats of docs/interfaces.md
(OpenCV pinhole, world_from_camera with OpenCV axes), so that
``python -m perception model OUT_DIR --camera OUT_DIR/CAMERA.json --poses
OUT_DIR/POSES.json --out cloud.ply`` runs at once. POSES.json holds the poses as an arm
would report them (with ``--pose-noise``); TRUE_POSES.json the exact ones and
TRUE_SURFACE.ply the object's true surface (world frame, outward normals).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from common.cli import float_list
from grasp.ply import write_ply
from perception.geometry import CameraIntrinsics, perturb_poses
from perception.orbit import default_rings, orbit_poses
from sim_stubs.objects import BUILTIN_OBJECTS, builtin_object
from sim_stubs.scene import Scene, SceneConfig
from sim_stubs.textures import TEXTURE_LEVELS


@dataclass(frozen=True, eq=False)
class OrbitCapture:
    """Rendered orbit: RGB images, their names, the camera, the exact poses and the
    poses with arm-like errors (both (N,4,4) world_from_camera, OpenCV axes)."""

    images: list[NDArray[np.uint8]]
    names: list[str]
    intrinsics: CameraIntrinsics
    true_poses: NDArray[np.float64]
    poses: NDArray[np.float64]


def capture_orbit(obj: str = "box", views: int = 36, rings: int = 2, distance: float = 0.30,
                  intrinsics: CameraIntrinsics | None = None, position_noise: float = 0.0,
                  angle_noise: float = 0.0, seed: int = 0, textured: bool = True,
                  texture_size: int = 2048, scene: Scene | None = None,
                  texture: str = "rich") -> OrbitCapture:
    """Render ``views`` views on ``rings`` rings around a built-in object (or in a given
    ``scene``); ``position_noise`` (m) and ``angle_noise`` (rad) are the σ of the pose errors;
    ``texture`` is the object's texture level (``textured=False``: object and table plain)."""
    k = intrinsics or CameraIntrinsics.default()
    per_ring = max(3, round(views / rings))
    mesh = builtin_object(obj) if scene is None else scene.mesh
    target = (mesh.vertices.min(0) + mesh.vertices.max(0)) / 2
    poses = orbit_poses(target, default_rings(distance, rings, per_ring))
    noisy = perturb_poses(poses, position_noise, angle_noise, np.random.default_rng(seed))
    own = scene is None
    scene = scene or Scene(SceneConfig(obj, textured, seed, texture_size, texture), k)
    try:
        images = [scene.render(p) for p in poses]
    finally:
        if own:
            scene.close()
    names = [f"view_{i:03d}.png" for i in range(len(poses))]
    return OrbitCapture(images, names, scene.intrinsics, poses, noisy)


def write_capture(out: Path, capture: OrbitCapture) -> None:
    """IMAGE_DIR with the images, CAMERA.json, POSES.json and TRUE_POSES.json."""
    out.mkdir(parents=True, exist_ok=True)
    for name, image in zip(capture.names, capture.images, strict=True):
        cv2.imwrite(str(out / name), image[..., ::-1])
    (out / "CAMERA.json").write_text(json.dumps(capture.intrinsics.to_json(), indent=1))
    for file, poses in (("POSES.json", capture.poses), ("TRUE_POSES.json", capture.true_poses)):
        (out / file).write_text(json.dumps(
            {n: p.tolist() for n, p in zip(capture.names, poses, strict=True)}, indent=1))


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m sim_stubs.camera", description=__doc__)
    parser.add_argument("out", type=Path, help="IMAGE_DIR to write")
    parser.add_argument("--object", choices=BUILTIN_OBJECTS, default="box")
    parser.add_argument("--views", type=int, default=36)
    parser.add_argument("--rings", type=int, default=2)
    parser.add_argument("--distance", type=float, default=0.30, help="m from the object")
    parser.add_argument("--size", default="640x480", help="WIDTHxHEIGHT (px)")
    parser.add_argument("--fovy", type=float, default=float(np.radians(50.0)),
                        help="vertical field of view (rad, default 0.873 = 50°)")
    parser.add_argument("--pose-noise", default="0,0", type=float_list(2, "--pose-noise"),
                        help="σ of arm-pose errors: POSITION_M,ANGLE_RAD (e.g. 0.001,0.0035)")
    parser.add_argument("--textureless", action="store_true", help="plain object and table")
    parser.add_argument("--texture", choices=TEXTURE_LEVELS, default="rich",
                        help="the object's texture (the table keeps its wood texture)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    try:
        width, height = (int(v) for v in args.size.lower().split("x"))
        sigma_p, sigma_a = args.pose_noise
        if args.views < 3 or args.rings < 1 or args.distance <= 0:
            raise ValueError("need ≥ 3 views, ≥ 1 ring and a positive distance")
        intrinsics = CameraIntrinsics.default(width, height, args.fovy)
    except ValueError as exc:
        print(f"error: bad arguments: {exc}", file=sys.stderr)
        return 2
    capture = capture_orbit(args.object, args.views, args.rings, args.distance, intrinsics,
                            sigma_p, sigma_a, args.seed, not args.textureless,
                            texture=args.texture)
    write_capture(args.out, capture)
    surface = builtin_object(args.object).surface(20000, args.seed)
    write_ply(args.out / "TRUE_SURFACE.ply", surface, comment=f"true surface of {args.object}")
    print(f"{len(capture.names)} views of {args.object} written to {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
