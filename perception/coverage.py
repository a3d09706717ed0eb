"""How much of the object the model covers, estimated from the views alone (no ground truth).

For each view (a subset spread over the orbit), the model's points that face the camera
are drawn on a grid of small image cells; the object's outline in that view is the convex
hull of the model's projected points together with their feet on the table (the object
stands on it, so its body reaches down to the table: a model that lost its lower part
still has the full outline). Coverage is the filled share of the outline, the median over
the views. Optionally only *reliable* points fill cells (a point whose neighbourhood of
fused points is thin along its normal: stereo that agrees with itself), so that a noisy
cloud that blankets the object without lying on its surface does not read as covered.
Holes left by too little texture show as empty cells inside the outline; a concave outline
(a mug's handle, the table under an overhang) counts as empty, so the estimate errs low.
See docs/perception.md.

Conventions: world frame, poses world_from_camera with OpenCV axes (m), OpenCV pixels.
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

from perception.geometry import invert_pose


def _cells(points: NDArray[np.float64], pose: NDArray[np.float64], k: NDArray[np.float64],
           cell: int) -> tuple[NDArray[np.int32], NDArray[np.bool_]]:
    """Grid cell (column, row) of each point in the view and whether it is in front."""
    cam_from_world = invert_pose(pose)
    cam = points @ cam_from_world[:3, :3].T + cam_from_world[:3, 3]
    front = cam[:, 2] > 1e-6
    z = np.where(front, cam[:, 2], 1.0)
    uv = cam[:, :2] / z[:, None] * [k[0, 0], k[1, 1]] + k[:2, 2] + 0.5
    return np.floor(uv / cell).astype(np.int32), front


def view_coverage(points: NDArray[np.float64], normals: NDArray[np.float64],
                  pose: NDArray[np.float64], k: NDArray[np.float64], width: int, height: int,
                  cell: int = 3, close: bool = False,
                  feet: NDArray[np.float64] | None = None,
                  reliable: NDArray[np.bool_] | None = None) -> float | None:
    """Filled share (0…1) of the object's outline in one view (``feet``: extra points of
    the outline only; ``reliable``: which points may fill a cell, all when None; every
    point widens the outline); None when the object is not in it (fewer than 3 projected
    points)."""
    w, h = -(-width // cell), -(-height // cell)
    grid, front = _cells(points, pose, k, cell)
    outline_cells, outline_front = grid, front
    if feet is not None:
        foot_cells, foot_front = _cells(feet, pose, k, cell)
        outline_cells = np.concatenate([grid, foot_cells])
        outline_front = np.concatenate([front, foot_front])
    inside = (front & (grid[:, 0] >= 0) & (grid[:, 0] < w) & (grid[:, 1] >= 0)
              & (grid[:, 1] < h))
    if inside.sum() < 3:
        return None
    outline = np.zeros((h, w), np.uint8)
    hull = cv2.convexHull(np.clip(outline_cells[outline_front], -1, [w, h]).reshape(-1, 1, 2))
    cv2.fillConvexPoly(outline, hull, 1)
    facing = np.einsum("ij,ij->i", normals, pose[:3, 3] - points) > 0
    ok = inside & facing
    if reliable is not None:
        ok &= reliable
    filled = np.zeros((h, w), np.uint8)
    filled[grid[ok, 1], grid[ok, 0]] = 1
    if close:
        filled = cv2.morphologyEx(filled, cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8))
    area = int(outline.sum())
    return float((filled & outline).sum() / area) if area else None


def coverage(points: NDArray[np.float64], normals: NDArray[np.float64],
             poses: NDArray[np.float64], k: NDArray[np.float64], width: int, height: int,
             views: int = 12, cell: int = 3, close: bool = False,
             table: tuple[float, float, float, float] | None = None,
             reliable: NDArray[np.bool_] | None = None) -> float:
    """Median of :func:`view_coverage` over ``views`` of ``poses`` spread along the orbit
    (0 when the object is in none of them). ``table``: the support plane (a, b, c, d,
    unit normal up), whose feet of the points widen the outline (see the module).
    ``reliable``: the points that may fill a cell (e.g. those on a thin local surface,
    :func:`perception.fusion.surface_thickness`); all when None."""
    pick = np.unique(np.linspace(0, len(poses) - 1, min(views, len(poses))).round().astype(int))
    feet = None
    if table is not None and len(points):
        n = np.asarray(table[:3], dtype=np.float64)
        feet = points - np.outer(points @ n + table[3], n)
    shares = [view_coverage(points, normals, poses[i], k, width, height, cell, close, feet,
                            reliable) for i in pick]
    shares = [s for s in shares if s is not None]
    return float(np.median(shares)) if shares else 0.0
