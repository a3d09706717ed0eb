"""Thinning the reconstructed shell to one layer (docs/method.md §2.1).

Multi-view reconstruction gives a surface about 10 mm thick. The paper replaces the points
inside a thin cylinder along each point's normal by their median, greedily. This is the
vectorised equivalent that §2.1 allows: points are grouped by the coordinate axis closest to
their normal (six directions); within a direction, by the square cell (edge
``diameter``) that they project to in the plane across it; and within a cell, into
segments along the axis wherever consecutive points are more than ``half_length`` apart
(so that two walls facing the same way, such as the near and far side of a mug, stay
apart). Each group becomes one oriented point: the median along the axis, the mean across
it, and the normalised mean normal. A group with far fewer points than is typical (under a
quarter of the median, or a single point where cells typically hold four or more) is a
fragment pushed off an edge by noise and is dropped: its median would be a stray voxel
outside the surface. One sort, no Python loop over points.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray


def thin_shell(
    points: NDArray[np.float64],
    normals: NDArray[np.float64],
    diameter: float,
    half_length: float,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """One oriented point per (direction, cell, segment) group; positions in metres.

    ``normals`` must be unit vectors. Groups whose normals cancel out (a mean of almost
    zero length: no consistent orientation) and sparse fragments are dropped.
    """
    axis = np.argmax(np.abs(normals), axis=1)
    sign = np.take_along_axis(normals, axis[:, None], axis=1)[:, 0] < 0
    direction = axis * 2 + sign  # 0..5
    # The two coordinates across the axis, and the one along it.
    px, py, pz = np.ascontiguousarray(points.T)
    cell_a = np.floor(np.where(axis == 0, py, px) / diameter).astype(np.int64)
    cell_b = np.floor(np.where(axis == 2, py, pz) / diameter).astype(np.int64)
    along = np.where(axis == 0, px, np.where(axis == 1, py, pz))

    cell_a -= cell_a.min()
    cell_b -= cell_b.min()
    span = int(max(cell_a.max(), cell_b.max())) + 1
    cell = (direction * span + cell_a) * span + cell_b  # one key: direction, then the cell
    order = _cell_then_along(cell, along)
    key, al = cell[order], along[order]
    new_cell = np.ones(len(order), dtype=bool)
    new_cell[1:] = key[1:] != key[:-1]
    new_group = new_cell.copy()
    new_group[1:] |= (al[1:] - al[:-1]) > half_length
    starts = np.flatnonzero(new_group)
    counts = np.diff(np.append(starts, len(order)))

    lo = starts + (counts - 1) // 2
    hi = starts + counts // 2
    median_along = 0.5 * (al[lo] + al[hi])

    p_sorted = points[order]
    n_sorted = normals[order]
    mean_pos = np.add.reduceat(p_sorted, starts, axis=0) / counts[:, None]
    normal_sum = np.add.reduceat(n_sorted, starts, axis=0)
    group_axis = axis[order][starts]
    mean_pos[np.arange(len(starts)), group_axis] = median_along

    length = np.linalg.norm(normal_sum, axis=1)
    typical = float(np.median(counts))
    support = max(2.0, 0.25 * typical) if typical >= 4 else 1.0  # sparse clouds: keep all
    keep = (length > 1e-6 * counts) & (counts >= support)
    return mean_pos[keep], normal_sum[keep] / length[keep, None]


def _cell_then_along(cell: NDArray[np.int64], along: NDArray[np.float64]) -> NDArray[np.int64]:
    """``np.lexsort((along, cell))``: by cell, then along, ties in input order; as one sort
    of integer keys (cell, rank of along, index), a few times faster than two stable
    sorts."""
    n = len(cell)
    _, rank = np.unique(along, return_inverse=True)
    levels = int(rank.max()) + 1 if n else 1
    if n == 0 or float(cell.max() + 1) * levels * n >= 2.0**62:
        return np.lexsort((along, cell))
    return np.argsort((cell * levels + rank.reshape(-1)) * n + np.arange(n))
