"""Voting oriented points into surface voxels (METHOD.md §2.2).

The lattice is centred on the points' bounding box with an odd number of voxels along each
axis, so that a symmetric object gives a symmetric voxel model with a voxel column through
its middle (the balance term F2 is sensitive to a half-voxel shift). Voxel
(i, j, k) spans ``origin + [i, i+1) · size`` and stands for its centre.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True, eq=False)
class SurfaceVoxels:
    """Occupied surface voxels of edge ``size`` (m) with one unit normal each."""

    size: float
    origin: NDArray[np.float64]
    """Corner of voxel (0, 0, 0) in the cloud frame (m)."""
    ijk: NDArray[np.int64]
    """V×3 integer indices, sorted lexicographically (deterministic order)."""
    normals: NDArray[np.float64]

    @property
    def centres(self) -> NDArray[np.float64]:
        return self.origin + (self.ijk + 0.5) * self.size


def lattice_origin(points: NDArray[np.float64], size: float) -> NDArray[np.float64]:
    """Corner of the lattice whose voxels cover ``points`` symmetrically."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    cells = np.maximum(1, np.ceil((hi - lo) / size - 1e-9))
    cells += 1 - cells % 2  # odd: a voxel sits at the centre of a symmetric object
    return 0.5 * (lo + hi) - 0.5 * cells * size


def vote_voxels(
    points: NDArray[np.float64], normals: NDArray[np.float64], size: float
) -> SurfaceVoxels:
    """Each voxel that receives points keeps the normalised mean of their normals."""
    origin = lattice_origin(points, size)
    ijk = np.floor((points - origin) / size).astype(np.int64)
    ijk = np.maximum(ijk, 0)
    keys, inverse = np.unique(ijk, axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    sums = np.column_stack(
        [np.bincount(inverse, weights=normals[:, c], minlength=len(keys)) for c in range(3)]
    )
    length = np.linalg.norm(sums, axis=1)
    keep = length > 1e-9
    return SurfaceVoxels(size, origin, keys[keep], sums[keep] / length[keep, None])
