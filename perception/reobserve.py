"""The re-observation cloud: an oriented partial cloud of the object from 2–6 wrist RGB
views taken after the base's drive, for the re-correction (:func:`perception.register.register`).

Frames and units: metres; poses are ``world_from_camera`` (4×4, OpenCV camera axes) in the
map *as the robot believes it* — the arm's forward kinematics composed with the base pose
the EKF estimates — so every view carries the base's error as one common offset. The
cloud is expressed in that same believed map; the registration to the model then measures
the offset. The table top is the horizontal plane z = ``table_z`` of the map.

Perception's own stages, run over the few views (docs/perception.md, "Re-observation"):
features, matching, triangulation with the given poses and bundle adjustment
(:func:`perception.sfm.reconstruct`), then :func:`regauge`: the similarity that brings the
refined poses back onto the given ones is fitted to their orientations as well as their
centres (from the centres alone, as the orbit pipeline does, it is loose about the line
through a few views on a short arc and moved the cloud by 2–4 mm); SGBM on the view
pairs around the object's own features (:func:`perception.dense.densify`; support
points below those features carry its crop and disparity range down to the table); the
voxel average
(:func:`perception.fusion.fuse`) without its multi-view consistency check (with a handful
of views one pair that matched badly leaves a wrong depth map that vetoes the object's
good points: on an end-on box it left 24 of 3000); clean-up with the known table plane
(:func:`perception.cloud.clean_cloud`); PCA normals (:func:`perception.fusion.surface_normals`);
the coverage estimate (:func:`perception.coverage.coverage`).

Refusals raise :class:`ReobserveError` with ``reason`` one of :data:`REASONS`; malformed
input raises :class:`perception.geometry.InputError`. Pure: numpy/OpenCV/pycolmap/Open3D
over arrays; no devices, no network.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from grasp.cloud import OrientedCloud
from perception.cloud import CleanupError, CleanupOptions, Roi, clean_cloud
from perception.coverage import coverage
from perception.dense import DenseOptions, densify
from perception.fusion import FusionOptions, fuse, surface_normals
from perception.geometry import CameraIntrinsics, InputError, as_views, invert_pose
from perception.sfm import (
    MIN_IMAGES,
    ReconstructionError,
    SfmOptions,
    SparseModel,
    reconstruct,
)

Array = NDArray[np.float64]

MIN_VIEWS, MAX_VIEWS = 2, 6
"""The wrist views a re-observation takes (the sparse stage itself needs ``MIN_IMAGES``)."""

REASONS = ("too-few-views", "textureless", "no-overlap", "not-covered")
"""Why the views cannot give a partial cloud: too few views for the sparse stage, "too
little texture", "views do not overlap", "object not covered"."""


class ReobserveError(ReconstructionError):
    """The views cannot give a partial cloud; ``reason`` is one of :data:`REASONS` and the
    message says it for a person (it starts with the reason's words)."""


@dataclass(frozen=True)
class ReobserveOptions:
    """Settings of the stages (see the module docstring) and the refusal rules: at least
    ``min_object_features`` sparse features on the object (inside the ROI, more than
    ``object_height`` m above the table), ``min_points`` object points after clean-up, the
    ROI's centre in front of and inside at least ``min_looking`` of the views;
    ``focus_margin`` (m) around the object's sparse features for the dense stage."""

    sfm: SfmOptions = field(default_factory=SfmOptions)
    dense: DenseOptions = field(default_factory=DenseOptions)
    fusion: FusionOptions = field(default_factory=lambda: FusionOptions(consistency=False))
    cleanup: CleanupOptions = field(default_factory=CleanupOptions)
    min_object_features: int = 20
    object_height: float = 0.005
    min_points: int = 300
    min_looking: float = 0.5
    focus_margin: float = 0.05
    normals: bool = True


@dataclass(frozen=True, eq=False)
class PartialCloud:
    """The object's partial oriented cloud in the believed map (m, outward unit normals).

    ``coverage``: the filled share (0…1) of the object's outline in the given views (the
    model points' cells against the outline of them and their feet on the table; median
    over the views), i.e. how much of what the views frame of the object the cloud holds.
    ``object_features``: sparse features on the object; ``object_centre``: their median
    (m, believed map), where the object was seen (to aim a second look at); ``table``:
    the support plane as clean-up refined it from the given one (a, b, c, d;
    a·x + b·y + c·z + d = 0, map); ``counts``: points after each stage; ``timing``: wall
    seconds per stage and ``total_s``."""

    cloud: OrientedCloud
    coverage: float
    object_features: int
    object_centre: Array
    table: tuple[float, float, float, float]
    counts: dict[str, int]
    timing: dict[str, float]

    def to_json(self) -> dict:
        return {"points": len(self.cloud), "coverage": self.coverage,
                "object_features": self.object_features,
                "object_centre": self.object_centre.tolist(), "table": list(self.table),
                "counts": self.counts,
                "timing": self.timing}


def _check(images: Sequence[NDArray[np.uint8]], camera: CameraIntrinsics, poses: ArrayLike,
           roi: Roi, table_z: float) -> Array:
    if not isinstance(roi, Roi):
        raise InputError("roi must be a perception.cloud.Roi (centre m, radius m, map)")
    return as_views(images, camera, poses, table_z, "a re-observation", (MIN_VIEWS, MAX_VIEWS))


def _looking(poses: Array, camera: CameraIntrinsics, centre: Array) -> float:
    """Share of the views with ``centre`` in front of the camera and inside the image."""
    cam = np.stack([invert_pose(p)[:3, :3] @ centre + invert_pose(p)[:3, 3] for p in poses])
    z = np.maximum(cam[:, 2], 1e-9)
    u, v = camera.fx * cam[:, 0] / z + camera.cx, camera.fy * cam[:, 1] / z + camera.cy
    inside = (cam[:, 2] > 0) & (u >= 0) & (u < camera.width) & (v >= 0) & (v < camera.height)
    return float(inside.mean())


def _object_focus(features: Array, roi: Roi, margin: float) -> tuple[Array, float]:
    """The ball the dense stage matches in: around the object's own sparse features (their
    median, out to the 95th percentile of their distances plus ``margin`` m: the features
    lie mostly on its top, the margin reaches its sides), within the ROI. SGBM's crop and
    disparity range follow the sparse points inside the ball."""
    middle = np.median(features, axis=0)
    reach = float(np.percentile(np.linalg.norm(features - middle, axis=1), 95)) + margin
    return middle, min(reach, roi.radius)


def regauge(sparse: SparseModel, given: Array) -> SparseModel:
    """``sparse`` moved by the similarity that best maps its (bundle-adjusted) poses onto
    the ``given`` ones, orientations and centres both: the rotation from the views' own
    orientations (the centres of a few views on a short arc leave it loose about the line
    through them), then scale and shift from the centres (least squares)."""
    ok = sparse.registered
    refined, target = sparse.poses[ok], given[ok]
    u, _, vt = np.linalg.svd(np.einsum("nij,nkj->ik", target[:, :3, :3], refined[:, :3, :3]))
    turn = u @ np.diag([1.0, 1.0, np.linalg.det(u @ vt)]) @ vt
    c, g = refined[:, :3, 3], target[:, :3, 3]
    cm, gm = c.mean(axis=0), g.mean(axis=0)
    rc = (c - cm) @ turn.T
    scale = float(np.sum(rc * (g - gm)) / max(float(np.sum(rc**2)), 1e-12))
    shift = gm - scale * turn @ cm
    poses = sparse.poses.copy()
    poses[ok, :3, :3] = turn @ refined[:, :3, :3]
    poses[ok, :3, 3] = scale * c @ turn.T + shift
    return replace(sparse, poses=poses, points=scale * sparse.points @ turn.T + shift)


def _with_feet(sparse: SparseModel, on_object: NDArray[np.int64], table_z: float,
               camera: CameraIntrinsics, fractions: Sequence[float] = (0.0, 0.25, 0.5, 0.75)
               ) -> SparseModel:
    """``sparse`` plus, below every feature on the object, points at ``fractions`` of its
    height over the table, listed as seen by every view they project into. The dense
    stage takes its crop and disparity range from the sparse points a pair shares; the
    features of a few views lie mostly on the object's top, and its sides down to the
    table (the object stands on it) fell outside that range."""
    top = sparse.points[on_object]
    feet = np.concatenate([np.column_stack([top[:, :2], table_z + f * (top[:, 2] - table_z)])
                           for f in fractions])
    first = len(sparse.points)
    ids = np.arange(first, first + len(feet))
    observations = []
    for i, (seen, uv) in enumerate(sparse.observations):
        if not sparse.registered[i]:
            observations.append((seen, uv))
            continue
        cam = feet @ invert_pose(sparse.poses[i])[:3, :3].T + invert_pose(sparse.poses[i])[:3, 3]
        z = np.maximum(cam[:, 2], 1e-9)
        pix = cam[:, :2] / z[:, None] * [camera.fx, camera.fy] + [camera.cx, camera.cy]
        inside = ((cam[:, 2] > 0) & (pix[:, 0] >= 0) & (pix[:, 0] < camera.width)
                  & (pix[:, 1] >= 0) & (pix[:, 1] < camera.height))
        observations.append((np.concatenate([seen, ids[inside]]),
                             np.concatenate([uv, pix[inside]])))
    return replace(sparse, points=np.concatenate([sparse.points, feet]),
                   point_errors=np.concatenate([sparse.point_errors, np.zeros(len(feet))]),
                   observations=tuple(observations))


def partial_cloud(images: Sequence[NDArray[np.uint8]], camera: CameraIntrinsics,
                  poses: ArrayLike, roi: Roi, table_z: float,
                  options: ReobserveOptions | None = None) -> PartialCloud:
    """The object's oriented partial cloud (believed map, m) from 2–6 wrist RGB views.

    ``images``: H×W×3 uint8 RGB, all of ``camera``'s size (OpenCV pinhole, no distortion).
    ``poses``: (V,4,4) world_from_camera in the map as the robot believes it (arm FK ∘ the
    EKF's base pose). ``roi``: where the object is expected (its model's centre, m, map)
    and a radius that holds it plus the base's error. ``table_z``: the table top's height
    in the map (m). Raises :class:`ReobserveError` (``reason`` in :data:`REASONS`) when the
    views cannot give a cloud, :class:`InputError` for malformed input.
    """
    opt = options or ReobserveOptions()
    stack = _check(images, camera, poses, roi, table_z)
    start = time.perf_counter()
    timing: dict[str, float] = {}
    if len(stack) < MIN_IMAGES:
        raise ReobserveError("too-few-views", f"too few views: {len(stack)} (the sparse stage "
                             f"triangulates from at least {MIN_IMAGES})")
    centre = np.asarray(roi.centre, dtype=np.float64)
    if _looking(stack, camera, centre) < opt.min_looking:
        raise ReobserveError("not-covered", "object not covered: the views do not look at the "
                             "region of interest")
    images = [np.ascontiguousarray(image) for image in images]
    names = [f"view_{i}" for i in range(len(images))]
    try:
        sparse = reconstruct(images, names, camera, stack, opt.sfm)
    except ReconstructionError as exc:
        reason = "no-overlap" if exc.reason == "no-overlap" else exc.reason
        raise ReobserveError(reason, str(exc).replace("images do not", "views do not")
                             ) from None
    if opt.sfm.refine_poses:
        sparse = regauge(sparse, stack)
    timing.update(sparse.timing)
    timing["sfm_s"] = time.perf_counter() - start
    plane = (0.0, 0.0, 1.0, -float(table_z))
    on_object = np.linalg.norm(sparse.points - centre, axis=1) <= roi.radius
    on_object &= sparse.points[:, 2] > table_z + opt.object_height
    features = int(on_object.sum())
    if features < opt.min_object_features:
        raise ReobserveError("textureless", f"too little texture on the object: only "
                             f"{features} features on it matched across the views (at least "
                             f"{opt.min_object_features} needed; views more than about 25° "
                             f"apart match too few as well)")
    t = time.perf_counter()
    focus = _object_focus(sparse.points[on_object], roi, opt.focus_margin)
    supported = _with_feet(sparse, np.nonzero(on_object)[0], table_z, camera)
    dense = densify(supported, images, opt.dense, None, focus)
    timing["dense_s"] = time.perf_counter() - t
    t = time.perf_counter()
    fused = fuse(dense, sparse.poses, camera.matrix, camera.width, camera.height, opt.fusion)
    timing["fusion_s"] = time.perf_counter() - t
    t = time.perf_counter()
    try:
        cleaned = clean_cloud(fused.points, fused.normals, roi, opt.cleanup, plane)
    except CleanupError as exc:
        raise ReobserveError("not-covered", f"object not covered: {exc}") from None
    timing["cleanup_s"] = time.perf_counter() - t
    counts = {"sparse": len(sparse.points), "dense": len(dense.points),
              **{f"fused_{k}": v for k, v in fused.counts.items()},
              **{f"cleanup_{k}": v for k, v in cleaned.counts.items()}}
    if len(cleaned.cloud) < opt.min_points:
        raise ReobserveError("not-covered", f"object not covered: only {len(cleaned.cloud)} "
                             f"object points (at least {opt.min_points} needed)")
    t = time.perf_counter()
    normals = (surface_normals(cleaned.cloud.points, cleaned.cloud.normals, fused, opt.fusion)
               if opt.normals else cleaned.cloud.normals)
    cloud = OrientedCloud(cleaned.cloud.points, normals)
    timing["normals_s"] = time.perf_counter() - t
    t = time.perf_counter()
    table = tuple(float(v) for v in (cleaned.table or plane))
    covered = coverage(cloud.points, cloud.normals, stack, camera.matrix, camera.width,
                       camera.height, views=len(stack), table=table)
    timing["coverage_s"] = time.perf_counter() - t
    timing["total_s"] = time.perf_counter() - start
    return PartialCloud(cloud, covered, features, focus[0], table, counts, timing)
