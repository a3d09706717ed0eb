"""Completing the side of an object that no view saw, by extruding its top's outline.

Why: a 5-DOF arm beside a table sees an object from its own half of the table only (the
far side is out of reach, and views from stances across the table carry the base's
odometry drift that cannot always be fitted away), so the model has no far face and
every antipodal grasp lacks its second contact ("no far side"). The views from above
do see the top's far edge. Assumed here — an assumption of this project, not of the
seed paper — is that below an edge of the top whose side nobody saw, the object's wall
runs straight down to the table: true for boxes, cylinders, tins, blocks and most
containers; wrong for an object wider at its foot (the fingers then meet the wall
earlier, which the force-limited close tolerates) or overhung by its top.

Frames and units: the model's frame (map), metres; ``up`` is the table's normal (+z).
Pure numpy/scipy over arrays.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import ndimage
from scipy.spatial import cKDTree

Array = NDArray[np.float64]


@dataclass(frozen=True)
class CompletionOptions:
    """``cell``: m, the grid of the top's outline; ``top_cos``: how near vertical a normal
    must be to count as the top (cos); ``side_cos``: how near horizontal one must be to
    count as a seen side (|cos| below); ``seen_radius``: m, a side point this near an
    outline cell (horizontally) means that part of the side was seen; ``min_height``: m
    above the table a top must stand; ``min_top``: fewest top points; ``spacing``: m
    between the added wall points; ``foot``: m above the table the added wall stops (the
    table cut of the models)."""

    cell: float = 0.003
    top_cos: float = 0.85
    side_cos: float = 0.5
    seen_radius: float = 0.008
    min_height: float = 0.01
    min_top: int = 50
    spacing: float = 0.003
    foot: float = 0.004


@dataclass(frozen=True, eq=False)
class Completion:
    """The completed cloud (``points``, ``normals``) and how many of its points were
    added (``added``: they are the last ones)."""

    points: Array
    normals: Array
    added: int


def _oriented(points: ArrayLike, normals: ArrayLike) -> tuple[Array, Array]:
    """The cloud as float arrays, checked: (N, 3) points and normals of the same shape."""
    p = np.asarray(points, dtype=np.float64)
    n = np.asarray(normals, dtype=np.float64)
    if p.ndim != 2 or p.shape[1:] != (3,) or n.shape != p.shape:
        raise ValueError("points and normals must be (N, 3) arrays of the same shape")
    return p, n


def complete_by_extrusion(points: ArrayLike, normals: ArrayLike, table_z: float,
                          options: CompletionOptions | None = None) -> Completion:
    """The oriented cloud with walls added straight down from the edges of its top whose
    side no point shows (module docstring). ``table_z``: the table top's height (m)."""
    opt = options or CompletionOptions()
    p, n = _oriented(points, normals)
    none = Completion(p, n, 0)
    top = (n[:, 2] > opt.top_cos) & (p[:, 2] > table_z + opt.min_height)
    if top.sum() < opt.min_top:
        return none
    tp = p[top]
    lo = tp[:, :2].min(axis=0) - 3 * opt.cell
    ij = np.floor((tp[:, :2] - lo) / opt.cell).astype(np.int64)
    shape = tuple(ij.max(axis=0) + 4)
    occupied = np.zeros(shape, bool)
    occupied[ij[:, 0], ij[:, 1]] = True
    height = np.full(shape, -np.inf)
    np.maximum.at(height, (ij[:, 0], ij[:, 1]), tp[:, 2])
    solid = ndimage.binary_fill_holes(ndimage.binary_closing(occupied, iterations=2))
    # the top's height over its whole outline: the nearest occupied cell's
    _, (ni, nj) = ndimage.distance_transform_edt(~occupied, return_indices=True)
    height = height[ni, nj]
    edge = solid & ~ndimage.binary_erosion(solid)
    ei, ej = np.nonzero(edge)
    if not len(ei):
        return none
    # outward: away from the solid, along the gradient of its smoothed indicator
    smooth = ndimage.gaussian_filter(solid.astype(np.float64), 1.5)
    gi, gj = np.gradient(smooth)
    out = -np.column_stack([gi[ei, ej], gj[ei, ej]])
    norm = np.linalg.norm(out, axis=1)
    ok = norm > 1e-9
    ei, ej, out = ei[ok], ej[ok], out[ok] / norm[ok, None]
    xy = lo + (np.column_stack([ei, ej]) + 0.5) * opt.cell
    # parts of the outline below which a side was seen need nothing
    side = np.abs(n[:, 2]) < opt.side_cos
    if side.any():
        tree = cKDTree(p[side][:, :2])
        seen = np.array([len(r) > 0 for r in tree.query_ball_point(xy, opt.seen_radius)],
                        dtype=bool) if len(xy) else np.zeros(0, bool)
        keep = ~seen
        ei, ej, out, xy = ei[keep], ej[keep], out[keep], xy[keep]
    if not len(xy):
        return none
    tops = height[ei, ej]
    bottom = table_z + opt.foot
    counts = np.maximum(np.floor((tops - bottom) / opt.spacing).astype(np.int64) + 1, 0)
    if not counts.sum():
        return none
    rows = np.repeat(np.arange(len(xy)), counts)
    k = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
    wall = np.column_stack([xy[rows], bottom + k * opt.spacing])
    wall_n = np.column_stack([out[rows], np.zeros(len(rows))])
    return Completion(np.vstack([p, wall]), np.vstack([n, wall_n]), len(wall))


@dataclass(frozen=True)
class RevolutionOptions:
    """``side_cos``: how near horizontal a normal must be to count as a side (|cos|
    below); ``foot``: m above the table the side points start and the added wall stops;
    ``min_side``: fewest side points; ``max_rms``: m, how near a vertical cylinder the
    side points must lie; ``radius``: (least, most) m of the cylinder; ``min_arc``: rad,
    the least arc about the axis the side points must span (a flat face fits a huge
    circle, a narrow strip any); ``bin``: rad, the arc of one completion column;
    ``spacing``: m between the added points along the height; ``top_share``: the side
    points' height quantile the wall rises to."""

    side_cos: float = 0.5
    foot: float = 0.004
    min_side: int = 100
    max_rms: float = 0.002
    radius: tuple[float, float] = (0.008, 0.045)
    min_arc: float = np.radians(100.0)
    bin: float = np.radians(5.0)
    spacing: float = 0.003
    top_share: float = 0.97


def complete_by_revolution(points: ArrayLike, normals: ArrayLike, table_z: float,
                           options: RevolutionOptions | None = None) -> Completion:
    """The oriented cloud with a cylinder's unseen arc added, when the seen sides are a
    vertical cylinder's: for a tall can or bottle whose top no view from beside the table
    saw, `complete_by_extrusion` has no outline to extrude. The axis is where the side
    points' normals meet (least squares in the table's plane), the radius their median
    distance from it; accepted only when the points lie within `max_rms` of that
    cylinder, face away from its axis and span `min_arc` about it — an assumption of this
    project (a body of revolution) made only where the data look like one. Columns of
    `bin` rad with no seen point get a wall from the table to the sides' height."""
    opt = options or RevolutionOptions()
    p, n = _oriented(points, normals)
    none = Completion(p, n, 0)
    side = (np.abs(n[:, 2]) < opt.side_cos) & (p[:, 2] > table_z + opt.foot)
    if side.sum() < opt.min_side:
        return none
    sp, sn = p[side, :2], n[side, :2]
    sn = sn / np.maximum(np.linalg.norm(sn, axis=1, keepdims=True), 1e-12)
    # the point c nearest every normal line p + t·n: (I − n nᵀ)(c − p) = 0 summed
    proj = np.eye(2)[None] - sn[:, :, None] * sn[:, None, :]
    a = proj.sum(axis=0)
    if np.linalg.cond(a) > 1e6:
        return none
    centre = np.linalg.solve(a, np.einsum("nij,nj->i", proj, sp))
    offset = sp - centre
    dist = np.linalg.norm(offset, axis=1)
    radius = float(np.median(dist))
    if not opt.radius[0] <= radius <= opt.radius[1]:
        return none
    if float(np.sqrt(np.mean((dist - radius) ** 2))) > opt.max_rms:
        return none
    if np.mean(np.einsum("ni,ni->n", offset, sn) > 0) < 0.9:  # normals point outward
        return none
    angle = np.arctan2(offset[:, 1], offset[:, 0])
    bins = int(round(2 * np.pi / opt.bin))
    seen = np.zeros(bins, bool)
    seen[np.floor((angle + np.pi) / (2 * np.pi) * bins).astype(np.int64) % bins] = True
    if seen.sum() * (2 * np.pi / bins) < opt.min_arc or seen.all():
        return none
    free = np.flatnonzero(~seen)
    theta = -np.pi + (free + 0.5) * (2 * np.pi / bins)
    top = float(np.quantile(p[side, 2], opt.top_share))
    heights = np.arange(table_z + opt.foot, top + 1e-9, opt.spacing)
    if not len(heights):
        return none
    tt, zz = np.meshgrid(theta, heights, indexing="ij")
    radial = np.column_stack([np.cos(tt.ravel()), np.sin(tt.ravel())])
    wall = np.column_stack([centre + radius * radial, zz.ravel()])
    wall_n = np.column_stack([radial, np.zeros(len(radial))])
    return Completion(np.vstack([p, wall]), np.vstack([n, wall_n]), len(wall))
