"""Voting oriented points into surface voxels (docs/method.md §2.2).

The lattice is placed symmetrically about the points' bounding box (see
:func:`lattice_origin`), so that a symmetric object gives a symmetric voxel model: the
balance term F2 is sensitive to a half-voxel shift. Voxel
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


def lattice_origin(
    points: NDArray[np.float64], normals: NDArray[np.float64], size: float
) -> NDArray[np.float64]:
    """Corner of a lattice placed symmetrically about the points' (robust) bounding box.

    Along each axis the box's centre falls either on a voxel centre or on a voxel boundary,
    so a symmetric object gets a symmetric model either way. Of the two, the one is taken
    that keeps the faces across that axis (points whose normal is closest to it) furthest
    from voxel boundaries: a face that straddles a boundary would be split over two voxel
    layers, a one-voxel step that finger 1 would catch on.
    """
    lo, hi = np.percentile(points, [1.0, 99.0], axis=0)  # robust to a few stray points
    origin = 0.5 * (lo + hi) - 0.5 * size  # a voxel centred on the box's centre
    facing = np.argmax(np.abs(normals), axis=1)
    for axis in range(3):
        coord = points[facing == axis, axis]
        if coord.size == 0:
            continue
        phase = ((coord - origin[axis]) / size) % 1.0
        near_centred = np.count_nonzero(np.abs(phase - 0.5) > 0.25)
        near_shifted = np.count_nonzero(np.abs(((phase + 0.5) % 1.0) - 0.5) > 0.25)
        if near_shifted < near_centred:
            origin[axis] += 0.5 * size
    return origin


def vote_voxels(
    points: NDArray[np.float64], normals: NDArray[np.float64], size: float
) -> SurfaceVoxels:
    """Each voxel that receives points keeps the normalised mean of their normals."""
    origin = lattice_origin(points, normals, size)
    ijk = np.floor((points - origin) / size).astype(np.int64)
    keys, inverse, votes = _unique_rows(ijk)
    sums = np.column_stack(
        [np.bincount(inverse, weights=normals[:, c], minlength=len(keys)) for c in range(3)]
    )
    length = np.linalg.norm(sums, axis=1)
    keep = length > 1e-9
    keys, votes, unit = keys[keep], votes[keep], sums[keep] / length[keep, None]
    if len(keys) == 0:  # every voxel's normals cancelled out: no surface to speak of
        return SurfaceVoxels(size, origin, keys, unit)
    single = ~_double_layer(keys, unit, votes)
    return SurfaceVoxels(size, origin, keys[single], unit[single])


def _unique_rows(ijk: NDArray[np.int64]
                 ) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64]]:
    """``np.unique(ijk, axis=0, return_inverse=True, return_counts=True)`` (rows sorted
    lexicographically), through one integer key per row: a 1-D unique is much faster."""
    if len(ijk) == 0:
        return ijk.reshape(0, 3), np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    columns = np.ascontiguousarray(ijk.T)
    lo = columns.min(axis=1)
    dims = columns.max(axis=1) - lo + 1
    if float(np.prod(dims.astype(float))) >= 2.0**62:  # beyond one int64 key
        keys, inverse, votes = np.unique(ijk, axis=0, return_inverse=True, return_counts=True)
        return keys, inverse.reshape(-1), votes
    code = np.ravel_multi_index(tuple(columns - lo[:, None]), tuple(dims))
    unique, inverse, votes = np.unique(code, return_inverse=True, return_counts=True)
    keys = np.column_stack(np.unravel_index(unique, tuple(dims))) + lo
    return keys.astype(np.int64, copy=False), inverse.reshape(-1), votes


def _double_layer(ijk: NDArray[np.int64], normals: NDArray[np.float64],
                  votes: NDArray[np.int64]) -> NDArray[np.bool_]:
    """Voxels to drop where a thinned surface was split over two layers in one column: of
    a voxel and its neighbour one step inwards along its normal, with normals within 45°,
    the one with fewer votes goes (the inner one on a tie)."""
    step = np.rint(normals).astype(np.int64)
    lo = ijk.min(axis=0) - 1
    dims = ijk.max(axis=0) - lo + 2
    key = np.ravel_multi_index((ijk - lo).T, dims)  # sorted: ijk comes from np.unique
    inner = np.ravel_multi_index((ijk - step - lo).T, dims, mode="clip")
    pos = np.minimum(np.searchsorted(key, inner), len(key) - 1)
    alike = np.einsum("ij,ij->i", normals, normals[pos]) > np.cos(np.pi / 4)
    paired = (key[pos] == inner) & alike
    outer_idx, inner_idx = np.flatnonzero(paired), pos[paired]
    outer_loses = votes[outer_idx] < votes[inner_idx]
    drop = np.zeros(len(ijk), dtype=bool)
    drop[outer_idx[outer_loses]] = True
    drop[inner_idx[~outer_loses]] = True
    return drop
