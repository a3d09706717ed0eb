"""Candidate frames (METHOD.md §3): closing axis from the contact normal, approach by angle.

For a surface voxel P1 with outward normal n, finger 1's pad closes along x = −n. The
approach axis z turns in the pad plane (⊥ x) by the rotation angle θ about n, from θ = 0 at
gravity projected onto the pad plane (the hand comes from above); when n is parallel to
gravity, θ = 0 is the cloud's +x projected (its +y if x is parallel too). With the
reference axes (z0, y0 = z0 × x):

    z(θ) = cos θ · z0 + sin θ · y0,    y(θ) = z(θ) × x = cos θ · y0 − sin θ · z0.

So a point at offset q from P1 has, in the candidate frame, z-coordinate
a·cos θ + b·sin θ and y-coordinate b·cos θ − a·sin θ, with a = q·z0, b = q·y0.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

_PARALLEL = 1e-6


def reference_axes(x: Array, gravity: Array) -> tuple[Array, Array]:
    """(z0, y0) for closing axes ``x`` (N×3 unit): the θ = 0 approach and its y axis."""
    z0 = gravity - (x @ gravity)[:, None] * x
    for fallback in (np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])):
        weak = np.linalg.norm(z0, axis=1) < _PARALLEL
        if not weak.any():
            break
        z0[weak] = fallback - (x[weak] @ fallback)[:, None] * x[weak]
    z0 /= np.linalg.norm(z0, axis=1, keepdims=True)
    return z0, np.cross(z0, x)


def grasp_poses(
    p1: Array, x: Array, z0: Array, y0: Array, angle: Array, width: Array
) -> NDArray[np.float64]:
    """4×4 grasp poses (METHOD.md §5): origin P1 + width/2 · x, columns x, y, z, origin."""
    c, s = np.cos(angle)[:, None], np.sin(angle)[:, None]
    z = c * z0 + s * y0
    y = c * y0 - s * z0
    poses = np.zeros((len(p1), 4, 4))
    poses[:, :3, 0] = x
    poses[:, :3, 1] = y
    poses[:, :3, 2] = z
    poses[:, :3, 3] = p1 + 0.5 * width[:, None] * x
    poses[:, 3, 3] = 1.0
    return poses
