"""A neighbourhood index over voxel centres: which voxels lie near a line (docs/method.md).

The surface voxels sit on one lattice of edge v. Their integer lattice coordinates are
interleaved into Morton keys and sorted, so that the voxels of every cube of 2^ℓ voxels
(ℓ = 1, 2, …) are one contiguous run of the sorted order: an implicit octree whose
nodes at each level are the distinct keys shifted by 3ℓ bits, each with the bounding
sphere of its voxel centres, and whose children are a contiguous run of the level below.

:meth:`LatticeIndex.near_lines` answers "the voxels within r of the line through p along
x" for many lines at once, by walking the octree top-down with the (line, node) pairs
whose sphere may reach the cylinder: the cost is the pairs visited (the nodes along each
line, then the voxels of the leaf cubes near it), not lines × voxels. Pure numpy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]
_BITS = 21  # per axis: 3 × 21 bits fit an int64 key
LEAF_LEVEL = 1
"""Leaf cubes of 2 × 2 × 2 voxels: their sphere test culls well, and few enough pairs."""


def _spread(v: NDArray[np.int64]) -> NDArray[np.int64]:
    """Bits b of v (< 2^21) moved to bit 3b."""
    v = v & 0x1FFFFF
    v = (v | (v << 32)) & 0x1F00000000FFFF
    v = (v | (v << 16)) & 0x1F0000FF0000FF
    v = (v | (v << 8)) & 0x100F00F00F00F00F
    v = (v | (v << 4)) & 0x10C30C30C30C30C3
    v = (v | (v << 2)) & 0x1249249249249249
    return v


def morton(ijk: NDArray[np.int64]) -> NDArray[np.int64]:
    """Morton keys of non-negative lattice coordinates (N×3, each < 2^21)."""
    return (_spread(ijk[:, 0]) << 2) | (_spread(ijk[:, 1]) << 1) | _spread(ijk[:, 2])


@dataclass(frozen=True, eq=False)
class _Level:
    start: NDArray[np.int64]  # first position of each node in the sorted order
    count: NDArray[np.int64]  # voxels in each node
    centre: Array  # centre of the node's voxel centres' bounding box (m)
    radius: Array  # half the diagonal of that box (m)
    child_start: NDArray[np.int64] | None  # first child node in the level below
    child_count: NDArray[np.int64] | None


@dataclass(frozen=True, eq=False)
class LatticeIndex:
    """The octree of :mod:`grasp.lattice` over ``centres`` (N×3, m, on a lattice of edge
    ``voxel``); ``order``: voxel indices in Morton order."""

    centres: Array
    order: NDArray[np.int64]
    levels: tuple[_Level, ...]
    keys: NDArray[np.int64]
    """Each voxel's Morton key (in ``centres``' order): sorting by it keeps neighbours
    together."""
    """levels[0] is the leaf level (:data:`LEAF_LEVEL`), levels[-1] the top."""

    @staticmethod
    def build(centres: Array, voxel: float) -> LatticeIndex:
        centres = np.asarray(centres, dtype=np.float64)
        n = len(centres)
        if n == 0:
            empty = np.zeros(0, dtype=np.int64)
            level = _Level(empty, empty, np.zeros((0, 3)), np.zeros(0), None, None)
            return LatticeIndex(centres, empty, (level,), empty)
        ijk = np.rint((centres - centres.min(axis=0)) / voxel).astype(np.int64)
        if ijk.max() >= 1 << _BITS:
            raise ValueError("lattice too large for the index")
        keys = morton(ijk)
        order = np.argsort(keys, kind="stable")
        key = keys[order]
        sorted_centres = centres[order]
        levels: list[_Level] = []
        below: NDArray[np.int64] | None = None
        shift = LEAF_LEVEL
        while True:
            node = key >> (3 * shift)
            start = np.flatnonzero(np.r_[True, node[1:] != node[:-1]])
            count = np.diff(np.r_[start, n])
            lo = np.minimum.reduceat(sorted_centres, start, axis=0)
            hi = np.maximum.reduceat(sorted_centres, start, axis=0)
            child_start = child_count = None
            if below is not None:
                child_start = np.searchsorted(below, start)
                child_count = np.searchsorted(below, start + count) - child_start
            levels.append(_Level(start, count, 0.5 * (lo + hi),
                                 0.5 * np.linalg.norm(hi - lo, axis=1), child_start,
                                 child_count))
            if len(start) <= 8 or shift >= _BITS:
                break
            below = start
            shift += 1
        return LatticeIndex(centres, order, tuple(levels), keys)

    def near_lines(self, point: Array, axis: Array, radius: Array, level: int = 0
                   ) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
        """(line, node) pairs: the nodes of ``levels[level]`` whose bounding sphere comes
        within ``radius[l]`` (m) of the line through ``point[l]`` along the unit
        ``axis[l]`` (L×3), found top-down (a node is visited only when its parent
        passed). Sorted by line. Every voxel within the radius of a line is in one of
        its nodes (:meth:`voxels` lists them); the caller applies the exact test."""
        level = min(level, len(self.levels) - 1)
        top = self.levels[-1]
        lines = len(point)
        line = np.repeat(np.arange(lines, dtype=np.int64), len(top.start))
        node = np.tile(np.arange(len(top.start), dtype=np.int64), lines)
        for depth in range(len(self.levels) - 1, level - 1, -1):
            here = self.levels[depth]
            q = here.centre[node] - point[line]
            along = np.einsum("ik,ik->i", q, axis[line])
            reach = radius[line] + here.radius[node] + 1e-9
            keep = np.einsum("ik,ik->i", q, q) - along * along <= reach * reach
            line, node = line[keep], node[keep]
            if depth > level:
                line, node = _expand(line, here.child_start[node], here.child_count[node])
        return line, node

    def voxels(self, nodes: NDArray[np.int64], level: int = 0) -> NDArray[np.int64]:
        """The voxels (indices into ``centres``) of the given nodes of ``levels[level]``."""
        here = self.levels[min(level, len(self.levels) - 1)]
        _, position = _expand(nodes, here.start[nodes], here.count[nodes])
        return self.order[position]


def _expand(owner: NDArray[np.int64], first: NDArray[np.int64], count: NDArray[np.int64]
            ) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Each (owner, first, count) as ``count`` pairs (owner, first + k), in order."""
    total = int(count.sum())
    offset = np.repeat(np.cumsum(count) - count, count)
    return np.repeat(owner, count), np.repeat(first, count) + np.arange(total) - offset
