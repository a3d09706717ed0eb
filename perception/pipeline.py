"""Images (and arm poses) in, the planner's oriented cloud out: SfM → dense → clean-up.

Conventions: as :mod:`perception.geometry` (world_from_camera, OpenCV axes and pixels,
metres). With poses the cloud is in the arm's world frame; without them in COLMAP's own
frame and scale (``PerceptionResult.metric`` says which).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from grasp.cloud import OrientedCloud
from perception.cloud import CleanupError, CleanupOptions, CleanupResult, Roi, clean_cloud
from perception.dense import DenseOptions, DensePoints, densify
from perception.geometry import CameraIntrinsics
from perception.sfm import ReconstructionError, SfmOptions, SparseModel, reconstruct

Progress = Callable[[str], None]


@dataclass(frozen=True)
class PipelineOptions:
    """Settings of every stage, plus the coverage rule: the object model needs at least
    ``min_object_points`` points whose normals span ``min_sectors`` of 8 azimuth sectors
    (the orbit circles the object, so its model must have sides all round)."""

    sfm: SfmOptions = field(default_factory=SfmOptions)
    dense: DenseOptions = field(default_factory=DenseOptions)
    cleanup: CleanupOptions = field(default_factory=CleanupOptions)
    min_object_points: int = 300
    min_sectors: int = 5


@dataclass(frozen=True, eq=False)
class PerceptionResult:
    """The object model (``cloud``), the intermediate results, the ROI used, whether the
    frame is metric (the given world) and the wall time of each stage (s)."""

    cloud: OrientedCloud
    sparse: SparseModel
    dense: DensePoints
    cleanup: CleanupResult
    roi: Roi
    metric: bool
    timing: dict[str, float]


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


def _sectors(cloud: OrientedCloud, up: NDArray[np.float64]) -> int:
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


def build_model(images: Sequence[NDArray[np.uint8]], names: Sequence[str],
                intrinsics: CameraIntrinsics, poses: NDArray[np.float64] | None = None,
                roi: Roi | None = None, options: PipelineOptions = PipelineOptions(),
                progress: Progress | None = None) -> PerceptionResult:
    """The object's oriented cloud from orbit images.

    ``poses``: (N,4,4) world_from_camera from the arm (None: estimated, own frame).
    ``roi``: the marked object position and a radius (None: where the orbit looks).
    Raises :class:`perception.sfm.ReconstructionError` (its ``reason`` says which failure)
    when the images cannot give a model; never returns a cloud that fails the coverage rule.
    """
    say = progress or (lambda _message: None)
    timing: dict[str, float] = {}
    start = time.perf_counter()
    sparse = reconstruct(images, names, intrinsics, poses, options.sfm, say)
    timing["sfm_s"] = time.perf_counter() - start
    t = time.perf_counter()
    dense = densify(sparse, images, options.dense, say)
    timing["dense_s"] = time.perf_counter() - t
    if roi is None or not sparse.metric:
        roi = orbit_centre(sparse.poses[sparse.registered])
    t = time.perf_counter()
    cleanup_options = options.cleanup
    if not sparse.metric:  # lengths in the model's own unit: scale the metric settings
        scale = 2.0 * roi.radius / 0.27
        registered = sparse.poses[sparse.registered]
        up = -registered[:, :3, 1].mean(axis=0)  # orbit cameras keep their image x level
        cleanup_options = CleanupOptions(**{**cleanup_options.__dict__, **{
            k: getattr(cleanup_options, k) * scale for k in
            ("voxel", "table_distance", "table_margin", "cluster_eps")},
            "up": tuple(float(v) for v in up / np.linalg.norm(up))})
    try:
        cleaned = clean_cloud(dense.points, dense.normals, roi, cleanup_options)
    except CleanupError as exc:
        raise ReconstructionError("not-covered", f"the reconstruction does not cover the "
                                  f"object: {exc}") from None
    timing["cleanup_s"] = time.perf_counter() - t
    cloud = cleaned.cloud
    if len(cloud) < options.min_object_points:
        raise ReconstructionError("not-covered", f"the reconstruction does not cover the "
                                  f"object: only {len(cloud)} object points "
                                  f"(at least {options.min_object_points} needed)")
    sectors = _sectors(cloud, np.asarray(cleanup_options.up, dtype=np.float64))
    if sectors < options.min_sectors:
        raise ReconstructionError("not-covered", f"the reconstruction does not cover the "
                                  f"object: its points face {sectors} of 8 directions "
                                  f"(at least {options.min_sectors} needed)")
    timing["total_s"] = time.perf_counter() - start
    return PerceptionResult(cloud, sparse, dense, cleaned, roi, sparse.metric, timing)
