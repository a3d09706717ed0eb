"""Fusion of the dense points of all pairs into one oriented cloud (see docs/perception.md).

Conventions: world frame and poses as in :mod:`perception.geometry` (world_from_camera,
OpenCV axes, metres). Normals are unit vectors out of the object, towards the cameras.

Two steps, each beyond the seed paper:

1. **Multi-view consistency.** Every point of view i is projected into the depth maps of
   the other views near i. Where view j measured a surface at the point's depth (within
   ``tolerance``) the point is *supported*; where view j saw a surface clearly *behind*
   the point, the point floats in space j looked through (a *violation*: stereo's
   fattened foreground at silhouettes, the chamfer SGBM's window smears into the corner
   where a face meets the table). A point needs ``min_support`` supporting views and more
   supports than violations. Only a view that the point's stereo normal faces within
   ``facing_angle`` may violate it (at grazing incidence a depth map is unreliable: it
   changes by millimetres from cell to cell, and at a limb its stereo often saw the table
   behind), except within ``strict_height`` of the known table, where every view may.
2. **Normals from the fused surface.** The points are averaged on a fine voxel grid
   (:func:`fuse`, which keeps the stereo normals and the mean viewing ray of each voxel).
   Once the object is cut out, each model point's normal is the direction of least spread
   of the fused points within ``radius`` of it (:func:`surface_normals`: a local plane fit
   over all views' points, instead of one stereo pair's gradient), signed towards the
   cameras that saw it (the viewing ray of the nearest fused point). With
   ``normals="pca-edge"`` a neighbour only counts when its stereo normal is within
   ``edge_angle`` of the point's: the fit stays on one face at an edge.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from perception.dense import DensePoints
from perception.geometry import invert_pose

NORMAL_METHODS = ("pca-edge", "pca", "stereo")
"""Where the normals come from; the first is the default (chosen by the benchmark)."""


@dataclass(frozen=True)
class FusionOptions:
    """``consistency`` (check points across views), ``check_views`` (how many nearest views
    each view's points are checked against), ``tolerance`` (m, depth agreement),
    ``min_support`` (supporting views a point needs), ``voxel`` (m, averaging grid),
    ``normals`` (one of :data:`NORMAL_METHODS`), ``radius`` (m, neighbourhood of the plane
    fit), ``neighbours`` (most neighbours used), ``edge_angle`` (rad, see the module),
    ``slack`` (violations a point may have beyond its supports), ``facing_angle`` (rad,
    largest angle between a point's normal and the ray to a view that may violate it; π:
    every view) and ``strict_height`` (m above the known table within which every view
    may; 0: nowhere)."""

    consistency: bool = True
    check_views: int = 6
    tolerance: float = 0.0015
    min_support: int = 1
    voxel: float = 0.0008
    normals: str = "pca-edge"
    radius: float = 0.005
    neighbours: int = 60
    edge_angle: float = np.radians(40.0)
    slack: int = 0
    facing_angle: float = np.radians(60.0)
    strict_height: float = 0.006

    def __post_init__(self) -> None:
        if self.normals not in NORMAL_METHODS:
            raise ValueError(f"unknown normal method '{self.normals}' "
                             f"(one of {', '.join(NORMAL_METHODS)})")


@dataclass(frozen=True, eq=False)
class FusedPoints:
    """The fused oriented cloud (N×3 m, N×3 unit stereo normals, N×3 unit viewing rays
    towards the cameras that saw each point) and the counts after each step."""

    points: NDArray[np.float64]
    normals: NDArray[np.float64]
    rays: NDArray[np.float64]
    counts: dict[str, int]


def consistent(dense: DensePoints, poses: NDArray[np.float64], k: NDArray[np.float64],
               width: int, height: int, options: FusionOptions,
               table: tuple[float, float, float, float] | None = None) -> NDArray[np.bool_]:
    """Which dense points agree with the other views' depth maps (see the module).

    ``table``: the support plane (a, b, c, d, unit normal up, world frame), if known;
    within ``options.strict_height`` of it every view may veto a point, whatever the
    point's normal (the corner where a face meets the table)."""
    n = len(dense.points)
    views = np.array(sorted(dense.depths), dtype=np.int64)
    if len(views) < 2:
        return np.ones(n, bool)
    support = np.zeros(n, np.int32)
    violate = np.zeros(n, np.int32)
    graze_exempt = np.ones(n, bool)
    if table is not None and options.strict_height > 0:
        plane = np.asarray(table, dtype=np.float64)
        plane = plane / np.linalg.norm(plane[:3])
        graze_exempt = dense.points @ plane[:3] + plane[3] > options.strict_height
    min_facing = np.cos(options.facing_angle)
    axes = poses[views, :3, 2]
    near = np.argsort(-(axes @ axes.T), axis=1)[:, 1:options.check_views + 1]
    order = np.argsort(dense.view, kind="stable")
    starts = np.searchsorted(dense.view[order], views)
    ends = np.searchsorted(dense.view[order], views, side="right")
    for a in range(len(views)):
        mine = order[starts[a]:ends[a]]
        if len(mine) == 0:
            continue
        pts = dense.points[mine]
        nrm = dense.normals[mine]
        exempt = graze_exempt[mine]
        for b in near[a]:
            other = int(views[b])
            depth = dense.depths[other]
            scale = depth.shape[1] / width
            cam_from_world = invert_pose(poses[other])
            cam = pts @ cam_from_world[:3, :3].T + cam_from_world[:3, 3]
            z = cam[:, 2]
            front = z > 1e-6
            zs = np.where(front, z, 1.0)
            u = ((k[0, 0] * cam[:, 0] / zs + k[0, 2] + 0.5) * scale).astype(np.int64)
            v = ((k[1, 1] * cam[:, 1] / zs + k[1, 2] + 0.5) * scale).astype(np.int64)
            ok = front & (u >= 0) & (u < depth.shape[1]) & (v >= 0) & (v < depth.shape[0])
            seen = np.full(len(pts), np.inf, np.float32)
            seen[ok] = depth[v[ok], u[ok]]
            measured = np.isfinite(seen)
            # does the point face view b well enough for b's depth to judge it?
            ray = poses[other][:3, 3] - pts
            facing = np.einsum("ij,ij->i", nrm, ray) / np.maximum(
                np.linalg.norm(ray, axis=1), 1e-12)
            judges = (facing >= min_facing) | ~exempt
            support[mine] += measured & (np.abs(seen - z) <= options.tolerance)
            violate[mine] += measured & (z < seen - options.tolerance) & judges
    return (support >= options.min_support) & ((violate == 0) | (support + options.slack > violate))


def _voxel_average(points: NDArray[np.float64], normals: NDArray[np.float64],
                   rays: NDArray[np.float64], voxel: float
                   ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Mean point, mean normal and mean viewing ray per occupied voxel."""
    cell = np.floor(points / voxel).astype(np.int64)
    cell -= cell.min(axis=0)
    span = cell.max(axis=0) + 1
    key = (cell[:, 0] * span[1] + cell[:, 1]) * span[2] + cell[:, 2]
    _, inverse, count = np.unique(key, return_inverse=True, return_counts=True)

    def mean(values: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.stack([np.bincount(inverse, values[:, i], len(count)) for i in range(3)],
                        1) / count[:, None]

    return mean(points), _unit(mean(normals)), _unit(mean(rays))


def _unit(v: NDArray[np.float64]) -> NDArray[np.float64]:
    return v / np.maximum(np.linalg.norm(v, axis=1, keepdims=True), 1e-12)


def surface_normals(points: NDArray[np.float64], guide: NDArray[np.float64],
                    fused: FusedPoints, options: FusionOptions) -> NDArray[np.float64]:
    """Normals of ``points`` (N×3, m) from plane fits to the ``fused`` points around them
    (see the module), signed along the viewing ray of the nearest fused point.
    ``guide``: the points' stereo normals, for the edge test of ``pca-edge`` and where a
    point has fewer than 5 neighbours. ``stereo`` returns ``guide`` itself."""
    if options.normals == "stereo" or len(fused.points) < 5 or len(points) == 0:
        return guide
    tree = cKDTree(fused.points)
    distance, index = tree.query(points, min(options.neighbours, len(fused.points)),
                                 distance_upper_bound=options.radius, workers=2)
    valid = np.isfinite(distance)
    index = np.where(valid, index, 0)
    if options.normals == "pca-edge":
        agree = np.einsum("nkj,nj->nk", fused.normals[index], guide) >= np.cos(options.edge_angle)
        valid &= agree
    weight = valid.astype(np.float64)
    count = weight.sum(1)
    neighbours = fused.points[index]
    centre = (neighbours * weight[..., None]).sum(1) / np.maximum(count, 1)[:, None]
    offset = (neighbours - centre[:, None, :]) * weight[..., None]
    covariance = np.einsum("nki,nkj->nij", offset, offset)
    _, vectors = np.linalg.eigh(covariance)
    normal = np.where((count >= 5)[:, None], vectors[:, :, 0], guide)
    rays = fused.rays[np.where(np.isfinite(distance[:, 0]), index[:, 0], 0)]
    rays = np.where(np.isfinite(distance[:, :1]), rays, guide)
    sign = np.where(np.einsum("ij,ij->i", normal, rays) < 0, -1.0, 1.0)
    return normal * sign[:, None]


def surface_thickness(points: NDArray[np.float64], normals: NDArray[np.float64],
                      fused: FusedPoints, radius: float = 0.005, neighbours: int = 60
                      ) -> NDArray[np.float64]:
    """RMS spread (m) along each point's unit normal of the ``fused`` points within
    ``radius`` (m) of it (at most ``neighbours``): how thick the reconstructed surface is
    there. Noisy stereo (weak texture) gives a thick layer; inf where fewer than 5
    fused points are near."""
    if len(points) == 0 or len(fused.points) < 5:
        return np.full(len(points), np.inf)
    distance, index = cKDTree(fused.points).query(
        points, min(neighbours, len(fused.points)), distance_upper_bound=radius, workers=2)
    valid = np.isfinite(distance)
    index = np.where(valid, index, 0)
    weight = valid.astype(np.float64)
    count = weight.sum(1)
    neighbour = fused.points[index]
    centre = (neighbour * weight[..., None]).sum(1) / np.maximum(count, 1)[:, None]
    offset = np.einsum("nkj,nj->nk", neighbour - centre[:, None, :], normals)
    spread = np.sqrt((offset ** 2 * weight).sum(1) / np.maximum(count, 1))
    return np.where(count >= 5, spread, np.inf)


def fuse(dense: DensePoints, poses: NDArray[np.float64], k: NDArray[np.float64], width: int,
         height: int, options: FusionOptions = FusionOptions(),
         table: tuple[float, float, float, float] | None = None) -> FusedPoints:
    """One oriented cloud (stereo normals) from the dense points of all pairs: the
    consistency check and the voxel average of the module's step 1.

    ``poses``: (N,4,4) world_from_camera of the views ``dense.view`` indexes; ``k``: the
    3×3 calibration matrix of the images (``width`` × ``height`` px); ``table``: the known
    support plane (a, b, c, d, world frame), if any (see :func:`consistent`)."""
    counts = {"dense": len(dense.points)}
    if len(dense.points) == 0:
        empty = np.zeros((0, 3))
        return FusedPoints(empty, empty, empty, counts)
    keep = np.ones(len(dense.points), bool)
    if options.consistency:
        keep = consistent(dense, poses, k, width, height, options, table)
    counts["consistent"] = int(keep.sum())
    if not keep.any():  # no point agrees with the other views' depths: nothing to fuse
        empty = np.zeros((0, 3))
        return FusedPoints(empty, empty, empty, counts)
    points, normals = dense.points[keep], dense.normals[keep]
    rays = _unit(poses[dense.view[keep], :3, 3] - points)
    points, normals, rays = _voxel_average(points, normals, rays, options.voxel)
    counts["voxels"] = len(points)
    return FusedPoints(points, normals, rays, counts)
