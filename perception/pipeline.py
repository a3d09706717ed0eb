"""Images (and arm poses) in, the planner's oriented cloud out: SfM → dense → fusion →
clean-up → coverage check.

Conventions: as :mod:`perception.geometry` (world_from_camera, OpenCV axes and pixels,
metres). With poses the cloud is in the arm's world frame; without them in COLMAP's own
frame and scale (``PerceptionResult.metric`` says which). The method, and every choice
beyond the seed paper, is written up in docs/perception.md.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from grasp.cloud import OrientedCloud
from perception.cloud import (
    CleanupError,
    CleanupOptions,
    CleanupResult,
    Roi,
    clean_cloud,
    find_table,
)
from perception.coverage import coverage
from perception.dense import DenseOptions, DensePoints, densify
from perception.fusion import (
    FusedPoints,
    FusionOptions,
    fuse,
    surface_normals,
    surface_thickness,
)
from perception.geometry import CameraIntrinsics
from perception.sfm import ReconstructionError, SfmOptions, SparseModel, reconstruct

Progress = Callable[[str], None]


@dataclass(frozen=True)
class PipelineOptions:
    """Settings of every stage, plus the coverage rules: the object model needs at least
    ``min_object_points`` points whose normals span ``min_sectors`` of 8 azimuth sectors
    (the orbit circles the object, so its model must have sides all round), and must fill
    ``min_coverage`` of the object's outline in the views (:mod:`perception.coverage`),
    counting only points where the fused surface is thinner than ``max_thickness`` (m,
    RMS along the normal; inf counts every point).
    An object with fewer than ``min_object_features`` sparse features on it has too little
    texture (the reason given when it cannot be modelled)."""

    sfm: SfmOptions = field(default_factory=SfmOptions)
    dense: DenseOptions = field(default_factory=DenseOptions)
    fusion: FusionOptions = field(default_factory=FusionOptions)
    cleanup: CleanupOptions = field(default_factory=CleanupOptions)
    min_object_points: int = 300
    min_sectors: int = 5
    min_coverage: float = 0.5
    min_object_features: int = 40
    max_thickness: float = 0.0005


@dataclass(frozen=True, eq=False)
class PerceptionResult:
    """The object model (``cloud``), the intermediate results, the ROI used, whether the
    frame is metric (the given world), the wall time of each stage (s) and ``coverage``,
    the estimated fraction of the object's visible surface in the model (0…1)."""

    cloud: OrientedCloud
    sparse: SparseModel
    dense: DensePoints
    fused: FusedPoints
    cleanup: CleanupResult
    roi: Roi
    metric: bool
    timing: dict[str, float]
    coverage: float


def orbit_centre(poses: NDArray[np.float64]) -> Roi:
    """The point nearest to every optical axis (least squares) and a radius of 0.45 × the
    median camera distance from it: where an orbit looks when nobody marked the object."""
    centres, axes = poses[:, :3, 3], poses[:, :3, 2]
    projector = np.eye(3)[None] - axes[:, :, None] * axes[:, None, :]
    a = projector.sum(0)
    b = np.einsum("nij,nj->i", projector, centres)
    centre = np.linalg.lstsq(a, b, rcond=None)[0]
    radius = 0.45 * float(np.median(np.linalg.norm(centres - centre, axis=1)))
    return Roi((float(centre[0]), float(centre[1]), float(centre[2])), radius)


def sectors(cloud: OrientedCloud, up: NDArray[np.float64]) -> int:
    """How many of 8 azimuth sectors about ``up`` the cloud's horizontal normals face (a
    sector counts with 1 % of them)."""
    horizontal = cloud.normals - np.outer(cloud.normals @ up, up)
    strong = np.linalg.norm(horizontal, axis=1) > 0.5
    if not strong.any():
        return 0
    e1 = np.cross(up, [1.0, 0.0, 0.0] if abs(up[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(up, e1)
    azimuth = np.arctan2(horizontal[strong] @ e2, horizontal[strong] @ e1)
    counts = np.bincount(((azimuth + np.pi) / (np.pi / 4)).astype(int) % 8, minlength=8)
    return int((counts >= 0.01 * strong.sum()).sum())


def _object_features(sparse: SparseModel, roi: Roi,
                     table: tuple[float, float, float, float] | None) -> int:
    """Sparse points inside ``roi`` and more than 5 mm above ``table`` (if known)."""
    inside = np.linalg.norm(sparse.points - np.asarray(roi.centre), axis=1) <= roi.radius
    if table is not None:
        inside &= sparse.points @ np.asarray(table[:3]) + table[3] > 0.005
    return int(inside.sum())


def _refuse(sparse: SparseModel, fused: FusedPoints, roi: Roi,
            table: tuple[float, float, float, float] | None, options: PipelineOptions,
            detail: str) -> ReconstructionError:
    """The error for an object that could not be modelled: not covered when the views do
    not look at the marked position; too little texture on it when it holds few
    features; else not covered (``detail`` says how)."""
    registered = sparse.poses[sparse.registered]
    centre = np.asarray(roi.centre)
    cam = np.einsum("nji,nj->ni", registered[:, :3, :3], centre - registered[:, :3, 3])
    k, z = sparse.intrinsics, np.maximum(cam[:, 2], 1e-9)
    u, v = k.fx * cam[:, 0] / z + k.cx, k.fy * cam[:, 1] / z + k.cy
    looked = (cam[:, 2] > 0) & (u >= 0) & (u < k.width) & (v >= 0) & (v < k.height)
    if looked.mean() < 0.5:
        return ReconstructionError("not-covered", "object not covered: the views do not look "
                                   f"at the marked position; {detail}")
    if table is None and len(fused.points):
        inside = np.linalg.norm(fused.points - centre, axis=1) <= roi.radius
        table = find_table(fused.points[inside], fused.normals[inside]) if inside.any() else None
    features = _object_features(sparse, roi, table) if sparse.metric else None
    if features is not None and features < options.min_object_features:
        return ReconstructionError(
            "textureless", f"too little texture on the object: only {features} features "
            f"on it (at least {options.min_object_features} needed); {detail}")
    return ReconstructionError("not-covered", f"object not covered: {detail}")


def build_model(images: Sequence[NDArray[np.uint8]], names: Sequence[str],
                intrinsics: CameraIntrinsics, poses: NDArray[np.float64] | None = None,
                roi: Roi | None = None, options: PipelineOptions = PipelineOptions(),
                progress: Progress | None = None,
                table: tuple[float, float, float, float] | None = None) -> PerceptionResult:
    """The object's oriented cloud from orbit images.

    ``poses``: (N,4,4) world_from_camera from the arm (None: estimated, own frame).
    ``roi``: the marked object position and a radius (None: where the orbit looks).
    ``table``: the support plane known from the arm, (a, b, c, d) with a·x + b·y + c·z + d
    = 0 in the world frame (None: found in the data; ignored without poses).
    Raises :class:`perception.sfm.ReconstructionError` (its ``reason`` says which failure)
    when the images cannot give a model; never returns a cloud that fails the coverage rules.
    """
    say = progress or (lambda _message: None)
    timing: dict[str, float] = {}
    start = time.perf_counter()
    sparse = reconstruct(images, names, intrinsics, poses, options.sfm, say)
    timing.update(sparse.timing)
    timing["sfm_s"] = time.perf_counter() - start
    if not sparse.metric:
        table = None
    if roi is None or not sparse.metric:
        roi = orbit_centre(sparse.poses[sparse.registered])
    t = time.perf_counter()
    say("dense")
    dense = densify(sparse, images, options.dense, say, (np.asarray(roi.centre), roi.radius))
    timing["dense_s"] = time.perf_counter() - t
    t = time.perf_counter()
    say("fusion")
    k = intrinsics.matrix
    fusion_options, cleanup_options = options.fusion, options.cleanup
    if not sparse.metric:  # lengths in the model's own unit: scale the metric settings
        scale = 2.0 * roi.radius / 0.27
        registered = sparse.poses[sparse.registered]
        up = -registered[:, :3, 1].mean(axis=0)  # orbit cameras keep their image x level
        cleanup_options = replace(cleanup_options, **{
            name: getattr(cleanup_options, name) * scale for name in
            ("voxel", "table_distance", "table_margin", "cluster_eps", "prior_band",
             "skirt_height", "skirt_reach")},
            up=tuple(float(v) for v in up / np.linalg.norm(up)))
        fusion_options = replace(fusion_options, **{
            name: getattr(fusion_options, name) * scale for name in
            ("tolerance", "voxel", "radius")})
    fused = fuse(dense, sparse.poses, k, intrinsics.width, intrinsics.height, fusion_options,
                 table)
    timing["fusion_s"] = time.perf_counter() - t
    t = time.perf_counter()
    say("clean-up")
    try:
        cleaned = clean_cloud(fused.points, fused.normals, roi, cleanup_options, table)
    except CleanupError as exc:
        raise _refuse(sparse, fused, roi, table, options, str(exc)) from None
    timing["cleanup_s"] = time.perf_counter() - t
    t = time.perf_counter()
    say("normals")
    normals = surface_normals(cleaned.cloud.points, cleaned.cloud.normals, fused, fusion_options)
    cloud = OrientedCloud(cleaned.cloud.points, normals)
    timing["normals_s"] = time.perf_counter() - t
    table = table if cleaned.table is None else cleaned.table
    if len(cloud) < options.min_object_points:
        raise _refuse(sparse, fused, roi, table, options, f"only {len(cloud)} object points "
                      f"(at least {options.min_object_points} needed)")
    facing = sectors(cloud, np.asarray(cleanup_options.up, dtype=np.float64))
    if facing < options.min_sectors:
        raise _refuse(sparse, fused, roi, table, options, f"its points face {facing} of 8 "
                      f"directions (at least {options.min_sectors} needed)")
    t = time.perf_counter()
    reliable = None
    if np.isfinite(options.max_thickness):
        limit = options.max_thickness * (1.0 if sparse.metric else 2.0 * roi.radius / 0.27)
        reliable = surface_thickness(cloud.points, cloud.normals, fused,
                                     fusion_options.radius, fusion_options.neighbours) < limit
    covered = coverage(cloud.points, cloud.normals, sparse.poses[sparse.registered], k,
                       intrinsics.width, intrinsics.height, table=table, reliable=reliable)
    timing["coverage_s"] = time.perf_counter() - t
    if covered < options.min_coverage:
        raise _refuse(sparse, fused, roi, table, options, f"only {100 * covered:.0f} % of its "
                      f"outline in the views is reconstructed (at least "
                      f"{100 * options.min_coverage:.0f} % needed)")
    timing["total_s"] = time.perf_counter() - start
    return PerceptionResult(cloud, sparse, dense, fused, cleaned, roi, sparse.metric, timing,
                            covered)
