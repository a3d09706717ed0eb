"""Pixel ↔ map geometry for the tablet (pure functions).

Conventions: the camera follows OpenCV (x right, y down, z forward; pixel centres at integer
coordinates); ``map_from_camera`` is the 4×4 pose of the camera in the REP-105 ``map``
frame (m); the table top is the horizontal plane z = ``table_z`` in ``map``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike


@dataclass(frozen=True)
class Pinhole:
    """OpenCV pinhole intrinsics (pixels)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float


class NotOnTable(ValueError):
    """The tapped pixel's ray does not meet the table plane in front of the camera."""


def pixel_ray(cam: Pinhole, u: float, v: float) -> np.ndarray:
    """Unit ray through pixel (u, v) in the camera frame."""
    if not (0.0 <= u <= cam.width - 1 and 0.0 <= v <= cam.height - 1):
        raise NotOnTable(f"pixel ({u:.1f}, {v:.1f}) is outside the {cam.width}×{cam.height} image")
    d = np.array([(u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy, 1.0])
    return d / np.linalg.norm(d)


def pixel_to_table(cam: Pinhole, map_from_camera: ArrayLike, u: float, v: float,
                   table_z: float) -> np.ndarray:
    """The point of the table plane (map frame, m) seen at pixel (u, v)."""
    T = np.asarray(map_from_camera, dtype=float).reshape(4, 4)
    if not np.all(np.isfinite(T)):
        raise ValueError("camera pose has non-finite entries")
    d = T[:3, :3] @ pixel_ray(cam, u, v)
    o = T[:3, 3]
    if d[2] > -1e-6:
        raise NotOnTable("the tapped ray does not point down at the table")
    t = (table_z - o[2]) / d[2]
    if t <= 0:
        raise NotOnTable("the table plane is behind the camera")
    return o + t * d
