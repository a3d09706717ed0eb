"""Scoring a reconstructed oriented cloud against a known surface (simulation ground truth).

Conventions: everything in the world frame, metres and radians in the values returned
(the benchmark prints millimetres and degrees). The true surface is a dense sample of
oriented points (e.g. ``sim_stubs.scene.Scene.object_surface``); distances are measured
to the tangent plane of the nearest true sample, so they do not depend on its density.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from grasp.cloud import OrientedCloud
from perception.geometry import CameraIntrinsics, invert_pose


@dataclass(frozen=True)
class Evaluation:
    """``median_error`` and ``p90_error`` (m, point to true surface), ``completeness``
    (fraction of the visible true surface within ``radius`` of a point), ``normal_error``
    (rad, median angle to the true normal), ``points`` (count); the wider measures:
    ``normal_p90`` (rad), ``normal_median_flat`` and ``normal_p90_flat`` (rad, only points
    whose true surface is smooth within ``edge_distance``: away from edges),
    ``completeness_wide`` (within ``wide_radius``), ``table_fraction`` (points farther than
    ``table_gap`` from the object and lower than ``table_height`` above the table: table
    left in the model)."""

    median_error: float
    p90_error: float
    completeness: float
    normal_error: float
    points: int
    radius: float
    normal_p90: float = float("nan")
    normal_median_flat: float = float("nan")
    normal_p90_flat: float = float("nan")
    completeness_wide: float = float("nan")
    wide_radius: float = 0.005
    table_fraction: float = float("nan")


def surface_distance(points: NDArray[np.float64], surface: OrientedCloud
                     ) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Distance (m) of each point to the true surface (tangent plane of the nearest true
    sample, capped below by nothing) and that sample's index."""
    _, index = cKDTree(surface.points).query(points)
    offset = points - surface.points[index]
    along = np.abs(np.einsum("ij,ij->i", offset, surface.normals[index]))
    across = np.linalg.norm(offset, axis=1)
    # the tangent plane is exact on smooth faces; far from the sample use the plain distance
    return np.where(across < 0.002, along, across), index


def visible_mask(surface: OrientedCloud, poses: NDArray[np.float64],
                 depths: list[NDArray[np.float32]], intrinsics: CameraIntrinsics,
                 tolerance: float = 0.001) -> NDArray[np.bool_]:
    """True for the true-surface samples that at least one camera sees (their depth agrees
    with the rendered depth map within ``tolerance``, m, and they face the camera)."""
    seen = np.zeros(len(surface), bool)
    k = intrinsics
    for pose, depth in zip(poses, depths, strict=True):
        cam_from_world = invert_pose(pose)
        cam = surface.points @ cam_from_world[:3, :3].T + cam_from_world[:3, 3]
        z = cam[:, 2]
        front = z > 1e-6
        u = np.round(k.fx * cam[:, 0] / np.where(front, z, 1) + k.cx).astype(int)
        v = np.round(k.fy * cam[:, 1] / np.where(front, z, 1) + k.cy).astype(int)
        inside = front & (u >= 0) & (u < k.width) & (v >= 0) & (v < k.height)
        facing = np.einsum("ij,ij->i", surface.normals, pose[:3, 3] - surface.points) > 0
        ok = inside & facing
        ok[ok] = np.abs(depth[v[ok], u[ok]] - z[ok]) < tolerance
        seen |= ok
    return seen


def smooth_mask(surface: OrientedCloud, distance: float = 0.004,
                max_turn: float = np.radians(30.0), sample: int = 60000, seed: int = 0
                ) -> NDArray[np.bool_]:
    """True for the true-surface samples farther than ``distance`` (m) from an edge: no
    sample within that distance has a normal turned by more than ``max_turn`` (rad)."""
    rng = np.random.default_rng(seed)
    pick = rng.choice(len(surface), min(sample, len(surface)), replace=False)
    pts, nrm = surface.points[pick], surface.normals[pick]
    tree = cKDTree(pts)
    edge = np.zeros(len(pts), bool)
    for i, near in enumerate(tree.query_ball_point(pts, distance, workers=2)):
        edge[i] = (nrm[near] @ nrm[i]).min() < np.cos(max_turn)
    _, nearest = tree.query(surface.points)
    return ~edge[nearest]


def evaluate(cloud: OrientedCloud, surface: OrientedCloud, visible: NDArray[np.bool_],
             radius: float = 0.002, *, smooth: NDArray[np.bool_] | None = None,
             table_z: float | None = 0.0, wide_radius: float = 0.005,
             table_gap: float = 0.002, table_height: float = 0.004) -> Evaluation:
    """Accuracy, completeness and normal error of ``cloud`` against ``surface`` (and the
    wider measures of :class:`Evaluation` when ``smooth`` and ``table_z`` are given)."""
    distance, index = surface_distance(cloud.points, surface)
    cosine = np.clip(np.einsum("ij,ij->i", cloud.normals, surface.normals[index]), -1, 1)
    angle = np.arccos(cosine)
    target = surface.points[visible]
    near = cKDTree(cloud.points).query(target, distance_upper_bound=max(radius, wide_radius))[0]
    flat = smooth[index] if smooth is not None else np.zeros(len(angle), bool)
    table = (np.mean((distance > table_gap) & (cloud.points[:, 2] - table_z < table_height))
             if table_z is not None else float("nan"))
    return Evaluation(float(np.median(distance)), float(np.percentile(distance, 90)),
                      float((near <= radius).mean()) if len(target) else 0.0,
                      float(np.median(angle)), len(cloud), radius,
                      float(np.percentile(angle, 90)),
                      float(np.median(angle[flat])) if flat.any() else float("nan"),
                      float(np.percentile(angle[flat], 90)) if flat.any() else float("nan"),
                      float((near <= wide_radius).mean()) if len(target) else 0.0,
                      wide_radius, float(table))
