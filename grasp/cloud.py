"""The oriented point cloud: the object model that perception hands to the planner.

Conventions
-----------
- ``points``: N×3 positions in metres, in the cloud's own frame (REP-103 axes; gravity is
  −z unless the caller says otherwise).
- ``normals``: N×3 unit vectors pointing *out of* the object (docs/method.md §1).

A cloud that reaches the planner is always valid: finite, matching shapes, normals of
non-zero length (stored normalised) and at least ``min_points`` points. Every violation
raises :class:`CloudError` whose message names the problem, so that a bad model from
perception never turns into a silent wrong grasp.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

MIN_POINTS = 10
"""Fewest oriented points that can describe an object at all (a few voxels' worth)."""

_ZERO_NORMAL = 1e-9


def bounds(points: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(lo, hi): the per-axis minimum and maximum of N×3 ``points``. Reduced over a
    transposed copy: numpy's axis-0 reduction of a narrow C-ordered array is ~40× slower."""
    columns = np.ascontiguousarray(np.asarray(points).T)
    return columns.min(axis=1), columns.max(axis=1)


class CloudError(ValueError):
    """An oriented cloud (or the file holding one) is malformed; the message says how."""


def _as_n3(name: str, values: ArrayLike) -> NDArray[np.float64]:
    try:
        array = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise CloudError(f"{name} are not numeric: {exc}") from None
    if array.ndim != 2 or array.shape[1] != 3:
        raise CloudError(f"{name} must be an N×3 array, got shape {array.shape}")
    return array


@dataclass(frozen=True, eq=False)
class OrientedCloud:
    """Validated oriented points (m) with outward unit normals, in the cloud frame.

    The arrays are read-only copies: a cloud is a value and cannot change under the
    planner's feet.
    """

    points: NDArray[np.float64]
    normals: NDArray[np.float64]

    def __post_init__(self) -> None:
        points = _as_n3("points", self.points)
        normals = _as_n3("normals", self.normals)
        if points.shape[0] != normals.shape[0]:
            raise CloudError(
                f"points and normals differ in count: {points.shape[0]} vs {normals.shape[0]}"
            )
        n = points.shape[0]
        if n < MIN_POINTS:
            raise CloudError(f"too few points: {n} (at least {MIN_POINTS} needed)")
        bad = ~np.isfinite(points).all(axis=1)
        if bad.any():
            raise CloudError(
                f"points contain NaN or infinite values ({int(bad.sum())} of {n}, "
                f"first at index {int(np.argmax(bad))})"
            )
        bad = ~np.isfinite(normals).all(axis=1)
        if bad.any():
            raise CloudError(
                f"normals contain NaN or infinite values ({int(bad.sum())} of {n}, "
                f"first at index {int(np.argmax(bad))})"
            )
        length = np.linalg.norm(normals, axis=1)
        zero = length < _ZERO_NORMAL
        if zero.any():
            raise CloudError(
                f"normals of zero length ({int(zero.sum())} of {n}, "
                f"first at index {int(np.argmax(zero))})"
            )
        points = points.copy()
        normals = normals / length[:, None]
        points.setflags(write=False)
        normals.setflags(write=False)
        object.__setattr__(self, "points", points)
        object.__setattr__(self, "normals", normals)

    def __len__(self) -> int:
        return int(self.points.shape[0])

    def transformed(self, transform: ArrayLike) -> OrientedCloud:
        """This cloud expressed in another frame: ``transform`` is new_from_this (4×4)."""
        t = np.asarray(transform, dtype=np.float64)
        if t.shape != (4, 4) or not np.isfinite(t).all():
            raise CloudError(f"transform must be a finite 4×4 matrix, got shape {t.shape}")
        r = t[:3, :3]
        return OrientedCloud(self.points @ r.T + t[:3, 3], self.normals @ r.T)

    def cropped(self, mask: ArrayLike) -> OrientedCloud:
        """The points where ``mask`` (N booleans) is true."""
        keep = np.asarray(mask, dtype=bool)
        if keep.shape != (len(self),):
            raise CloudError(f"mask must have {len(self)} booleans, got shape {keep.shape}")
        return OrientedCloud(self.points[keep], self.normals[keep])
