"""Far outlier clusters: points that do not belong to the object (docs/method.md, "Input").

A stray cluster metres away from the object would make the voxel grid span both, and the
memory of carving grow with that box instead of with the object. The points are binned in
coarse cells (``cell`` m); occupied cells that touch (26-neighbourhood) form clusters; the
largest cluster is the object, and so is any cluster with at least a fifth of its points or
within ``FAR`` of its bounding box.
The rest are dropped and named in a note. Sparse throughout: cost and memory grow with the
number of points, not with the distances between them.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from grasp.cloud import MIN_POINTS, OrientedCloud, bounds

CELL = 0.02
"""Coarse cell edge (m): gaps narrower than this do not split an object."""
FAR = 0.25
"""A cluster this far (m) from the object's bounding box is not part of it: beyond any
object that fits in the hand (docs/method.md §0)."""


def drop_far_clusters(cloud: OrientedCloud, cell: float = CELL
                      ) -> tuple[OrientedCloud, str | None]:
    """The cloud without its far clusters, and a note saying what was dropped (or None)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    lo, hi = bounds(cloud.points)
    if float((hi - lo).max()) <= FAR:
        return cloud, None  # every cluster lies within FAR of every other: nothing is far
    keys = np.floor(cloud.points / cell).astype(np.int64)
    base = keys.min(axis=0)
    extent = keys.max(axis=0) - base + 1
    if np.prod(extent.astype(float)) < 2.0**62:  # one integer per cell: a 1-D sort
        flat, of_point = np.unique(np.ravel_multi_index((keys - base).T, extent),
                                   return_inverse=True)
        cells = np.stack(np.unravel_index(flat, extent), axis=1) + base
    else:
        cells, of_point = np.unique(keys, axis=0, return_inverse=True)
    of_point = of_point.reshape(-1)
    if len(cells) == 1:
        return cloud, None
    lo = cells.min(axis=0) - 1
    span = cells.max(axis=0) - lo + 2
    if np.prod(span.astype(float)) < 2.0**62:
        code = np.ravel_multi_index((cells - lo).T, span)
    else:  # astronomically far apart: every cell its own cluster
        return _keep(cloud, of_point, len(cells))
    rows, cols = [], []
    for offset in np.stack(np.meshgrid(*[[-1, 0, 1]] * 3, indexing="ij"), -1).reshape(-1, 3):
        if not offset.any():
            continue
        neighbour = np.ravel_multi_index((cells - lo + offset).T, span)
        pos = np.minimum(np.searchsorted(code, neighbour), len(code) - 1)
        hit = code[pos] == neighbour
        rows.append(np.flatnonzero(hit))
        cols.append(pos[hit])
    r, c = np.concatenate(rows), np.concatenate(cols)
    graph = coo_matrix((np.ones(len(r)), (r, c)), shape=(len(cells), len(cells)))
    count, label = connected_components(graph, directed=False)
    if count == 1:
        return cloud, None
    return _keep(cloud, label[of_point], count)


def _keep(cloud: OrientedCloud, label: NDArray[np.int64], count: int
          ) -> tuple[OrientedCloud, str | None]:
    sizes = np.bincount(label, minlength=count)
    main = label == int(np.argmax(sizes))
    lo, hi = bounds(cloud.points[main])
    gap = np.linalg.norm(np.maximum(0.0, np.maximum(lo - cloud.points, cloud.points - hi)),
                         axis=1)
    nearest = np.full(count, np.inf)
    np.minimum.at(nearest, label, gap)
    keep_label = (nearest <= FAR) | (sizes >= 0.2 * sizes.max())
    keep = keep_label[label]
    dropped = int((~keep).sum())
    if dropped == 0 or keep.sum() < MIN_POINTS:
        return cloud, None
    centre = np.median(cloud.points[keep], axis=0)
    distance = float(np.median(np.linalg.norm(cloud.points[~keep] - centre, axis=1)))
    note = (f"dropped {dropped} of {len(cloud)} points in {int((~keep_label).sum())} far "
            f"cluster(s) (median {distance:.3g} m from the object)")
    return cloud.cropped(keep), note
