"""Camera viewpoints for orbiting the wrist camera around a marked object position.

Conventions: world frame REP-103 (z up), metres, radians. Poses are ``world_from_camera``
4×4 with OpenCV camera axes (z forward, x right, y down); every camera looks at the target
with its image x axis horizontal. A ring is a circle of viewpoints at one elevation (angle
above the horizontal plane through the target) and one distance from the target.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from perception.geometry import InputError, look_at

ReachabilityFn = Callable[[NDArray[np.float64]], NDArray[np.bool_]]
"""An inverse-kinematics check: (N,4,4) camera poses → (N,) bools, true where reachable."""

MAX_NEIGHBOUR_ANGLE = np.radians(20.0)
"""Largest angle (rad), seen from the target, between a view and its nearest neighbour
that keeps structure from motion connected (docs/perception.md)."""


@dataclass(frozen=True)
class Ring:
    """One ring of views: ``elevation`` (rad above horizontal), ``distance`` (m) from the
    target, ``views`` per full turn (0: the fewest that keep ``MAX_NEIGHBOUR_ANGLE``),
    ``azimuth_offset`` (rad) of the first view from the world +x axis."""

    elevation: float
    distance: float
    views: int = 0
    azimuth_offset: float = 0.0

    def __post_init__(self) -> None:
        if not -np.pi / 2 < self.elevation < np.pi / 2:
            raise InputError(f"ring elevation must lie strictly within ±90°, got {self.elevation}")
        if not self.distance > 0:
            raise InputError(f"ring distance must be positive, got {self.distance}")
        if self.views < 0:
            raise InputError(f"ring views must be ≥ 0, got {self.views}")


def views_for_spacing(elevation: float, max_angle: float = MAX_NEIGHBOUR_ANGLE) -> int:
    """Fewest views on a ring at ``elevation`` whose neighbours are ≤ ``max_angle`` apart."""
    c = np.cos(elevation) ** 2
    cos_step = (np.cos(max_angle) - (1 - c)) / c
    step = np.arccos(np.clip(cos_step, -1.0, 1.0))
    return max(3, int(np.ceil(2 * np.pi / step - 1e-9)))


def orbit_poses(target: ArrayLike, rings: Sequence[Ring],
                reachable: ReachabilityFn | None = None) -> NDArray[np.float64]:
    """Camera poses ((N,4,4) world_from_camera) on ``rings`` around ``target`` (m, world).

    Rings are returned in order, each starting at its azimuth offset and turning
    counter-clockwise about +z. With ``reachable`` the poses it rejects are dropped
    (the result may then break the spacing rule: check with :func:`neighbour_angles`).
    """
    centre = np.asarray(target, dtype=np.float64)
    if centre.shape != (3,) or not np.isfinite(centre).all():
        raise InputError(f"orbit target must be a finite 3-vector, got {centre}")
    if not rings:
        raise InputError("an orbit needs at least one ring")
    eyes = []
    for ring in rings:
        n = ring.views or views_for_spacing(ring.elevation)
        azimuth = ring.azimuth_offset + 2 * np.pi * np.arange(n) / n
        direction = np.stack([np.cos(ring.elevation) * np.cos(azimuth),
                              np.cos(ring.elevation) * np.sin(azimuth),
                              np.full(n, np.sin(ring.elevation))], 1)
        eyes.append(centre + ring.distance * direction)
    poses = look_at(np.concatenate(eyes), centre)
    if reachable is not None:
        keep = np.asarray(reachable(poses), dtype=bool)
        if keep.shape != (len(poses),):
            raise InputError(f"reachability check returned shape {keep.shape}, "
                             f"expected ({len(poses)},)")
        poses = poses[keep]
    return poses


def neighbour_angles(poses: NDArray[np.float64], target: ArrayLike) -> NDArray[np.float64]:
    """For each pose, the angle (rad, seen from ``target``) to its nearest other view."""
    directions = poses[:, :3, 3] - np.asarray(target, dtype=np.float64)
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    cosines = np.clip(directions @ directions.T, -1.0, 1.0)
    np.fill_diagonal(cosines, -2.0)
    return np.arccos(np.clip(cosines.max(axis=1), -1.0, 1.0))


def default_rings(distance: float = 0.30, rings: int = 2, views: int = 0) -> list[Ring]:
    """The orbit the robot flies by default: ``rings`` elevations 18° apart centred on 35°
    (so that a view's neighbour on the next ring, at the same azimuth, is within 20°),
    ``views`` per ring (0: just enough for 20° spacing within the ring)."""
    if rings < 1:
        raise InputError(f"need at least one ring, got {rings}")
    elevations = np.radians(35.0 + 18.0 * (np.arange(rings) - (rings - 1) / 2))
    if elevations.max() >= np.radians(85.0) or elevations.min() <= np.radians(-85.0):
        raise InputError(f"{rings} rings 18° apart do not fit between the poles")
    return [Ring(float(e), distance, views or views_for_spacing(float(e))) for e in elevations]
