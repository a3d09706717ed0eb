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
    (rad, median angle to the true normal), ``points`` (count)."""

    median_error: float
    p90_error: float
    completeness: float
    normal_error: float
    points: int
    radius: float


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


def evaluate(cloud: OrientedCloud, surface: OrientedCloud, visible: NDArray[np.bool_],
             radius: float = 0.002) -> Evaluation:
    """Accuracy, completeness and normal error of ``cloud`` against ``surface``."""
    distance, index = surface_distance(cloud.points, surface)
    cosine = np.clip(np.einsum("ij,ij->i", cloud.normals, surface.normals[index]), -1, 1)
    target = surface.points[visible]
    covered = cKDTree(cloud.points).query(target, distance_upper_bound=radius)[0] <= radius
    return Evaluation(float(np.median(distance)), float(np.percentile(distance, 90)),
                      float(covered.mean()) if len(target) else 0.0,
                      float(np.median(np.arccos(cosine))), len(cloud), radius)
