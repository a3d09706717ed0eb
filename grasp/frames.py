"""Candidate frames (docs/method.md §3): closing axis from the contact normal, approach by angle.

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
    p1: Array, x: Array, z0: Array, y0: Array, angle: Array, width: Array,
    near: Array | None = None, offset: Array | None = None,
) -> NDArray[np.float64]:
    """4×4 grasp poses (docs/method.md §5): columns x, y, z, origin midway between the pads.

    Finger 1's pad face lies at ``near`` (≤ 0, m; default 0) along x from P1 and finger 2's
    ``width`` beyond it; the pad centres lie ``offset`` (m; default 0) along z from P1's
    line: origin = P1 + (near + width/2)·x + offset·z (docs/method.md).
    """
    c, s = np.cos(angle)[:, None], np.sin(angle)[:, None]
    z = c * z0 + s * y0
    y = c * y0 - s * z0
    mid = 0.5 * width if near is None else near + 0.5 * width
    origin = p1 + mid[:, None] * x
    if offset is not None:
        origin = origin + offset[:, None] * z
    poses = np.zeros((len(p1), 4, 4))
    poses[:, :3, 0] = x
    poses[:, :3, 1] = y
    poses[:, :3, 2] = z
    poses[:, :3, 3] = origin
    poses[:, 3, 3] = 1.0
    return poses
