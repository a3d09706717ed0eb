"""``python -m perception model IMAGE_DIR --camera CAMERA.json [--poses POSES.json]
[--roi X,Y,Z,R] [--table Z | --table A,B,C,D] [-v] --out CLOUD.ply``: a thin file-in,
file-out wrapper (the method: docs/perception.md).

Exit 0 with the cloud written; 1 when the images cannot give a model (one line on stderr
says which: too few images, images do not overlap, too little texture, object not
covered; no cloud written); 2 for bad arguments or unreadable inputs. ``--table`` is the
support plane the arm knows (world frame, m): a height Z for a level table, or a plane
a·x + b·y + c·z + d = 0. COLMAP's own log reaches stderr only with ``-v``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import cv2
import numpy as np

from common.cli import OneLineParser, float_list
from grasp.ply import write_ply
from perception.cloud import Roi
from perception.dense import METHODS, DenseOptions
from perception.geometry import CameraIntrinsics, InputError, as_pose
from perception.pipeline import PerceptionResult, PipelineOptions, build_model
from perception.sfm import ReconstructionError, SfmOptions

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


def _read_json(path: Path, what: str) -> object:
    try:
        return json.loads(path.read_text())
    except OSError as exc:
        raise InputError(f"cannot read {what} {path}: {exc.strerror or exc}") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"{what} {path} is not valid JSON: {exc}") from None


def load_inputs(image_dir: Path, camera_file: Path, poses_file: Path | None
                ) -> tuple[list[np.ndarray], list[str], CameraIntrinsics, np.ndarray | None]:
    """Images (RGB), their names, the intrinsics and the poses of an IMAGE_DIR."""
    intrinsics = CameraIntrinsics.from_json(_read_json(camera_file, "camera file"))
    if not image_dir.is_dir():
        raise InputError(f"image directory {image_dir} does not exist")
    files = sorted(p for p in image_dir.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    poses = None
    if poses_file is not None:
        data = _read_json(poses_file, "poses file")
        if not isinstance(data, dict):
            raise InputError("poses file must hold a JSON object {image name: 4x4}")
        missing = [p.name for p in files if p.name not in data]
        if missing:
            raise InputError(f"poses file has no pose for {missing[0]}"
                             + (f" (and {len(missing) - 1} more)" if len(missing) > 1 else ""))
        poses = np.array([as_pose(data[p.name], f"pose of {p.name}") for p in files])
    images = []
    for path in files:
        image = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if image is None:
            raise InputError(f"cannot read image {path}")
        if image.shape[:2] != (intrinsics.height, intrinsics.width):
            raise InputError(f"image {path.name} is {image.shape[1]}×{image.shape[0]}, the "
                             f"camera file says {intrinsics.width}×{intrinsics.height}")
        images.append(np.ascontiguousarray(image[..., ::-1]))
    return images, [p.name for p in files], intrinsics, poses


def write_debug(directory: Path, result: PerceptionResult) -> None:
    """The sparse model (COLMAP binary format) and a picture of the cloud (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    directory.mkdir(parents=True, exist_ok=True)
    result.sparse.write_colmap(directory / "sparse")
    pts, nrm = result.cloud.points, result.cloud.normals
    fig = plt.figure(figsize=(10, 5))
    for k, (elev, azim) in enumerate([(25, -60), (60, 30)]):
        ax = fig.add_subplot(1, 2, k + 1, projection="3d")
        step = max(1, len(pts) // 8000)
        ax.scatter(*pts[::step].T, c=(nrm[::step] + 1) / 2, s=1)
        ax.view_init(elev, azim)
        ax.set_box_aspect(np.ptp(pts, axis=0) + 1e-9)
        ax.set_title(f"{len(pts)} oriented points (colour = normal)")
    fig.tight_layout()
    fig.savefig(directory / "cloud.png", dpi=110)
    plt.close(fig)


def _progress(start: float):  # noqa: ANN202 - a closure
    def say(stage: str) -> None:
        if sys.stderr.isatty():
            print(f"\r[{time.perf_counter() - start:6.1f} s] {stage:<30}", end="",
                  file=sys.stderr, flush=True)
        elif not stage.startswith("dense "):
            print(f"[{time.perf_counter() - start:6.1f} s] {stage}", file=sys.stderr)
    return say


def _table_plane(text: str) -> tuple[float, float, float, float]:
    """``--table``: Z (a level table top at height Z) or A,B,C,D (a plane with a normal)."""
    count = len(text.split(","))
    if count == 1:
        return (0.0, 0.0, 1.0, -float_list(1, "--table")(text)[0])
    a, b, c, d = float_list(4, "--table")(text)
    if np.linalg.norm([a, b, c]) < 1e-9:
        raise argparse.ArgumentTypeError(f"--table plane {text!r} has no normal (A,B,C = 0)")
    return (a, b, c, d)


def main(argv: list[str] | None = None) -> int:
    parser = OneLineParser(prog="python -m perception", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    model = sub.add_parser("model", help="oriented cloud of the object from orbit images")
    model.add_argument("image_dir", type=Path)
    model.add_argument("--camera", type=Path, required=True, help="CAMERA.json")
    model.add_argument("--poses", type=Path, help="POSES.json (world_from_camera, OpenCV axes)")
    model.add_argument("--roi", help="X,Y,Z,R: keep points within R (m) of (X,Y,Z)")
    model.add_argument("--out", type=Path, required=True, help="CLOUD.ply")
    model.add_argument("--dense", choices=METHODS, default=METHODS[0], help="dense method")
    model.add_argument("--table", help="support plane known from the arm (world, m): Z of a "
                       "level table top, or A,B,C,D of a·x + b·y + c·z + d = 0")
    model.add_argument("--debug-dir", type=Path, help="write the sparse model and a picture here")
    model.add_argument("-v", "--verbose", action="store_true", help="let COLMAP's log through")
    args = parser.parse_args(argv)
    try:
        roi = table = None
        if args.roi is not None:  # parsed here, so that its error reads like the others
            x, y, z, r = float_list(4, "--roi")(args.roi)
            roi = Roi((x, y, z), r)
        if args.table is not None:
            table = _table_plane(args.table)
        images, names, intrinsics, poses = load_inputs(args.image_dir, args.camera, args.poses)
        if not args.out.parent.is_dir():
            raise InputError(f"output directory {args.out.parent} does not exist")
    except (InputError, argparse.ArgumentTypeError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    say = _progress(time.perf_counter())
    if poses is None:
        say("no poses given: the cloud is in the reconstruction's own frame and scale")
    options = PipelineOptions(sfm=SfmOptions(verbose=args.verbose),
                              dense=DenseOptions(method=args.dense))
    try:
        result = build_model(images, names, intrinsics, poses, roi, options, say, table)
    except ReconstructionError as exc:
        if sys.stderr.isatty():
            print(file=sys.stderr)
        print(f"error: {exc}", file=sys.stderr)
        return 1
    except InputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    frame = "world frame (m)" if result.metric else "reconstruction frame (own scale)"
    write_ply(args.out, result.cloud, comment=f"perception model, {frame}")
    if args.debug_dir is not None:
        write_debug(args.debug_dir, result)
    if sys.stderr.isatty():
        print(file=sys.stderr)
    print(f"{len(result.cloud)} oriented points in the {frame} written to {args.out} "
          f"in {result.timing['total_s']:.1f} s; they cover about "
          f"{100 * result.coverage:.0f} % of the object's outline in the views",
          file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
