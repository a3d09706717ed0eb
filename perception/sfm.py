"""Structure from motion with pycolmap: sparse points and refined camera poses.

Conventions
-----------
- Images are H×W×3 uint8 RGB arrays, all taken with one camera (``CameraIntrinsics``,
  OpenCV pixels; the +0.5 shift to COLMAP's pixel centres happens only here).
- Poses are ``world_from_camera`` 4×4 with OpenCV axes, metres; COLMAP stores
  ``cam_from_world``, converted at this module's boundary.
- Observations in :class:`SparseModel` are OpenCV pixel coordinates.

Two modes:
- **known poses** (the arm's forward kinematics): match views whose poses are near,
  triangulate with the given poses, refine poses and points by bundle adjustment (the
  intrinsics stay fixed), then bring the result back into the arm's frame by the similarity
  that best maps the refined camera centres onto the given ones;
- **unknown poses**: incremental mapping; when camera centres are given the model is
  scaled and placed by them, otherwise it stays in COLMAP's own frame and scale.

pycolmap needs files (a database and an image folder): they live in a temporary
directory that :func:`reconstruct` creates and always removes. COLMAP's own log stays off
stderr unless ``SfmOptions.verbose`` (:mod:`perception.quiet`). The method and the
choices beyond the seed paper are written up in docs/perception.md.
"""

from __future__ import annotations

import logging
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import pycolmap
from numpy.typing import NDArray

from perception.geometry import CameraIntrinsics, InputError, invert_pose
from perception.quiet import native_quiet

MIN_IMAGES = 3
"""Fewest images that can give a model."""

Progress = Callable[[str], None]


class ReconstructionError(RuntimeError):
    """The images cannot give a model. ``reason`` is one of ``too-few-images``,
    ``no-overlap`` ("images do not overlap"), ``textureless`` ("too little texture"),
    ``not-covered`` ("object not covered"); the message says it for a person."""

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(message)
        self.reason = reason


@dataclass(frozen=True)
class SfmOptions:
    """Settings: ``max_features`` per image, ``first_octave`` of the SIFT pyramid (COLMAP's
    default −1 doubles the image first: 4× the work for features this pipeline does not
    need), ``min_keypoints`` (median per image below which the scene has too little
    texture), ``min_inliers`` for a matched pair, ``pair_angle`` (rad, largest angle between
    viewing directions of pairs matched in known-pose mode: the orbit's neighbours),
    ``refine_poses`` (bundle adjustment in known-pose mode), ``use_known_poses`` (False:
    map incrementally even when poses are given, and use them only for scale and place),
    ``threads`` for feature extraction and matching (the features and matches are the
    same with any count, but with more than one the poses and points may differ by
    floating-point rounding, ~1e-13 m, from run to run: 1 makes the model bit-for-bit
    reproducible), ``ba_threads`` for bundle adjustment and mapping (more than 1 makes
    Ceres' sums depend on thread scheduling), ``seed`` (of COLMAP's random choices),
    ``verbose`` (let COLMAP's log through to stderr)."""

    max_features: int = 4096
    first_octave: int = 0
    min_keypoints: int = 30
    min_inliers: int = 30
    pair_angle: float = np.radians(25.0)
    refine_poses: bool = True
    use_known_poses: bool = True
    threads: int = 2
    ba_threads: int = 1
    seed: int = 0
    verbose: bool = False


@dataclass(frozen=True, eq=False)
class SparseModel:
    """A sparse reconstruction.

    ``poses``: (N,4,4) world_from_camera of the input images (OpenCV axes; NaN where an
    image was not registered), ``registered`` (N,) bools, ``points`` (M,3) metres,
    ``point_errors`` (M,) mean reprojection error (px), ``observations[i]``: for image i a
    pair (point indices (K,), pixel coordinates (K,2) OpenCV), ``metric``: whether the frame
    is the given one (metres, the arm's world) or COLMAP's own. ``colmap`` is the
    pycolmap reconstruction, kept for writing debug output. ``timing``: wall time (s) of
    each stage (``features_s``, ``matching_s``, ``triangulation_s``, ``bundle_adjustment_s``
    or ``mapping_s``). ``keypoints``: (N,) features found per image.
    """

    names: tuple[str, ...]
    intrinsics: CameraIntrinsics
    poses: NDArray[np.float64]
    registered: NDArray[np.bool_]
    points: NDArray[np.float64]
    point_errors: NDArray[np.float64]
    observations: tuple[tuple[NDArray[np.int64], NDArray[np.float64]], ...]
    metric: bool
    colmap: pycolmap.Reconstruction = field(repr=False)
    timing: dict[str, float] = field(default_factory=dict)
    keypoints: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, np.int64))

    def write_colmap(self, directory: str | Path) -> None:
        """The sparse model in COLMAP's binary format (cameras.bin, images.bin, …)."""
        Path(directory).mkdir(parents=True, exist_ok=True)
        self.colmap.write(str(directory))


def _rigid_from_pose(world_from_camera: NDArray[np.float64]) -> pycolmap.Rigid3d:
    return pycolmap.Rigid3d(invert_pose(world_from_camera)[:3, :4])


def _pose_from_image(image: pycolmap.Image) -> NDArray[np.float64]:
    cam_from_world = np.eye(4)
    cam_from_world[:3, :4] = image.cam_from_world().matrix()
    return invert_pose(cam_from_world)


def _neighbour_pairs(poses: NDArray[np.float64], max_angle: float) -> list[tuple[int, int]]:
    """Pairs of views whose optical axes are within ``max_angle`` (each view gets at least
    its two nearest, so that an orbit stays connected)."""
    axes = poses[:, :3, 2]
    cosines = np.clip(axes @ axes.T, -1, 1)
    n = len(poses)
    pairs = set()
    for i in range(n):
        order = np.argsort(-cosines[i])
        order = order[order != i]
        for j in order[:2]:
            pairs.add((min(i, j), max(i, j)))
        for j in np.nonzero(cosines[i] >= np.cos(max_angle))[0]:
            if j != i:
                pairs.add((min(i, int(j)), max(i, int(j))))
    return sorted(pairs)


def _components(n: int, edges: Sequence[tuple[int, int]]) -> list[list[int]]:
    parent = list(range(n))

    def find(a: int) -> int:
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    for a, b in edges:
        parent[find(a)] = find(b)
    groups: dict[int, list[int]] = {}
    for i in range(n):
        groups.setdefault(find(i), []).append(i)
    return sorted(groups.values(), key=len, reverse=True)


def _mapper_options(options: SfmOptions) -> pycolmap.IncrementalPipelineOptions:
    mapping = pycolmap.IncrementalPipelineOptions()
    mapping.ba_refine_focal_length = False
    mapping.ba_refine_principal_point = False
    mapping.ba_refine_extra_params = False
    mapping.num_threads = options.ba_threads
    mapping.min_num_matches = options.min_inliers
    mapping.multiple_models = False
    mapping.extract_colors = False
    mapping.mapper.abs_pose_min_num_inliers = 15
    mapping.mapper.abs_pose_min_inlier_ratio = 0.1
    mapping.mapper.abs_pose_refine_focal_length = False
    mapping.mapper.abs_pose_refine_extra_params = False
    mapping.mapper.init_min_tri_angle = 8.0
    mapping.random_seed = options.seed
    mapping.triangulation.random_seed = options.seed
    return mapping


def reconstruct(images: Sequence[NDArray[np.uint8]], names: Sequence[str],
                intrinsics: CameraIntrinsics, poses: NDArray[np.float64] | None = None,
                options: SfmOptions = SfmOptions(), progress: Progress | None = None
                ) -> SparseModel:
    """Sparse model of ``images`` (named ``names``, all of size ``intrinsics``).

    ``poses``: (N,4,4) world_from_camera from the arm, or None. Raises
    :class:`ReconstructionError` when the images cannot give a model and
    :class:`InputError` for inconsistent inputs.
    """
    say = progress or (lambda _message: None)
    n = len(images)
    if len(names) != n or len(set(names)) != n:
        raise InputError("image names must be unique, one per image")
    if n < MIN_IMAGES:
        raise ReconstructionError("too-few-images",
                                  f"too few images: {n} (at least {MIN_IMAGES} needed)")
    for name, image in zip(names, images, strict=True):
        if image.shape != (intrinsics.height, intrinsics.width, 3) or image.dtype != np.uint8:
            raise InputError(f"image {name} is {image.shape} {image.dtype}, expected "
                             f"{intrinsics.height}×{intrinsics.width}×3 uint8")
    if poses is not None:
        poses = np.asarray(poses, dtype=np.float64)
        if poses.shape != (n, 4, 4):
            raise InputError(f"poses must be ({n},4,4), got {poses.shape}")
    logging.getLogger("pycolmap").setLevel(logging.DEBUG if options.verbose else logging.WARNING)
    timing: dict[str, float] = {}
    clock = [time.perf_counter()]

    def lap(stage: str) -> None:
        now = time.perf_counter()
        timing[stage] = timing.get(stage, 0.0) + now - clock[0]
        clock[0] = now

    quiet = native_quiet(options.verbose)
    with tempfile.TemporaryDirectory(prefix="perception-sfm-") as tmp, quiet:
        root = Path(tmp)
        image_dir = root / "images"
        image_dir.mkdir()
        files = [f"{i:04d}.png" for i in range(n)]
        for file, image in zip(files, images, strict=True):
            cv2.imwrite(str(image_dir / file), image[..., ::-1], [cv2.IMWRITE_PNG_COMPRESSION, 1])
        database = root / "database.db"
        say("features")
        reader = pycolmap.ImageReaderOptions()
        reader.camera_model = "PINHOLE"
        reader.camera_params = intrinsics.colmap_params()
        extraction = pycolmap.FeatureExtractionOptions()
        extraction.num_threads = options.threads
        extraction.sift.max_num_features = options.max_features
        extraction.sift.first_octave = options.first_octave
        pycolmap.extract_features(database, image_dir, image_names=files,
                                  camera_mode=pycolmap.CameraMode.SINGLE,
                                  reader_options=reader, extraction_options=extraction,
                                  device=pycolmap.Device.cpu)
        db = pycolmap.Database.open(str(database))
        try:
            ids = {db.read_image_with_name(f).image_id: i for i, f in enumerate(files)}
            keypoints = np.array([db.num_keypoints_for_image(i) for i in ids])
        finally:
            db.close()
        keypoints = keypoints[np.argsort(list(ids.values()))]
        lap("features_s")
        if np.median(keypoints) < options.min_keypoints:
            raise ReconstructionError(
                "textureless", f"too little texture: only {int(np.median(keypoints))} "
                f"features per image (median; at least {options.min_keypoints} needed)")
        say("matching")
        matching = pycolmap.FeatureMatchingOptions()
        matching.num_threads = options.threads
        verification = pycolmap.TwoViewGeometryOptions()
        verification.min_num_inliers = options.min_inliers
        verification.ransac.random_seed = options.seed  # COLMAP's default (-1) reseeds per run
        if poses is not None:
            pair_file = root / "pairs.txt"
            pair_file.write_text("".join(f"{files[a]} {files[b]}\n"
                                         for a, b in _neighbour_pairs(poses, options.pair_angle)))
            pairing = pycolmap.ImportedPairingOptions()
            pairing.match_list_path = str(pair_file)
            pycolmap.match_image_pairs(database, matching_options=matching,
                                       pairing_options=pairing,
                                       verification_options=verification,
                                       device=pycolmap.Device.cpu)
        else:
            pycolmap.match_exhaustive(database, matching_options=matching,
                                      verification_options=verification,
                                      device=pycolmap.Device.cpu)
        db = pycolmap.Database.open(str(database))
        try:
            pair_ids, geometries = db.read_two_view_geometries()
            edges = []
            for pair_id, geometry in zip(pair_ids, geometries, strict=True):
                a, b = pycolmap.pair_id_to_image_pair(pair_id)
                if len(geometry.inlier_matches) >= options.min_inliers:
                    edges.append((ids[a], ids[b]))
        finally:
            db.close()
        lap("matching_s")
        groups = _components(n, edges)
        few = np.median(keypoints) < 4 * options.min_keypoints
        if not edges and few:
            raise ReconstructionError(
                "textureless", f"too little texture: only {int(np.median(keypoints))} "
                f"features per image (median), and no pair of images shares enough of them")
        if not edges:
            raise ReconstructionError("no-overlap", "images do not overlap: no pair of "
                                      "images shares enough matched features")
        known = poses is not None and options.use_known_poses
        # with known poses every group of overlapping images is triangulated in the one
        # frame the poses share (an orbit from several stances makes one group each);
        # without, only the largest group can be mapped
        usable = sum(len(g) for g in groups if len(g) >= MIN_IMAGES) if known else \
            len(groups[0])
        if len(groups[0]) < MIN_IMAGES or usable < (n + 1) // 2:
            held = (f"the groups of {MIN_IMAGES} or more overlapping images hold {usable}"
                    if known else f"the largest connected group holds {len(groups[0])}")
            raise ReconstructionError("no-overlap", f"images do not overlap: {held} of {n} "
                                      "images")
        if known:
            say("triangulation")
            rec = _triangulate_known(database, image_dir, files, intrinsics, poses, root,
                                     options, lap)
            metric = True
        else:
            say("mapping")
            rec, metric = _map_unknown(database, image_dir, root, poses, files, options)
            lap("mapping_s")
    model = _to_model(rec, files, names, intrinsics, metric)
    lap("conversion_s")
    return SparseModel(**{**model.__dict__, "timing": timing, "keypoints": keypoints})


def _triangulate_known(database: Path, image_dir: Path, files: Sequence[str],
                       intrinsics: CameraIntrinsics, poses: NDArray[np.float64], root: Path,
                       options: SfmOptions, lap: Callable[[str], None]
                       ) -> pycolmap.Reconstruction:
    rec = pycolmap.Reconstruction()
    db = pycolmap.Database.open(str(database))
    try:
        camera = db.read_all_cameras()[0]
        rec.add_camera_with_trivial_rig(camera)
        for i, file in enumerate(files):
            stored = db.read_image_with_name(file)
            keypoints = db.read_keypoints(stored.image_id)[:, :2]
            image = pycolmap.Image(name=file, image_id=stored.image_id,
                                   camera_id=camera.camera_id,
                                   points2D=pycolmap.Point2DList(
                                       [pycolmap.Point2D(xy) for xy in keypoints]))
            rec.add_image_with_trivial_frame(image, _rigid_from_pose(poses[i]))
    finally:
        db.close()
    mapping = _mapper_options(options)
    out = root / "triangulated"
    out.mkdir()
    rec = pycolmap.triangulate_points(rec, database, image_dir, out, options=mapping)
    lap("triangulation_s")
    if options.refine_poses and rec.num_points3D() > 0:
        given = np.array([poses[files.index(rec.image(i).name)][:3, 3]
                          for i in rec.reg_image_ids()])
        ba = pycolmap.BundleAdjustmentOptions()
        ba.refine_focal_length = False
        ba.refine_principal_point = False
        ba.refine_extra_params = False
        ba.print_summary = False
        ba.ceres.loss_function_type = pycolmap.LossFunctionType.CAUCHY
        ba.ceres.solver_options.num_threads = options.ba_threads
        pycolmap.bundle_adjustment(rec, ba)
        refined = np.array([rec.image(i).projection_center() for i in rec.reg_image_ids()])
        sim = pycolmap.estimate_sim3d(refined, given)
        if sim is not None:
            rec.transform(sim)
        lap("bundle_adjustment_s")
    return rec


def _map_unknown(database: Path, image_dir: Path, root: Path, poses: NDArray[np.float64] | None,
                 files: Sequence[str], options: SfmOptions
                 ) -> tuple[pycolmap.Reconstruction, bool]:
    out = root / "mapped"
    out.mkdir()
    models = pycolmap.incremental_mapping(database, image_dir, out,
                                          options=_mapper_options(options))
    if not models:
        raise ReconstructionError("no-overlap", "images do not overlap: incremental mapping "
                                  "found no initial pair")
    rec = max(models.values(), key=lambda r: r.num_reg_images())
    n = len(files)
    if rec.num_reg_images() < max(MIN_IMAGES, (n + 1) // 2):
        raise ReconstructionError("no-overlap", f"images do not overlap: only "
                                  f"{rec.num_reg_images()} of {n} images could be registered")
    if poses is None:
        return rec, False
    ids = list(rec.reg_image_ids())
    centres = np.array([rec.image(i).projection_center() for i in ids])
    given = np.array([poses[files.index(rec.image(i).name)][:3, 3] for i in ids])
    sim = pycolmap.estimate_sim3d(centres, given)
    if sim is None:
        raise ReconstructionError("no-overlap", "the registered cameras are degenerate: "
                                  "cannot place the model by the given camera centres")
    rec.transform(sim)
    return rec, True


def _to_model(rec: pycolmap.Reconstruction, files: Sequence[str], names: Sequence[str],
              intrinsics: CameraIntrinsics, metric: bool) -> SparseModel:
    n = len(files)
    point_ids = sorted(rec.point3D_ids())
    index = {pid: k for k, pid in enumerate(point_ids)}
    points = np.array([rec.point3D(p).xyz for p in point_ids]).reshape(-1, 3)
    errors = np.array([rec.point3D(p).error for p in point_ids])
    poses = np.full((n, 4, 4), np.nan)
    registered = np.zeros(n, bool)
    observations: list[tuple[NDArray[np.int64], NDArray[np.float64]]] = [
        (np.zeros(0, np.int64), np.zeros((0, 2))) for _ in range(n)]
    for image_id in rec.reg_image_ids():
        image = rec.image(image_id)
        i = files.index(image.name)
        poses[i] = _pose_from_image(image)
        registered[i] = True
        seen = [(index[p.point3D_id], p.xy) for p in image.points2D if p.has_point3D()]
        if seen:
            observations[i] = (np.array([s[0] for s in seen], np.int64),
                               np.array([s[1] for s in seen]) - 0.5)
    for image_id in rec.reg_image_ids():
        rec.image(image_id).name = names[files.index(rec.image(image_id).name)]
    return SparseModel(tuple(names), intrinsics, poses, registered, points, errors,
                       tuple(observations), metric, rec)
