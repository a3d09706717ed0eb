"""Clean-up of a dense scene cloud into the planner's object model (Open3D).

Conventions: world frame REP-103 (z up), metres; normals point out of the object. The
region of interest is a ball of radius R (m) around the marked object position. The
table is the support plane the arm knows when it is given (refined on the points near it,
kept as given when they disagree), else the lowest dominant near-horizontal plane in the
ball. See docs/perception.md.
Steps: crop to the ball → the table plane (given, or RANSAC refitted on its inliers) and
keep what lies clearly above it (a margin of several σ of the table's spread) →
thin to a voxel grid (normals averaged) → drop statistical outliers → keep the cluster
nearest the marked position (DBSCAN) → :class:`grasp.cloud.OrientedCloud`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import open3d as o3d
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from grasp.cloud import MIN_POINTS, OrientedCloud
from perception.geometry import InputError


@dataclass(frozen=True)
class Roi:
    """The marked object position ``centre`` (m, world) and a radius (m) that holds it."""

    centre: tuple[float, float, float]
    radius: float

    def __post_init__(self) -> None:
        if len(self.centre) != 3 or not np.isfinite(self.centre).all():
            raise InputError(f"ROI centre must be three finite numbers, got {self.centre}")
        if not (np.isfinite(self.radius) and self.radius > 0):
            raise InputError(f"ROI radius must be positive, got {self.radius}")


@dataclass(frozen=True)
class CleanupOptions:
    """``voxel`` (m, output spacing), ``table_distance`` (m, RANSAC inlier band, widened
    to 3 σ of the table's spread when the plane is refitted; points closer to the plane
    than ``table_margin`` or ``table_sigmas`` × σ, whichever is more, are dropped too),
    ``max_table_tilt`` (rad
    from the up axis for a plane to count as the table), ``min_table_share`` (fewest
    inliers of the table plane, as a fraction of the largest plane's), ``outlier_neighbours`` and
    ``outlier_std`` (statistical outlier removal; points with fewer than 6 neighbours
    within 3 voxels go too), ``cluster_eps`` (m, DBSCAN radius),
    ``up`` (world up), ``prior_band`` (m, points this close to a given table plane refine
    it), ``prior_tilt`` (rad, largest turn of the refined plane from the given one),
    ``skirt_height`` (m), ``skirt_up`` and ``skirt_reach`` (m): points lower than that
    above the table whose normals point up by more than ``skirt_up`` (cosine) and that
    have a wall of the object rising within ``skirt_reach`` beside them are table, not
    object (the sliver stereo leaves where a face meets the table; an object's own surface
    that low faces sideways or down, or lies inside it, like a bowl's bottom)."""

    voxel: float = 0.0015
    table_distance: float = 0.0015
    table_margin: float = 0.002
    table_sigmas: float = 4.0
    min_table_share: float = 0.05
    max_table_tilt: float = np.radians(25.0)
    outlier_neighbours: int = 20
    outlier_std: float = 2.5
    cluster_eps: float = 0.006
    up: tuple[float, float, float] = (0.0, 0.0, 1.0)
    prior_band: float = 0.004
    prior_tilt: float = np.radians(3.0)
    skirt_height: float = 0.005
    skirt_up: float = 0.5
    skirt_reach: float = 0.004


@dataclass(frozen=True, eq=False)
class CleanupResult:
    """The object model and what clean-up found: the table plane (a, b, c, d with
    a·x + b·y + c·z + d = 0, unit normal pointing up; None if no table was found) and the
    point counts after each step."""

    cloud: OrientedCloud
    table: tuple[float, float, float, float] | None
    counts: dict[str, int]


class CleanupError(RuntimeError):
    """Nothing of an object is left after clean-up (the message says after which step)."""


def _as_o3d(points: NDArray[np.float64], normals: NDArray[np.float64]) -> o3d.geometry.PointCloud:
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    pc.normals = o3d.utility.Vector3dVector(normals)
    return pc


def _plane_through(points: NDArray[np.float64], up: NDArray[np.float64]
                   ) -> NDArray[np.float64]:
    """Least-squares plane (a, b, c, d), unit normal towards ``up``."""
    centre = points.mean(axis=0)
    normal = np.linalg.svd(points - centre, full_matrices=False)[2][2]
    normal = normal if normal @ up > 0 else -normal
    return np.append(normal, -normal @ centre)


def _ransac_plane(points: NDArray[np.float64], up: NDArray[np.float64], options: CleanupOptions,
                  rng: np.random.Generator, trials: int = 300, scored: int = 20000
                  ) -> NDArray[np.float64] | None:
    """The near-horizontal plane through three of ``points`` that most of a random subset
    (``scored`` points) lies within ``options.table_distance`` of; None if none is."""
    tri = points[rng.integers(0, len(points), (trials, 3))]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    length = np.linalg.norm(normal, axis=1)
    ok = length > 1e-12
    normal = normal[ok] / length[ok, None]
    normal *= np.where(normal @ up < 0, -1.0, 1.0)[:, None]
    level = normal @ up >= np.cos(options.max_table_tilt)
    if not level.any():
        return None
    normal, offset = normal[level], -np.einsum("ij,ij->i", normal[level], tri[ok][level, 0])
    subset = points[rng.choice(len(points), min(len(points), scored), replace=False)]
    support = (np.abs(subset @ normal.T + offset) < options.table_distance).sum(axis=0)
    best = int(np.argmax(support))
    return np.append(normal[best], offset[best])


def _refine_plane(points: NDArray[np.float64], plane: NDArray[np.float64],
                  up: NDArray[np.float64], band: float, rounds: int = 5
                  ) -> tuple[NDArray[np.float64], float, NDArray[np.bool_]]:
    """Refit ``plane`` on its inliers until they settle; the inlier band grows to 3 σ of
    the residual (σ from the median absolute residual), so that a noisy, thick surface
    is taken whole and the plane lies in its middle, not at one face of it. Returns the
    plane, σ (m) and the inlier mask."""
    inliers = np.abs(points @ plane[:3] + plane[3]) < band
    sigma = band / 3
    for _ in range(rounds):
        if inliers.sum() < 3:
            break
        plane = _plane_through(points[inliers], up)
        residual = np.abs(points @ plane[:3] + plane[3])
        sigma = 1.4826 * float(np.median(residual[inliers]))
        wider = residual < max(band, 3 * sigma)
        if np.array_equal(wider, inliers):
            break
        inliers = wider
    return plane, sigma, inliers


@dataclass(frozen=True)
class Table:
    """The table plane (a, b, c, d with a·x + b·y + c·z + d = 0, unit normal pointing
    up) and ``sigma`` (m), the spread of its points about it."""

    plane: tuple[float, float, float, float]
    sigma: float


def fit_table(points: NDArray[np.float64], normals: NDArray[np.float64],
              options: CleanupOptions = CleanupOptions(), seed: int = 0) -> Table | None:
    """The table: the lowest near-horizontal plane (RANSAC over the points whose normals
    point up, each plane refitted on its inliers) with almost nothing below it. None when
    there is none. Deterministic for a given ``seed``."""
    up = np.asarray(options.up, dtype=np.float64)
    candidates = points[normals @ up >= np.cos(options.max_table_tilt)]
    rng = np.random.default_rng(seed)
    found: list[tuple[float, NDArray[np.float64], float, int, bool]] = []
    for _ in range(4):
        if len(candidates) < 50:
            break
        plane = _ransac_plane(candidates, up, options, rng)
        if plane is None:
            break
        plane, sigma, inliers = _refine_plane(candidates, plane, up, options.table_distance)
        if inliers.sum() < 50:
            break
        below = points @ plane[:3] + plane[3] < -max(3 * options.table_distance, 4 * sigma)
        height = -plane[3] / max(float(plane[:3] @ up), 1e-9)
        level = bool(plane[:3] @ up >= np.cos(options.max_table_tilt) and below.mean() < 0.2)
        found.append((height, plane, sigma, int(inliers.sum()), level))
        candidates = candidates[~inliers]
    # a table holds a fair share of the up-facing points: a thin layer under a plane (the
    # tail of a noisy table's points) is not a table of its own
    most = max((f[3] for f in found), default=0)
    tables = [f for f in found if f[4] and f[3] >= options.min_table_share * most]
    if not tables:
        return None
    best = min(tables, key=lambda f: f[0])
    a, b, c, d = (float(v) for v in best[1])
    return Table((a, b, c, d), best[2])


def refine_table(points: NDArray[np.float64], normals: NDArray[np.float64],
                 prior: tuple[float, float, float, float],
                 options: CleanupOptions = CleanupOptions()) -> Table:
    """The given support plane (a, b, c, d; normal up) refined on the up-facing points
    within ``options.prior_band`` of it; the given plane itself (with σ from those points)
    when there are too few of them or the refit turns or moves too far."""
    up = np.asarray(options.up, dtype=np.float64)
    plane = np.asarray(prior, dtype=np.float64)
    norm = np.linalg.norm(plane[:3])
    if not np.isfinite(plane).all() or norm < 1e-9:
        raise InputError(f"table plane must be four finite numbers with a normal, got {prior}")
    plane = plane / norm
    plane = plane if plane[:3] @ up > 0 else -plane
    residual = points @ plane[:3] + plane[3]
    near = (np.abs(residual) < options.prior_band) & (
        normals @ plane[:3] >= np.cos(options.max_table_tilt))
    if near.sum() < 50:
        return Table(tuple(float(v) for v in plane), options.table_distance / 3)
    refined, sigma, inliers = _refine_plane(points[near], plane, up, options.table_distance)
    turned = np.arccos(np.clip(refined[:3] @ plane[:3], -1, 1)) > options.prior_tilt
    moved = abs(refined[3] - plane[3]) > options.prior_band
    if inliers.sum() < 50 or turned or moved:
        spread = 1.4826 * float(np.median(np.abs(residual[near])))
        return Table(tuple(float(v) for v in plane), spread)
    return Table(tuple(float(v) for v in refined), sigma)


def find_table(points: NDArray[np.float64], normals: NDArray[np.float64],
               options: CleanupOptions = CleanupOptions(), seed: int = 0
               ) -> tuple[float, float, float, float] | None:
    """The plane of :func:`fit_table` (a, b, c, d; normal up), or None."""
    table = fit_table(points, normals, options, seed)
    return None if table is None else table.plane


def _skirt(points: NDArray[np.float64], normals: NDArray[np.float64],
           height: NDArray[np.float64], up: NDArray[np.float64], options: CleanupOptions
           ) -> NDArray[np.bool_]:
    """The table's sliver beside the object's walls (see :class:`CleanupOptions`)."""
    low = (height < options.skirt_height) & (normals @ up > options.skirt_up)
    wall = height >= options.skirt_height
    if not low.any() or not wall.any():
        return np.zeros(len(points), bool)
    flat = points - np.outer(height, up)  # feet on the table plane
    near = cKDTree(flat[wall]).query(flat[low], distance_upper_bound=options.skirt_reach)[0]
    skirt = np.zeros(len(points), bool)
    skirt[np.nonzero(low)[0]] = np.isfinite(near)
    return skirt


def clean_cloud(points: ArrayLike, normals: ArrayLike, roi: Roi | None = None,
                options: CleanupOptions = CleanupOptions(),
                table: tuple[float, float, float, float] | None = None) -> CleanupResult:
    """The object's oriented cloud from a dense scene cloud (N×3 points, N×3 normals).

    Without ``roi`` the whole cloud is used and the object is the largest cluster.
    ``table``: the support plane known from the arm (a, b, c, d, world frame), if any.
    Raises :class:`CleanupError` when nothing of an object is left.
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    nrm = np.asarray(normals, dtype=np.float64).reshape(-1, 3)
    finite = np.isfinite(pts).all(1) & np.isfinite(nrm).all(1)
    pts, nrm = pts[finite], nrm[finite]
    counts = {"input": len(pts)}
    if roi is not None:
        inside = np.linalg.norm(pts - np.asarray(roi.centre), axis=1) <= roi.radius
        pts, nrm = pts[inside], nrm[inside]
    counts["roi"] = len(pts)
    if len(pts) < MIN_POINTS:
        raise CleanupError(f"only {len(pts)} points inside the region of interest")
    table = (fit_table(pts, nrm, options) if table is None
             else refine_table(pts, nrm, table, options))
    if table is not None:
        height = pts @ np.asarray(table.plane[:3]) + table.plane[3]
        above = height > max(options.table_margin, options.table_sigmas * table.sigma)
        skirt = _skirt(pts, nrm, height, np.asarray(table.plane[:3]), options)
        pts, nrm = pts[above & ~skirt], nrm[above & ~skirt]
    counts["above_table"] = len(pts)
    if len(pts) < MIN_POINTS:
        raise CleanupError("nothing is left above the table")
    pc = _as_o3d(pts, nrm).voxel_down_sample(options.voxel)
    counts["voxels"] = len(pc.points)
    pc, _ = pc.remove_statistical_outlier(options.outlier_neighbours, options.outlier_std)
    pc, _ = pc.remove_radius_outlier(6, 3 * options.voxel)  # isolated points near the surface
    counts["inliers"] = len(pc.points)
    if len(pc.points) < MIN_POINTS:
        raise CleanupError("nothing is left after outlier removal")
    labels = np.asarray(pc.cluster_dbscan(options.cluster_eps, min_points=5))
    pts, nrm = np.asarray(pc.points), np.asarray(pc.normals)
    if (labels >= 0).any():
        ids = np.unique(labels[labels >= 0])
        if roi is not None:
            centre = np.asarray(roi.centre)
            dist = [np.linalg.norm(pts[labels == i] - centre, axis=1).min() for i in ids]
            sizes = np.array([np.sum(labels == i) for i in ids])
            # nearest cluster to the mark among the big ones (≥ 10 % of the largest)
            big = sizes >= 0.1 * sizes.max()
            chosen = ids[big][int(np.argmin(np.asarray(dist)[big]))]
        else:
            chosen = ids[int(np.argmax([np.sum(labels == i) for i in ids]))]
        keep = labels == chosen
        pts, nrm = pts[keep], nrm[keep]
    counts["cluster"] = len(pts)
    if len(pts) < MIN_POINTS:
        raise CleanupError("no cluster of object points is left")
    return CleanupResult(OrientedCloud(pts, nrm), None if table is None else table.plane,
                         counts)
