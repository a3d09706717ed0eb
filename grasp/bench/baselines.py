"""The two baselines the physics benchmark runs beside the planner, on the same clouds.

Both take the robot's oriented cloud (metres, the table z = ``table``, gravity −z) and the
hand, and return one grasp (4×4 grasp frame of docs/method.md and the width) or None:

- :func:`random_antipodal`: a random contact point and a random approach ⊥ its normal
  from the upper half-space; the pads close on the points between them, which must face
  them within the opposition angle on both sides (an antipodal pair no wider than the
  opening); the first sample whose hand stays above the table and clear of the cloud's
  other points wins;
- :func:`top_down_centroid`: straight down over the cloud's centroid, closing across its
  narrowest horizontal direction, as deep as the table and the object's top allow.

With an arm (a reach term) the approach is taken in the arm's plane and must be reachable.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from grasp.cloud import OrientedCloud
from grasp.collision import below_table, hand_collides
from grasp.config import PlannerConfig
from grasp.reach import ReachTerm

Array = NDArray[np.float64]
COLLISION_CELL = 0.003
NOISE_TRIM = 2.0
"""Percent of the pads' points ignored at either end of the width (the cloud's noise)."""
DEPTHS = (0.0, 0.010, 0.020)
"""How far (m) the random sampler may draw the pads back along the approach from the
contact, nearest first, to keep the fingertips above the table."""


def _thin(points: Array, cell: float) -> Array:
    keys = np.floor(points / cell).astype(np.int64)
    _, first = np.unique(keys, axis=0, return_index=True)
    return points[np.sort(first)]


def _frame(origin: Array, x: Array, z: Array) -> Array:
    pose = np.eye(4)
    pose[:3, 0], pose[:3, 2], pose[:3, 1] = x, z, np.cross(z, x)
    pose[:3, 3] = origin
    return pose


def _feasible(pose: Array, width: float, obstacles: Array, table: float | None,
              config: PlannerConfig, reach: ReachTerm | None) -> bool:
    poses, widths = pose[None], np.array([width])
    if table is not None and below_table(poses, widths, table, config)[0]:
        return False
    if hand_collides(poses, widths, obstacles, config)[0]:
        return False
    return reach is None or bool(np.isfinite(reach.evaluate(poses))[0])


def _approach_in_plane(x: Array, origin: Array, reach: ReachTerm | None,
                       rng: np.random.Generator) -> Array | None:
    """A random unit approach ⊥ x from above; in the arm's plane when it has one."""
    plane = reach.constraint if reach is not None else None
    if plane is not None:
        normal, defined = plane.normals(origin[None])
        if defined[0]:
            z = np.cross(x, normal[0])
            if np.linalg.norm(z) > 1e-6:
                z /= np.linalg.norm(z)
                return z if z[2] <= 0 else -z
    for _ in range(8):
        v = rng.normal(size=3)
        v -= (v @ x) * x
        if np.linalg.norm(v) < 1e-6:
            continue
        v /= np.linalg.norm(v)
        return v if v[2] <= 0 else -v
    return None


def _in_arm_plane(x: Array, z: Array, origin: Array, reach: ReachTerm | None) -> Array:
    """``z`` turned about x into the arm's plane through the final grasp origin (the pads
    moved the origin off the plane through the contact); unchanged without an arm."""
    plane = reach.constraint if reach is not None else None
    if plane is None:
        return z
    normal, defined = plane.normals(origin[None])
    turned = np.cross(x, normal[0])
    if not defined[0] or np.linalg.norm(turned) < 1e-6:
        return z
    turned /= np.linalg.norm(turned)
    return turned if turned @ z >= 0 else -turned


def random_antipodal(cloud: OrientedCloud, config: PlannerConfig, *, table: float | None,
                     rng: np.random.Generator, reach: ReachTerm | None = None,
                     tries: int = 400) -> tuple[Array, float] | None:
    """The first feasible random antipodal grasp (see the module docstring), or None.

    A sample: a random point's normal gives the closing axis x = −n; a random approach z
    ⊥ x; the pads (centred on the point's line, or drawn back along the approach by up to
    ``DEPTHS`` when that keeps the fingertips out of the table) close on the points in
    their rectangle, so the width is the extent of those points along x, trimmed by
    ``NOISE_TRIM`` % at either end against the cloud's noise; both sides' points (within
    the contact threshold of either extreme) must face their pad within the opposition
    angle. The points the pads squeeze are their contacts, not obstacles: the collision
    test (no margin) runs on the others.
    """
    hand = config.hand
    points, normals = cloud.points, cloud.normals
    obstacles = _thin(points, COLLISION_CELL)
    check = replace(config, collision_margin=0.0, contact_threshold=0.001)
    cos_opp = math.cos(config.opposition_angle)
    delta = config.contact_threshold
    for i in rng.integers(len(points), size=tries):
        x = -normals[i]
        z = _approach_in_plane(x, points[i], reach, rng)
        if z is None:
            continue
        y = np.cross(z, x)
        for depth in DEPTHS:
            centre = points[i] - depth * z
            found = _squeeze(points, normals, centre, x, y, z, hand, delta, cos_opp)
            if found is None:
                continue
            lo, hi = found
            width = hi - lo
            origin = centre + 0.5 * (lo + hi) * x
            pose = _frame(origin, x, _in_arm_plane(x, z, origin, reach))
            rel = obstacles - centre
            pads = ((np.abs(rel @ y) <= 0.5 * hand.pad_width)
                    & (np.abs(rel @ z) <= 0.5 * hand.pad_length))
            if table is not None and below_table(pose[None], np.array([width]), table,
                                                 check)[0]:
                continue  # deeper: the fingertips come out of the table
            if _feasible(pose, width, obstacles[~pads], table, check, reach):
                return pose, width
            break
    return None


def _squeeze(points: Array, normals: Array, centre: Array, x: Array, y: Array, z: Array,
             hand, delta: float, cos_opp: float) -> tuple[float, float] | None:
    """(lo, hi) along x of the points between pads centred at ``centre``, or None."""
    offset = points - centre
    foot = (np.abs(offset @ y) <= 0.5 * hand.pad_width) & (np.abs(offset @ z)
                                                           <= 0.5 * hand.pad_length)
    d = offset[foot] @ x
    if d.size < 10:
        return None
    lo, hi = (float(v) for v in np.percentile(d, [NOISE_TRIM, 100.0 - NOISE_TRIM]))
    if hi - lo > hand.max_opening or hi - lo <= 2 * delta:
        return None
    near, far = d <= lo + delta, d >= hi - delta
    n1, n2 = normals[foot][near].sum(axis=0), normals[foot][far].sum(axis=0)
    if (-n1 @ x < cos_opp * np.linalg.norm(n1)) or (n2 @ x < cos_opp * np.linalg.norm(n2)):
        return None
    return lo, hi


def top_down_centroid(cloud: OrientedCloud, config: PlannerConfig, *, table: float | None,
                      reach: ReachTerm | None = None) -> tuple[Array, float] | None:
    """Straight down over the centroid, closing across the narrowest horizontal extent."""
    hand = config.hand
    p = cloud.points
    centre = p.mean(axis=0)
    xy = p[:, :2] - centre[:2]
    _, vectors = np.linalg.eigh(xy.T @ xy)
    x = np.array([*vectors[:, 0], 0.0])  # the smaller eigenvalue: the narrow direction
    z = np.array([0.0, 0.0, -1.0])
    top = float(np.percentile(p[:, 2], 99.5))
    floor = table if table is not None else float(p[:, 2].min())
    height = max(floor + 0.5 * hand.pad_length + 0.002, top - 0.5 * hand.pad_length + 0.002)
    y = np.cross(z, x)
    across = (p[:, :2] - centre[:2]) @ y[:2]
    slab = np.abs(across) <= 0.5 * hand.pad_width
    if not slab.any():
        return None
    along = (p[slab, :2] - centre[:2]) @ x[:2]
    lo, hi = float(along.min()), float(along.max())
    width = hi - lo
    if width > hand.max_opening:
        return None
    origin = np.array([centre[0], centre[1], height]) + 0.5 * (lo + hi) * x
    pose = _frame(origin, x, z)
    if reach is not None and not np.isfinite(reach.evaluate(pose[None]))[0]:
        return None
    return pose, width
