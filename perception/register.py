"""Re-correction after the drive: register a few wrist views to the object model
(docs/f3.md §3).

Frames (REP-105, metres, radians). The object model is in ``map``. After the drive the
robot takes 2–6 wrist views; their camera poses are computed from the arm's forward
kinematics and the base's *estimated* pose η̂, so the partial cloud is expressed in the
map as the robot believes it to be. If the base truly stands at η, the observed object
appears moved by ``planar(η̂) · planar(η)⁻¹``; the registration (observed → model) is
therefore ``T = planar(η) · planar(η̂)⁻¹``, a rotation about z plus a horizontal shift,
and the base's true pose follows as ``planar(η) = T · planar(η̂)``.

Steps: thin the observed cloud; Open3D point-to-plane ICP (the model's normals) from the
EKF's start (identity: the observation is already in the estimated map) and from that start
with the centroids' horizontal offset removed (the capture for errors beyond the coarsest
distance), coarse to fine over a schedule of correspondence distances; keep the better
fit; then the checks, each with a named reason:

- ``too_few_points``: not enough of the object was seen;
- ``low_fitness``: too few observed points lie near the model after the fit;
- ``high_rmse``: the inliers lie too far from it;
- ``not_planar``: the fit tilts or lifts the object, which no base error does;
- ``ambiguous``: the views do not pin the planar pose — the surface seen (its own normals,
  not the model's) leaves a planar motion that slides it along itself (:func:`observability`:
  a flat face seen alone, an object seen end-on, a body of revolution), the covariance of
  (x, y, θ) from the point-to-plane normal equations is too wide, or another start
  converges to a different pose that fits as well (symmetry).

Pure: numpy, scipy and Open3D over arrays; no I/O.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import open3d as o3d
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from grasp.cloud import OrientedCloud
from grasp.uncertainty import check_covariance, planar_of, planar_pose, rotation_angle

Array = NDArray[np.float64]

REASONS = ("too_few_points", "low_fitness", "high_rmse", "not_planar", "ambiguous")


@dataclass(frozen=True)
class RegistrationOptions:
    """Thresholds and schedule (m, rad; docs/f3.md §3 for the reasoning)."""

    voxel_size: float = 0.002
    schedule: tuple[float, ...] = (0.06, 0.03, 0.012, 0.005)
    iterations: int = 40
    fit_distance: float = 0.004
    min_points: int = 300
    min_fitness: float = 0.8
    max_rmse: float = 0.0015
    max_tilt: float = math.radians(1.5)
    max_lift: float = 0.004
    max_sigma_xy: float = 0.0015
    max_sigma_theta: float = math.radians(0.3)
    covariance_spacing: float = 0.005
    normal_radius: float = 0.006
    min_observability: float = 0.01
    restart_angles: tuple[float, ...] = (math.radians(-15.0), math.radians(15.0))
    restart_shifts: tuple[float, ...] = (0.03,)
    distinct_position: float = 0.004
    distinct_angle: float = math.radians(1.5)
    fitness_margin: float = 0.05

    def __post_init__(self) -> None:
        positive = ("voxel_size", "fit_distance", "max_rmse", "max_sigma_xy", "max_sigma_theta",
                    "covariance_spacing", "distinct_position", "distinct_angle",
                    "normal_radius", "min_observability")
        for name in positive:
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"RegistrationOptions.{name} must be positive, got {v!r}")
        if not self.schedule or any(not (math.isfinite(d) and d > 0) for d in self.schedule):
            raise ValueError("RegistrationOptions.schedule needs positive distances (m)")
        if self.iterations < 1 or self.min_points < 3 or not 0 <= self.min_fitness <= 1:
            raise ValueError("RegistrationOptions: iterations ≥ 1, min_points ≥ 3, "
                             "0 ≤ min_fitness ≤ 1")


@dataclass(frozen=True, eq=False)
class Registration:
    """The fit of the observed partial cloud to the model.

    ``transform``: the ICP result (4×4, observed → model, map). ``planar``: its planar part
    (rotation about z and horizontal shift), what the base's error explains.
    ``covariance``: 3×3 over (δθ about ``centre``, δx, δy) of the planar part (rad², m²).
    ``ok`` False with ``reason`` (one of :data:`REASONS`) and ``message`` when the fit must
    not be used.
    """

    ok: bool
    reason: str | None
    message: str
    transform: Array
    planar: Array
    fitness: float
    inlier_rmse: float
    covariance: Array
    centre: Array
    points: int
    seconds: float

    def to_json(self) -> dict:
        return {"ok": self.ok, "reason": self.reason, "message": self.message,
                "planar": planar_of(self.planar).tolist(), "fitness": self.fitness,
                "inlier_rmse": self.inlier_rmse, "points": self.points,
                "sigma": np.sqrt(np.clip(np.diag(self.covariance), 0, None)).tolist(),
                "seconds": self.seconds}


def _cloud(points: Array, normals: Array | None = None) -> o3d.geometry.PointCloud:
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.array(points, np.float64)))
    if normals is not None:
        pc.normals = o3d.utility.Vector3dVector(np.array(normals, np.float64))
    return pc


def _icp(source: o3d.geometry.PointCloud, target: o3d.geometry.PointCloud, init: Array,
         options: RegistrationOptions) -> Array:
    """Point-to-plane ICP, coarse to fine over ``options.schedule``."""
    method = o3d.pipelines.registration.TransformationEstimationPointToPlane()
    criteria = o3d.pipelines.registration.ICPConvergenceCriteria(
        relative_fitness=1e-7, relative_rmse=1e-7, max_iteration=options.iterations)
    t = init
    for distance in options.schedule:
        t = np.asarray(o3d.pipelines.registration.registration_icp(
            source, target, distance, t, method, criteria).transformation)
    return t


def _planar_part(t: Array) -> tuple[Array, float, float]:
    """(planar 4×4, tilt of its z axis (rad), |z shift| (m)) of a rigid transform."""
    tilt = math.acos(min(1.0, max(-1.0, float(t[2, 2]))))
    x, y, theta = planar_of(t)
    return planar_pose(x, y, theta), tilt, abs(float(t[2, 3]))


def _fit(points: Array, tree: cKDTree, model_normals: Array, t: Array, distance: float
         ) -> tuple[float, float, NDArray[np.bool_], NDArray[np.int64], Array]:
    """Fitness, inlier RMSE (point-to-plane), inlier mask, nearest model index and the
    moved points for ``t`` applied to ``points``."""
    moved = points @ t[:3, :3].T + t[:3, 3]
    d, j = tree.query(moved, distance_upper_bound=distance)
    inlier = np.isfinite(d)
    if not inlier.any():
        return 0.0, math.inf, inlier, j, moved
    jj = j[inlier]
    r = np.einsum("ij,ij->i", moved[inlier] - tree.data[jj], model_normals[jj])
    return float(inlier.mean()), float(np.sqrt(np.mean(r**2))), inlier, j, moved


def _thin(points: Array, spacing: float) -> NDArray[np.int64]:
    """Indices of one point per cubic cell of ``spacing`` m."""
    cells = np.floor(points / spacing).astype(np.int64)
    _, first = np.unique(cells, axis=0, return_index=True)
    return np.sort(first)


def _planar_covariance(moved: Array, normals: Array, rmse: float, centre: Array,
                       spacing: float) -> Array:
    """σ²·H⁻¹ of the point-to-plane normal equations in (θ about ``centre``, x, y), on
    points thinned to ``spacing`` so that their errors are about independent."""
    keep = _thin(moved, spacing)
    p, n = moved[keep] - centre, normals[keep]
    jac = np.column_stack([n[:, 1] * p[:, 0] - n[:, 0] * p[:, 1], n[:, 0], n[:, 1]])
    info = jac.T @ jac
    sigma2 = max(rmse, 1e-4) ** 2  # the depth noise floor keeps a perfect fit honest
    try:
        return sigma2 * np.linalg.inv(info)
    except np.linalg.LinAlgError:
        return np.full((3, 3), np.inf)


def _observed_normals(points: Array, radius: float) -> Array:
    """Unit normals (sign arbitrary) of the observed points from their neighbours (PCA)."""
    pc = _cloud(points)
    pc.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=radius, max_nn=30))
    return np.asarray(pc.normals)


def observability(points: Array, normals: Array, centre: Array, spacing: float) -> float:
    """How well the surface seen pins a planar pose: the smallest eigenvalue of the
    point-to-plane information in (θ·r, x, y) per point (r the RMS horizontal distance
    from ``centre``), on points thinned to ``spacing``: 0 when some planar motion slides the
    surface along itself (a flat face alone, a body of revolution), ≈ 0.1–0.3 for a box
    seen on three sides."""
    keep = _thin(points, spacing)
    p, n = points[keep] - centre, normals[keep]
    r = math.sqrt(max(float(np.mean(p[:, 0] ** 2 + p[:, 1] ** 2)), 1e-12))
    jac = np.column_stack([(n[:, 1] * p[:, 0] - n[:, 0] * p[:, 1]) / r, n[:, 0], n[:, 1]])
    return float(np.linalg.eigvalsh(jac.T @ jac / len(jac))[0])


def _as_points(cloud: OrientedCloud | ArrayLike, name: str) -> Array:
    pts = cloud.points if isinstance(cloud, OrientedCloud) else np.asarray(cloud, float)
    if pts.ndim != 2 or pts.shape[1] != 3 or not np.isfinite(pts).all():
        raise ValueError(f"{name} must be finite N×3 points, got shape {np.shape(pts)}")
    return pts


def register(observed: OrientedCloud | ArrayLike, model: OrientedCloud,
             options: RegistrationOptions | None = None,
             init: ArrayLike | None = None) -> Registration:
    """Fit the observed partial cloud (map as the robot believes it, m) to the ``model``
    (map, with outward normals); see the module docstring for the checks."""
    t0 = time.perf_counter()
    opt = options or RegistrationOptions()
    if not isinstance(model, OrientedCloud):
        raise ValueError("model must be an OrientedCloud with normals")
    pts = _as_points(observed, "observed cloud")
    start = np.eye(4) if init is None else np.asarray(init, dtype=np.float64)
    if start.shape != (4, 4) or not np.isfinite(start).all():
        raise ValueError("init must be a finite 4×4 transform")
    eye = np.eye(4)
    if len(pts):
        pts = pts[_thin(pts, opt.voxel_size)]
    centre = pts.mean(axis=0) if len(pts) else np.zeros(3)

    def refuse(reason: str, message: str, t: Array = eye, fitness: float = 0.0,
               rmse: float = math.inf, cov: Array | None = None) -> Registration:
        return Registration(False, reason, message, t, _planar_part(t)[0], fitness, rmse,
                            np.full((3, 3), np.inf) if cov is None else cov, centre, len(pts),
                            time.perf_counter() - t0)

    if len(pts) < opt.min_points:
        return refuse("too_few_points", f"{len(pts)} observed points after thinning to "
                      f"{opt.voxel_size * 1000:.0f} mm, need {opt.min_points}")
    source, target = _cloud(pts), _cloud(model.points, model.normals)
    tree = cKDTree(model.points)
    # the EKF's start, and the same with the centroids' horizontal offset removed (a
    # capture for base errors beyond the coarsest correspondence distance); the better fit
    moved_obs = pts @ start[:3, :3].T + start[:3, 3]
    shift = planar_pose(*(model.points.mean(axis=0) - moved_obs.mean(axis=0))[:2], 0.0)
    best = None
    for begin in (start, shift @ start):
        t_i = _icp(source, target, begin, opt)
        fit_i = _fit(pts, tree, model.normals, t_i, opt.fit_distance)
        if best is None or fit_i[0] > best[1][0] + 0.01:
            best = (t_i, fit_i)
    t, (fitness, rmse, inlier, j, moved) = best
    if fitness < opt.min_fitness:
        return refuse("low_fitness", f"only {fitness:.0%} of the observed points lie within "
                      f"{opt.fit_distance * 1000:.0f} mm of the model (need "
                      f"{opt.min_fitness:.0%})", t, fitness, rmse)
    if rmse > opt.max_rmse:
        return refuse("high_rmse", f"inlier RMSE {rmse * 1000:.2f} mm exceeds "
                      f"{opt.max_rmse * 1000:.2f} mm", t, fitness, rmse)
    planar, tilt, lift = _planar_part(t)
    if tilt > opt.max_tilt or lift > opt.max_lift:
        return refuse("not_planar", f"the fit tilts the object by {math.degrees(tilt):.1f}° "
                      f"and lifts it by {lift * 1000:.1f} mm: not a base error", t, fitness, rmse)
    moved_centre = t[:3, :3] @ centre + t[:3, 3]
    seen = moved[inlier]
    seen_normals = _observed_normals(seen, opt.normal_radius)
    weakest = observability(seen, seen_normals, moved_centre, opt.covariance_spacing)
    if weakest < opt.min_observability:
        return refuse("ambiguous", f"the surface seen does not pin the planar pose "
                      f"(observability {weakest:.4f} < {opt.min_observability}): a flat face "
                      f"seen alone, a half-seen object or a body of revolution", t, fitness, rmse)
    cov = _planar_covariance(seen, seen_normals, rmse, moved_centre, opt.covariance_spacing)
    sig = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    wide = sig[0] > opt.max_sigma_theta or max(sig[1:]) > opt.max_sigma_xy
    if not np.isfinite(sig).all() or wide:
        return refuse("ambiguous", f"the views do not pin the object's planar pose (1σ "
                      f"{math.degrees(sig[0]):.2f}°, {sig[1] * 1000:.1f} × {sig[2] * 1000:.1f} "
                      f"mm): a flat face seen alone or a body of revolution", t, fitness, rmse,
                      cov)
    rival = _rival(pts, source, target, tree, model.normals, t, fitness, centre, opt)
    if rival is not None:
        return refuse("ambiguous", rival, t, fitness, rmse, cov)
    return Registration(True, None, "ok", t, planar, fitness, rmse, cov, moved_centre,
                        len(pts), time.perf_counter() - t0)


def _rival(pts: Array, source: o3d.geometry.PointCloud, target: o3d.geometry.PointCloud,
           tree: cKDTree, normals: Array, best: Array, fitness: float, centre: Array,
           opt: RegistrationOptions) -> str | None:
    """A message when a start turned or shifted around the observed centre converges to a
    different pose that fits about as well (symmetry, half-seen object); else None."""
    starts = [planar_pose(0.0, 0.0, a) for a in opt.restart_angles]
    for s in opt.restart_shifts:
        starts += [planar_pose(dx, dy, 0.0) for dx, dy in ((s, 0), (-s, 0), (0, s), (0, -s))]
    about = planar_pose(centre[0], centre[1], 0.0)
    for move in starts:
        init = best @ about @ move @ np.linalg.inv(about)
        t = _icp(source, target, init, opt)
        f, r, *_ = _fit(pts, tree, normals, t, opt.fit_distance)
        if f < fitness - opt.fitness_margin or r > opt.max_rmse:
            continue
        rel = np.linalg.inv(best) @ t
        shift = float(np.linalg.norm(rel[:3, :3] @ centre + rel[:3, 3] - centre))
        angle = float(rotation_angle(rel))
        if shift > opt.distinct_position or angle > opt.distinct_angle:
            return (f"another start fits as well ({f:.0%} vs {fitness:.0%}) "
                    f"{shift * 1000:.1f} mm / {math.degrees(angle):.1f}° away: the views "
                    f"leave the pose ambiguous")
    return None


def corrected_base(registration: Registration, eta_estimated: ArrayLike) -> Array:
    """The base's pose (x, y, θ) in map that the fit implies: planar(η) = T · planar(η̂)."""
    eta = np.asarray(eta_estimated, dtype=np.float64).reshape(3)
    return planar_of(registration.planar @ planar_pose(*eta))


@dataclass(frozen=True, eq=False)
class Measurement:
    """The fit as a measurement of the base's pose.

    ``pose`` (x, y, θ in map) is the base pose the fit implies and ``covariance`` (3×3,
    map) its uncertainty: the fit's planar covariance propagated to it plus the model's
    own position covariance. The same as the EKF's landmark form
    (hardware.base.ekf.BasePoseEKF.update_landmark): the landmark ``landmark_in_map`` =
    ``pose``, seen at ``measured_in_base`` = (0, 0, 0) with ``R`` (base_link axes).
    """

    pose: Array
    covariance: Array

    @property
    def landmark_in_map(self) -> Array:
        return self.pose.copy()

    @property
    def measured_in_base(self) -> Array:
        return np.zeros(3)

    @property
    def R(self) -> Array:
        turn = np.eye(3)
        turn[:2, :2] = planar_pose(0, 0, self.pose[2])[:2, :2].T
        r = turn @ self.covariance @ turn.T
        return 0.5 * (r + r.T)


def ekf_measurement(registration: Registration, eta_estimated: ArrayLike,
                    model_covariance: ArrayLike | None = None) -> Measurement:
    """The fit as a base-pose measurement (see :class:`Measurement`); ``model_covariance``
    is 3×3 over the model's map x, y, z (its x, y block enters)."""
    if not registration.ok:
        raise ValueError(f"registration refused ({registration.reason}): "
                         f"{registration.message}")
    eta = np.asarray(eta_estimated, dtype=np.float64).reshape(3)
    mc = check_covariance(np.zeros((3, 3)) if model_covariance is None else model_covariance,
                          3, "model_covariance")
    est = planar_pose(*eta)
    c = registration.centre
    around = planar_pose(c[0], c[1], 0.0)

    def implied(delta: Array) -> Array:
        tweak = (planar_pose(delta[1], delta[2], 0.0) @ around @ planar_pose(0, 0, delta[0])
                 @ np.linalg.inv(around))
        return planar_of(tweak @ registration.planar @ est)

    pose = implied(np.zeros(3))
    jac = np.zeros((3, 3))
    for k in range(3):
        step = np.zeros(3)
        step[k] = 1e-6
        diff = implied(step) - implied(-step)
        diff[2] = (diff[2] + math.pi) % (2 * math.pi) - math.pi
        jac[:, k] = diff / 2e-6
    cov = jac @ registration.covariance @ jac.T
    cov[:2, :2] += mc[:2, :2]
    return Measurement(pose, 0.5 * (cov + cov.T))


def fuse_base_pose(mean: ArrayLike, covariance: ArrayLike, measurement: Measurement
                   ) -> tuple[Array, Array]:
    """Kalman update of the base's (x, y, θ) (map) by a direct pose measurement: linear,
    so exact in one step. The EKF's landmark update linearises at the prior instead, which
    with a 5 cm / 5° prior error alone moves the hand by up to ≈ 4 mm (docs/f3.md §3); the
    executive re-seeds its filter with this result (BasePoseEKF(mean, covariance, noise))."""
    x = np.asarray(mean, dtype=np.float64).reshape(3)
    p = check_covariance(covariance, 3, "prior covariance")
    y = measurement.pose - x
    y[2] = (y[2] + math.pi) % (2 * math.pi) - math.pi
    gain = p @ np.linalg.inv(p + measurement.covariance)
    post = x + gain @ y
    post[2] = (post[2] + math.pi) % (2 * math.pi) - math.pi
    i_k = np.eye(3) - gain
    cov = i_k @ p @ i_k.T + gain @ measurement.covariance @ gain.T
    return post, 0.5 * (cov + cov.T)


def depth_cloud(depths: list[NDArray[np.floating]], poses: ArrayLike, fx: float, fy: float,
                cx: float, cy: float, roi_centre: ArrayLike, roi_radius: float,
                table_height: float, above: float = 0.003) -> Array:
    """Partial cloud (N×3, map) from depth images (H×W, m along the optical axis, inf
    where nothing) taken from ``poses`` (V, 4, 4 world_from_camera, OpenCV axes): the
    points within ``roi_radius`` of ``roi_centre`` and ``above`` m over the table top.
    (The robot's own partial clouds come from stereo on its wrist views; rendered depth
    stands in for them in the simulation.)"""
    out = []
    centre = np.asarray(roi_centre, dtype=np.float64).reshape(3)
    for depth, pose in zip(depths, np.asarray(poses, dtype=np.float64), strict=True):
        v, u = np.nonzero(np.isfinite(depth))
        z = depth[v, u].astype(np.float64)
        cam = np.column_stack([(u - cx) / fx * z, (v - cy) / fy * z, z])
        world = cam @ pose[:3, :3].T + pose[:3, 3]
        keep = (np.linalg.norm(world - centre, axis=1) <= roi_radius)
        keep &= world[:, 2] > table_height + above
        out.append(world[keep])
    return np.concatenate(out) if out else np.zeros((0, 3))
