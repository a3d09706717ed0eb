"""Clean-up of a dense scene cloud into the planner's object model (Open3D).

Conventions: world frame REP-103 (z up), metres; normals point out of the object. The
region of interest is a ball of radius R (m) around the marked object position; the
table is the dominant plane through the lower part of that ball.
Steps: crop to the ball → find the table plane (RANSAC) and keep what lies above it →
thin to a voxel grid (normals averaged) → drop statistical outliers → keep the cluster
nearest the marked position (DBSCAN) → :class:`grasp.cloud.OrientedCloud`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import open3d as o3d
from numpy.typing import ArrayLike, NDArray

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
    """``voxel`` (m, output spacing), ``table_distance`` (m, RANSAC inlier band; points
    closer than ``table_margin`` above the plane are dropped too), ``max_table_tilt`` (rad
    from the up axis for a plane to count as the table), ``outlier_neighbours`` and
    ``outlier_std`` (statistical outlier removal; points with fewer than 6 neighbours
    within 3 voxels go too), ``cluster_eps`` (m, DBSCAN radius),
    ``up`` (world up)."""

    voxel: float = 0.0015
    table_distance: float = 0.0015
    table_margin: float = 0.002
    max_table_tilt: float = np.radians(25.0)
    outlier_neighbours: int = 20
    outlier_std: float = 2.5
    cluster_eps: float = 0.006
    up: tuple[float, float, float] = (0.0, 0.0, 1.0)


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


def find_table(points: NDArray[np.float64], normals: NDArray[np.float64],
               options: CleanupOptions = CleanupOptions(), seed: int = 0
               ) -> tuple[float, float, float, float] | None:
    """The table: the lowest near-horizontal plane (RANSAC over the points whose normals
    point up) with almost nothing below it; normal pointing up. None when there is none."""
    up = np.asarray(options.up, dtype=np.float64)
    facing_up = normals @ up >= np.cos(options.max_table_tilt)
    candidates = points[facing_up]
    o3d.utility.random.seed(seed)
    best: tuple[float, NDArray[np.float64]] | None = None
    for _ in range(4):
        if len(candidates) < 50:
            break
        pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(candidates))
        plane, inliers = pc.segment_plane(options.table_distance, 3, 300)
        plane = np.asarray(plane) / np.linalg.norm(plane[:3])
        if plane[:3] @ up < 0:
            plane = -plane
        if len(inliers) < 50:
            break
        below = points @ plane[:3] + plane[3] < -3 * options.table_distance
        height = -plane[3] / max(float(plane[:3] @ up), 1e-9)
        if (plane[:3] @ up >= np.cos(options.max_table_tilt) and below.mean() < 0.2
                and (best is None or height < best[0])):
            best = (height, plane)
        candidates = np.delete(candidates, inliers, axis=0)
    if best is None:
        return None
    plane = best[1]
    near = np.abs(points @ plane[:3] + plane[3]) < options.table_distance
    near &= facing_up
    centre = points[near].mean(axis=0)
    normal = np.linalg.svd(points[near] - centre, full_matrices=False)[2][2]
    normal = normal if normal @ up > 0 else -normal
    return (float(normal[0]), float(normal[1]), float(normal[2]), float(-normal @ centre))


def clean_cloud(points: ArrayLike, normals: ArrayLike, roi: Roi | None = None,
                options: CleanupOptions = CleanupOptions()) -> CleanupResult:
    """The object's oriented cloud from a dense scene cloud (N×3 points, N×3 normals).

    Without ``roi`` the whole cloud is used and the object is the largest cluster.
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
    table = find_table(pts, nrm, options)
    if table is not None:
        height = pts @ np.asarray(table[:3]) + table[3]
        above = height > options.table_margin
        pts, nrm = pts[above], nrm[above]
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
    return CleanupResult(OrientedCloud(pts, nrm), table, counts)
