"""Re-correction from the wrist RGB views themselves: the object model registered to the
images (docs/f3.md §8), no partial cloud in between.

Why: the partial cloud (:mod:`perception.reobserve`) needs neighbouring views about 20°
apart and a surface seen on enough sides to pin a planar pose; from one stance the 5-DOF
Katana's camera sees the object only over about ±30° of bearing, often off the image
centre, and the cloud of those views was refused (``ambiguous``, ``not-covered``) in most
trials at a 5 cm base error. Here the model's own points (known 3D, the planner's
oriented cloud) are projected into every view for a candidate pose of the object; at the
true pose a surface point looks the same in every view that sees it (photo-consistency),
at a wrong one its projections land on different texture, on the table or beside it. No
feature matching between views is needed, so views far apart count as much as close
ones, and no dense stereo.

Frames and units (REP-105, m, rad). ``poses`` are world_from_camera (OpenCV axes) in the
map *as the robot believes it* (arm FK ∘ the EKF's base pose); the model is in the map.
The base's error moves the object in the believed map by a planar motion (rotation about
z, horizontal shift): that is the only unknown. The result is a
:class:`perception.register.Registration` (``transform`` observed → model, as
:func:`perception.register.register` gives), so :func:`perception.register.ekf_measurement`
and the rest of the re-correction take it unchanged.

Method, coarse to fine with many starts (docs/f3.md §8 has the reasons and numbers):

1. An image pyramid per view (factors ``levels``, each Gaussian-smoothed), RGB.
2. The off-table map (:func:`off_table`): each pixel whose ray meets the table plane is
   compared, through the plane's homography, with the same plane point in the nearest
   other views; the table agrees with itself, what stands on it does not (parallax). A
   segmentation of the object without colour or shape priors.
3. Coarse: the planar poses on a grid over ±``max_shift`` m and ±``max_turn`` rad around
   the start; a few hundred model points facing a view score +½ where the blurred
   off-table map says "object" and −½ where it says "table".
4. The best distinct grid poses (``starts``) are each refined level by level by a compass
   search on the mean pairwise normalised cross-correlation (NCC) of small surface
   patches — a 3 × 3 grid in the tangent plane of each model point, projected into each
   view that sees it (facing it, not hidden behind nearer model points, inside the
   image) — plus ``support_weight`` × the off-table map's mean at the points.
5. Checks, each with a name of :data:`perception.register.REASONS`: ``too_few_points``
   (too few model points seen by two views), ``low_fitness`` (the fit lies on what looks
   like bare table, or the patches agree too little: a wrong model, or views that miss
   it), ``ambiguous`` (another start converged to a pose farther than
   ``distinct_position`` / ``distinct_angle`` that scores within ``rival_margin``:
   symmetry; or the 1σ exceeds ``max_sigma_xy`` / ``max_sigma_theta``). Starts that
   converged nearer and score as well are one optimum: the fit is their mean.
   ``covariance``: σ²·H⁻¹ of the patch residuals (finite-difference Hessian of their sum
   of squares, σ² from the residual per degree of freedom) times ``covariance_inflation``
   (neighbouring pixels' errors are correlated), plus a floor and the near starts'
   spread. ``fitness`` is the mean patch NCC; ``inlier_rmse`` is NaN (no point-to-plane
   residual here).

Pure: numpy and OpenCV over arrays; no devices, no I/O.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from grasp.cloud import OrientedCloud
from grasp.uncertainty import planar_of, planar_pose
from perception.geometry import CameraIntrinsics, InputError, as_views
from perception.register import Registration

Array = NDArray[np.float64]

MIN_VIEWS, MAX_VIEWS = 2, 12
"""The wrist views :func:`register_views` takes (up to two looks of six)."""


@dataclass(frozen=True)
class ViewRegistrationOptions:
    """Search range, schedule and thresholds (m, rad; see the module docstring).

    ``max_shift``/``max_turn``: the coarse grid's half-ranges around the start (a 5 cm /
    5° base error moves an object 0.3 m from the base by up to ≈ 8 cm);
    ``grid_step``/``turn_step``: its spacing; ``starts``: the distinct grid poses refined;
    ``levels``: pyramid factors, coarse first (the first also holds the off-table map;
    full resolution is left out: each view's own arm error puts the views 2–3 px apart
    there); ``patch_spacing``: m between a patch's samples per level;
    ``silhouette_blur``: px (first level) of the coarse score's smoothing;
    ``coarse_points``/``fine_points``: model points used (thinned evenly);
    ``min_facing``: cos of the steepest view of a surface point that counts;
    ``occlusion_tolerance``: m behind the nearest model point still seen;
    ``min_contrast``: the standard deviation (0…1 of the RGB range) below which a patch
    counts as textureless; ``support_weight``: the off-table map's weight beside the
    NCC in the refinement; ``min_support``/``min_ncc``: the fit's least off-table support
    and mean NCC (``low_fitness`` below)."""

    max_shift: float = 0.10
    max_turn: float = math.radians(8.0)
    grid_step: float = 0.008
    turn_step: float = math.radians(2.0)
    starts: int = 4
    levels: tuple[int, ...] = (4, 2)
    patch_spacing: tuple[float, ...] = (0.004, 0.002)
    silhouette_blur: float = 2.0
    coarse_points: int = 160
    fine_points: int = 600
    min_facing: float = 0.3
    min_contrast: float = 0.02
    patch_size: int = 3
    occlusion_tolerance: float = 0.004
    min_points: int = 150
    min_ncc: float = 0.6
    support_weight: float = 0.5
    min_support: float = 0.5
    rival_margin: float = 0.05
    distinct_position: float = 0.005
    distinct_angle: float = math.radians(2.5)
    max_sigma_xy: float = 0.002
    max_sigma_theta: float = math.radians(1.0)
    covariance_inflation: float = 9.0
    covariance_floor: tuple[float, float] = (0.0003, math.radians(0.05))

    def __post_init__(self) -> None:
        positive = ("max_shift", "max_turn", "grid_step", "turn_step", "min_facing",
                    "occlusion_tolerance", "distinct_position", "distinct_angle",
                    "max_sigma_xy", "max_sigma_theta", "covariance_inflation")
        for name in positive:
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"ViewRegistrationOptions.{name} must be positive, got {v!r}")
        if len(self.levels) != len(self.patch_spacing) or not self.levels:
            raise ValueError("ViewRegistrationOptions: one patch spacing per pyramid level")
        if any(f < 1 for f in self.levels) or self.starts < 1 or self.min_points < 3:
            raise ValueError("ViewRegistrationOptions: levels ≥ 1, starts ≥ 1, min_points ≥ 3")


@dataclass(frozen=True, eq=False)
class _Level:
    """One pyramid level of every view: RGB float32 images (V, h, w, 3) and the camera
    scaled to them."""

    images: NDArray[np.float32]
    fx: float
    fy: float
    cx: float
    cy: float


def _pyramid(images: Sequence[NDArray[np.uint8]], camera: CameraIntrinsics,
             factors: Sequence[int]) -> dict[int, _Level]:
    out = {}
    for f in sorted(set(factors)):
        scaled = []
        for image in images:
            im = image.astype(np.float32) / 255.0
            if f > 1:
                im = cv2.GaussianBlur(im, (0, 0), 0.5 * f)
                im = cv2.resize(im, (camera.width // f, camera.height // f),
                                interpolation=cv2.INTER_AREA)
            scaled.append(im)
        # pixel centres: x_f = (x + 0.5) / f − 0.5
        out[f] = _Level(np.stack(scaled), camera.fx / f, camera.fy / f,
                        (camera.cx + 0.5) / f - 0.5, (camera.cy + 0.5) / f - 0.5)
    return out


def _standardised(level: _Level) -> _Level:
    """Each view's channels to zero mean and unit spread (exposure differs per view)."""
    im = level.images
    mean = im.reshape(len(im), -1, 3).mean(axis=1)[:, None, None, :]
    std = im.reshape(len(im), -1, 3).std(axis=1)[:, None, None, :] + 1e-3
    return _Level(((im - mean) / std).astype(np.float32), level.fx, level.fy, level.cx,
                  level.cy)


def _sample(images: NDArray[np.float32], u: Array, v: Array) -> NDArray[np.float32]:
    """Bilinear RGB of every view at its points: ``images`` (V, h, w, 3), ``u``/``v``
    (V, …) px → (V, …, 3) (OpenCV's remap; points outside take the nearest border)."""
    nv = len(images)
    shape = u.shape[1:]
    size = int(np.prod(shape))
    cols = 4096
    rows = -(-size // cols)
    out = np.empty((nv, rows * cols, 3), dtype=np.float32)
    for k in range(nv):
        mx = np.zeros(rows * cols, dtype=np.float32)
        my = np.zeros(rows * cols, dtype=np.float32)
        mx[:size], my[:size] = u[k].reshape(-1), v[k].reshape(-1)
        out[k] = cv2.remap(images[k], mx.reshape(rows, cols), my.reshape(rows, cols),
                           cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).reshape(-1, 3)
    return out[:, :size].reshape((nv, *shape, 3))


def _thin_even(points: Array, count: int) -> NDArray[np.int64]:
    """Indices of about ``count`` points spread evenly over ``points``: one per cubic cell,
    the cell size found by bisection."""
    n = len(points)
    if n <= count:
        return np.arange(n)
    lo, hi = 1e-4, float(np.ptp(points, axis=0).max()) + 1e-3
    best = np.arange(n)
    for _ in range(20):
        mid = math.sqrt(lo * hi)
        cells = np.floor((points - points.min(axis=0)) / mid).astype(np.int64)
        key = (cells[:, 0] * (cells[:, 1].max() + 1) + cells[:, 1]) * (cells[:, 2].max() + 1)
        _, first = np.unique(key + cells[:, 2], return_index=True)
        if len(first) > count:
            lo, best = mid, first
        else:
            hi = mid
        if abs(len(first) - count) <= 0.05 * count:
            best = first
            break
    return np.sort(best)


def _tangent_offsets(normals: Array, spacing: float, size: int = 3) -> Array:
    """(N, size², 3) offsets (m) of a size × size patch in each point's tangent plane."""
    helper = np.where(np.abs(normals[:, 2:3]) < 0.9, [[0.0, 0.0, 1.0]], [[1.0, 0.0, 0.0]])
    t1 = np.cross(normals, helper)
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    t2 = np.cross(normals, t1)
    r = np.arange(size) - (size - 1) / 2
    g = np.array([(i, j) for i in r for j in r], dtype=np.float64)
    return spacing * (g[None, :, 0:1] * t1[:, None, :] + g[None, :, 1:2] * t2[:, None, :])


def _plane_homography(k_i: Array, k_j: Array, pose_i: Array, pose_j: Array, table_z: float
                      ) -> tuple[Array, Array, float]:
    """(H, n_i, e): H maps view i's pixels of the table plane z = ``table_z`` (map) to view
    j's (x_j ~ H x_i); n_i the plane's normal in camera i, e its signed offset there
    (a camera point X on the plane has n_i·X = e)."""
    r_wi, c_i = pose_i[:3, :3], pose_i[:3, 3]
    r_wj, c_j = pose_j[:3, :3], pose_j[:3, 3]
    n_i = r_wi.T @ np.array([0.0, 0.0, 1.0])
    e = table_z - c_i[2]
    r_ji = r_wj.T @ r_wi
    t_ji = r_wj.T @ (c_i - c_j)
    h = k_j @ (r_ji + np.outer(t_ji, n_i) / e) @ np.linalg.inv(k_i)
    return h, n_i, e


def _box(a: NDArray[np.float32], size: int) -> NDArray[np.float32]:
    return cv2.boxFilter(a, -1, (size, size), normalize=True, borderType=cv2.BORDER_REFLECT)


def off_table(level: _Level, poses: Array, table_z: float, window: int = 7,
              min_texture: float = 2e-5, agree: float = 0.6, neighbours: int = 3
              ) -> NDArray[np.float32]:
    """(V, h, w) in [0, 1]: how surely each pixel shows something *off* the table plane —
    the object. A pixel whose ray meets the table plane z = ``table_z`` (map) is compared
    with the same plane point in every other view (the plane's homography) by local NCC
    over ``window`` px; the table looks alike from all views, a point above it does not
    (parallax); the ``neighbours`` nearest views are asked (their mean NCC: a textured
    object agrees with one of them by chance, not with all). 1 where the mean NCC ≤ 0, 0
    where it reaches ``agree``, 0.5 where nothing can be said (too little texture, no
    other view sees the point, or the ray does not meet the plane)."""
    images = level.images.mean(axis=3).astype(np.float32)
    nv, h, w = images.shape
    k = np.array([[level.fx, 0, level.cx], [0, level.fy, level.cy], [0, 0, 1.0]])
    uu, vv = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    pixels = np.stack([uu, vv, np.ones_like(uu)])
    rays = np.stack([(uu - level.cx) / level.fx, (vv - level.cy) / level.fy, np.ones_like(uu)])
    centres = poses[:, :3, 3]
    out = np.full((nv, h, w), 0.5, dtype=np.float32)
    for i in range(nv):
        a = images[i]
        ma = _box(a, window)
        va = _box(a * a, window) - ma * ma
        total = np.zeros((h, w), dtype=np.float32)
        count = np.zeros((h, w), dtype=np.float32)
        near = np.argsort(np.linalg.norm(centres - centres[i], axis=1))[1:1 + neighbours]
        for j in near:
            hom, n_i, e = _plane_homography(k, k, poses[i], poses[j], table_z)
            denom = np.tensordot(n_i, rays, axes=1)
            on_plane = (e / np.where(np.abs(denom) > 1e-9, denom, 1e-9)) > 0
            xj = np.tensordot(hom, pixels, axes=1)
            front = xj[2] > 1e-9
            uj, vj = xj[0] / np.where(front, xj[2], 1.0), xj[1] / np.where(front, xj[2], 1.0)
            inside = on_plane & front & (uj >= 0) & (uj <= w - 1) & (vj >= 0) & (vj <= h - 1)
            b = cv2.remap(images[j], uj.astype(np.float32), vj.astype(np.float32),
                          cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
            mb = _box(b, window)
            vb = _box(b * b, window) - mb * mb
            cov = _box(a * b, window) - ma * mb
            ncc = cov / np.sqrt(np.maximum(va * vb, 1e-12))
            ok = inside & (va > min_texture) & (vb > min_texture)
            ok = cv2.erode(ok.astype(np.uint8), np.ones((window, window), np.uint8)) > 0
            total += np.where(ok, ncc, 0.0)
            count += ok
        score = np.clip(1.0 - total / np.maximum(count, 1.0) / agree, 0.0, 1.0)
        out[i] = np.where(count > 0, score, 0.5)
    return out


class _Problem:
    """The model, the views and the score of planar poses of the object in the believed
    map. A pose is δ = (θ, x, y): the model turned by θ about the vertical through its
    centre ``c``, then shifted by (x, y): p → Rz(θ)(p − c) + c + (x, y, 0)."""

    def __init__(self, images: Sequence[NDArray[np.uint8]], camera: CameraIntrinsics,
                 poses: Array, model: OrientedCloud, table_z: float,
                 opt: ViewRegistrationOptions) -> None:
        self.opt = opt
        self.camera = camera
        self.levels = _pyramid(images, camera, opt.levels)
        inv = np.linalg.inv(poses)
        self.rot, self.trans = inv[:, :3, :3], inv[:, :3, 3]
        self.centres = poses[:, :3, 3]
        # the bottom never shows; points near the table look alike at any pose (the table
        # under them), so they are left out
        height = float(model.points[:, 2].max()) - table_z
        band = min(0.01, 0.3 * max(height, 0.0))
        keep = (model.points[:, 2] > table_z + band) & (model.normals[:, 2] > -0.9)
        pts, nrm = model.points[keep], model.normals[keep]
        if not len(pts):
            pts, nrm = model.points, model.normals
        self.c = np.array([*pts[:, :2].mean(axis=0), 0.0])
        self.z_mean = float(pts[:, 2].mean())
        self.occluders = model.points[::max(1, len(model.points) // 6000)]
        idx = _thin_even(pts, opt.coarse_points)
        self.cp, self.cn = pts[idx], nrm[idx]
        idx = _thin_even(pts, opt.fine_points)
        self.fp, self.fn = pts[idx], nrm[idx]

    def moved(self, deltas: Array, points: Array, normals: Array | None = None
              ) -> tuple[Array, Array | None]:
        """``points`` (N, 3) (and ``normals``) moved by the planar poses ``deltas`` (M, 3):
        (M, N, 3) arrays."""
        c, s = np.cos(deltas[:, 0])[:, None], np.sin(deltas[:, 0])[:, None]
        rel = points - self.c
        out = np.empty((len(deltas), len(points), 3))
        out[..., 0] = c * rel[:, 0] - s * rel[:, 1] + self.c[0] + deltas[:, 1:2]
        out[..., 1] = s * rel[:, 0] + c * rel[:, 1] + self.c[1] + deltas[:, 2:3]
        out[..., 2] = points[:, 2]
        if normals is None:
            return out, None
        nrm = np.empty_like(out)
        nrm[..., 0] = c * normals[:, 0] - s * normals[:, 1]
        nrm[..., 1] = s * normals[:, 0] + c * normals[:, 1]
        nrm[..., 2] = normals[:, 2]
        return out, nrm

    def project(self, world: Array, level: _Level) -> tuple[Array, Array, Array]:
        """(u, v, depth) of world points (P, 3) in every view: arrays (V, P)."""
        # einsum, not BLAS: a small product whose threads only contend on a busy machine
        cam = np.einsum("vij,jp->vip", self.rot, np.ascontiguousarray(world.T))
        cam += self.trans[:, :, None]
        z = cam[:, 2]
        zs = np.where(z > 1e-6, z, 1e-6)
        return level.fx * cam[:, 0] / zs + level.cx, level.fy * cam[:, 1] / zs + level.cy, z

    def visible(self, points: Array, normals: Array, level: _Level,
                occlusion: bool) -> NDArray[np.bool_]:
        """(V, P) for points (P, 3): the point faces the view (steeper than
        ``min_facing``), lies inside its image and, with ``occlusion``, is not hidden
        behind nearer model points (``self._occluders_now``)."""
        u, v, z = self.project(points, level)
        h, w = level.images.shape[1:3]
        look = self.centres[:, None, :] - points[None]
        dist = np.linalg.norm(look, axis=2)
        facing = np.einsum("vpj,pj->vp", look, normals) / np.maximum(dist, 1e-9)
        ok = (z > 0.02) & (facing > self.opt.min_facing)
        ok &= (u >= 1) & (u <= w - 2) & (v >= 1) & (v <= h - 2)
        if occlusion:
            ok &= self._unoccluded(u, v, z, level)
        return ok

    def _unoccluded(self, u: Array, v: Array, z: Array, level: _Level) -> NDArray[np.bool_]:
        """(V, P): not behind the nearest model point in its cell (a point z-buffer over
        cells of about 6 px of the full image)."""
        du, dv, dz = self.project(self._occluders_now, level)
        h, w = level.images.shape[1:3]
        cell = max(6.0 * level.fx / self.camera.fx, 1.0)
        gw, gh = int(w / cell) + 2, int(h / cell) + 2
        out = np.ones(u.shape, dtype=bool)
        for k in range(len(u)):
            inside = (dz[k] > 0.02) & (du[k] >= 0) & (du[k] < w) & (dv[k] >= 0) & (dv[k] < h)
            buf = np.full(gw * gh, np.inf)
            ids = (dv[k][inside] / cell).astype(np.int64) * gw + (du[k][inside] / cell).astype(
                np.int64)
            np.minimum.at(buf, ids, dz[k][inside])
            cu = np.clip((u[k] / cell).astype(np.int64), 0, gw - 1)
            cv_ = np.clip((v[k] / cell).astype(np.int64), 0, gh - 1)
            out[k] = z[k] <= buf[cv_ * gw + cu] + self.opt.occlusion_tolerance
        return out

    def scores(self, deltas: Array, points: Array, normals: Array, level: _Level,
               spacing: float, vis: NDArray[np.bool_] | None = None,
               chunk: int = 64) -> tuple[Array, Array, Array, Array]:
        """Per planar pose (M, 3): the sum over the points of their patches' pairwise NCC
        over the views that see them, the number of such pairs, the number of points
        seen twice and the patches' summed squared deviation from their mean over the
        views. ``vis`` (V, N) fixes the visibility (else facing and inside, per pose)."""
        size = self.opt.patch_size
        offsets = _tangent_offsets(normals, spacing, size)  # model frame (N, s², 3)
        taps, dims = size * size, 3 * size * size
        m, n, nv = len(deltas), len(points), len(self.rot)
        h, w = level.images.shape[1:3]
        ncc, pairs, seen, sse = (np.zeros(m) for _ in range(4))
        for s in range(0, m, chunk):
            d = deltas[s:s + chunk]
            k = len(d)
            centre, nrm = self.moved(d, points, normals)
            patch, _ = self.moved(d, (points[:, None, :] + offsets).reshape(-1, 3))
            u, v, _ = self.project(patch.reshape(-1, 3), level)
            u, v = u.reshape(nv, k, n, taps), v.reshape(nv, k, n, taps)
            inside = (u.min(axis=3) >= 0) & (u.max(axis=3) <= w - 1) & \
                (v.min(axis=3) >= 0) & (v.max(axis=3) <= h - 1)
            if vis is None:
                ok = self.visible(centre.reshape(-1, 3), nrm.reshape(-1, 3), level,
                                  False).reshape(nv, k, n) & inside
            else:
                ok = vis[:, None, :] & inside
            col = _sample(level.images, u, v).reshape(nv, k, n, dims)
            col -= col.mean(axis=3, keepdims=True)
            norm = np.linalg.norm(col, axis=3, keepdims=True)
            # a patch without texture (a smooth ramp, the black beyond the table) would
            # correlate with anything once normalised: it counts, but as no agreement
            col *= (norm > self.opt.min_contrast * math.sqrt(dims)) / np.maximum(norm, 1e-6)
            col *= ok[..., None]
            cnt = ok.sum(axis=0).astype(np.float64)  # (k, n)
            energy = (col.sum(axis=0).astype(np.float64) ** 2).sum(axis=2)
            two = cnt >= 2
            ncc[s:s + k] = np.where(two, energy - cnt, 0.0).sum(axis=1) / 1.0
            pairs[s:s + k] = np.where(two, cnt * (cnt - 1), 0.0).sum(axis=1)
            seen[s:s + k] = two.sum(axis=1)
            sse[s:s + k] = np.where(two, cnt - energy / np.maximum(cnt, 1), 0.0).sum(axis=1)
        return ncc, pairs, seen, sse

    def silhouette_scores(self, deltas: Array, off: NDArray[np.float32], level: _Level,
                          chunk: int = 512) -> Array:
        """Per planar pose (M, 3): Σ over the coarse points and the views that see them
        (facing, inside) of ``off`` − ½ at their projection (``off``: (V, h, w),
        :func:`off_table`), over the number of points: high where the model covers what
        stands off the table, low where it lies on the table."""
        nv, h, w = off.shape
        flat = off.reshape(-1)
        out = np.empty(len(deltas))
        for s in range(0, len(deltas), chunk):
            d = deltas[s:s + chunk]
            pts, nrm = self.moved(d, self.cp, self.cn)
            ok = self.visible(pts.reshape(-1, 3), nrm.reshape(-1, 3), level, False)
            u, v, _ = self.project(pts.reshape(-1, 3), level)
            ui = np.clip(np.rint(u).astype(np.int64), 0, w - 1)
            vi = np.clip(np.rint(v).astype(np.int64), 0, h - 1)
            val = flat[(np.arange(nv)[:, None] * h + vi) * w + ui] - 0.5
            out[s:s + len(d)] = (val * ok).reshape(nv, len(d), -1).sum(axis=(0, 2))
        return out / len(self.cp)

    def support(self, deltas: Array, vis: NDArray[np.bool_], factor: int) -> Array:
        """Per planar pose (M, 3): the mean of the off-table map of pyramid level
        ``factor`` (``self.off``, set by :func:`register_views`) at the fine points the
        views see (``vis``, V × N): near 1 where the model stands on what stands off the
        table, near 0 on bare table."""
        off = self.off[factor]
        level = self.levels[factor]
        nv, h, w = off.shape
        pts, _ = self.moved(deltas, self.fp)
        u, v, _ = self.project(pts.reshape(-1, 3), level)
        ui = np.clip(np.rint(u).astype(np.int64), 0, w - 1)
        vi = np.clip(np.rint(v).astype(np.int64), 0, h - 1)
        val = off.reshape(-1)[(np.arange(nv)[:, None] * h + vi) * w + ui]
        val = val.reshape(nv, len(deltas), -1)
        weight = np.broadcast_to(vis[:, None, :], val.shape)
        return (val * weight).sum(axis=(0, 2)) / max(float(vis.sum()), 1.0)

    def fixed_visibility(self, delta: Array, level: _Level) -> NDArray[np.bool_]:
        """(V, N) visibility of the fine points at ``delta``, occlusion included, only
        points seen by at least two views."""
        self._occluders_now = self.moved(delta[None], self.occluders)[0][0]
        pts, nrm = self.moved(delta[None], self.fp, self.fn)
        vis = self.visible(pts[0], nrm[0], level, occlusion=True)
        return vis & (vis.sum(axis=0) >= 2)[None]


@dataclass(frozen=True)
class _Fit:
    delta: Array
    ncc: float
    points: int
    support: float
    value: float


def _refine(problem: _Problem, start: Array, opt: ViewRegistrationOptions,
            lower: Array, upper: Array) -> _Fit:
    """Compass search on the mean patch NCC, level by level (coarse to fine), the six
    neighbours of a step in one batch; the poses kept within [``lower``, ``upper``]."""
    delta = np.array(start, dtype=np.float64)
    radius = 0.05  # m: a turn of θ moves the object's rim by about θ · 5 cm
    ncc, points = -1.0, 0
    moves = np.vstack([np.eye(3), -np.eye(3)])
    for li, f in enumerate(opt.levels):
        level, spacing = problem.levels[f], opt.patch_spacing[li]
        vis = problem.fixed_visibility(delta, level)
        total, pairs, seen, _ = problem.scores(delta[None], problem.fp, problem.fn, level,
                                               spacing, vis)
        ncc, points = float(total[0] / max(pairs[0], 1.0)), int(seen[0])
        value = ncc + opt.support_weight * float(problem.support(delta[None], vis, f)[0])
        step = spacing
        while step >= spacing / 8.0:
            scale = np.array([step / radius, step, step])
            trials = np.clip(delta + moves * scale, lower, upper)
            total, pairs, seen, _ = problem.scores(trials, problem.fp, problem.fn, level,
                                                   spacing, vis)
            mean = total / np.maximum(pairs, 1.0)
            values = mean + opt.support_weight * problem.support(trials, vis, f)
            k = int(np.argmax(values))
            if values[k] > value + 1e-6:
                delta, ncc, value, points = trials[k], float(mean[k]), float(values[k]), int(
                    seen[k])
            else:
                step /= 2.0
    vis = problem.fixed_visibility(delta, problem.levels[opt.levels[-1]])
    return _Fit(delta, ncc, points,
                float(problem.support(delta[None], vis, opt.levels[-1])[0]), value)


def _peaks(grid: Array, costs: Array, count: int, opt: ViewRegistrationOptions) -> Array:
    """The ``count`` lowest-cost grid poses at least two steps apart."""
    order = np.argsort(costs)
    chosen: list[Array] = []
    for i in order:
        g = grid[i]
        if all(np.hypot(*(g[1:] - c[1:])) >= 2 * opt.grid_step
               or abs(g[0] - c[0]) >= 2 * opt.turn_step for c in chosen):
            chosen.append(g)
            if len(chosen) == count:
                break
    return np.array(chosen)


def _check(images: Sequence[NDArray[np.uint8]], camera: CameraIntrinsics, poses: ArrayLike,
           model: OrientedCloud, table_z: float) -> Array:
    if not isinstance(model, OrientedCloud):
        raise InputError("model must be an OrientedCloud (map, outward normals)")
    return as_views(images, camera, poses, table_z, "a view registration",
                    (MIN_VIEWS, MAX_VIEWS))


def register_views(images: Sequence[NDArray[np.uint8]], camera: CameraIntrinsics,
                   poses: ArrayLike, model: OrientedCloud, table_z: float,
                   options: ViewRegistrationOptions | None = None,
                   init: ArrayLike | None = None) -> Registration:
    """Fit the object ``model`` (map, outward normals) to 2–12 wrist RGB views.

    ``images``: H×W×3 uint8 RGB of ``camera``'s size; ``poses``: (V,4,4) world_from_camera
    in the map as the robot believes it (arm FK ∘ the EKF's base pose); ``table_z``: the
    table top's height in the map (m). ``init``: a 4×4 observed → model start (default
    identity: the EKF's estimate). Returns a :class:`perception.register.Registration`
    (``ok`` False with a named reason when the fit must not be used); malformed input
    raises :class:`perception.geometry.InputError`.
    """
    t0 = time.perf_counter()
    opt = options or ViewRegistrationOptions()
    stack = _check(images, camera, poses, model, table_z)
    start = np.eye(4) if init is None else np.asarray(init, dtype=np.float64)
    if start.shape != (4, 4) or not np.isfinite(start).all():
        raise InputError("init must be a finite 4×4 transform")
    problem = _Problem([np.ascontiguousarray(im) for im in images], camera, stack, model,
                       float(table_z), opt)
    # the start as a planar pose of the model in the believed map: S = inv(init)
    s0 = np.linalg.inv(start)
    x0, y0, th0 = planar_of(s0)
    c = problem.c
    shift0 = np.array([x0, y0]) + planar_pose(0, 0, th0)[:2, :2] @ c[:2] - c[:2]
    d0 = np.array([th0, *shift0])
    n_xy = int(round(opt.max_shift / opt.grid_step))
    n_th = int(round(opt.max_turn / opt.turn_step))
    axes = (np.arange(-n_th, n_th + 1) * opt.turn_step,
            np.arange(-n_xy, n_xy + 1) * opt.grid_step,
            np.arange(-n_xy, n_xy + 1) * opt.grid_step)
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3) + d0
    coarse = problem.levels[opt.levels[0]]
    off = off_table(coarse, stack, float(table_z))
    problem.off = {opt.levels[0]: np.stack([cv2.GaussianBlur(o, (0, 0), 1.0) for o in off])}
    for f in opt.levels[1:]:  # sharper outlines for the finer levels' support term
        problem.off[f] = np.stack([cv2.GaussianBlur(o, (0, 0), 1.0) for o in off_table(
            problem.levels[f], stack, float(table_z), window=9)])
    off = np.stack([cv2.GaussianBlur(o, (0, 0), opt.silhouette_blur) for o in off])
    costs = -problem.silhouette_scores(grid, off, coarse)
    t_coarse = time.perf_counter() - t0
    margin = np.array([opt.turn_step, opt.grid_step, opt.grid_step])
    lower, upper = grid.min(axis=0) - margin, grid.max(axis=0) + margin
    fits = [_refine(problem, g, opt, lower, upper)
            for g in _peaks(grid, costs, opt.starts, opt)]
    fits.sort(key=lambda f: -f.value)
    best = fits[0]
    transform = np.linalg.inv(_as_transform(best.delta, c))
    moved_centre = problem.moved(best.delta[None], np.array([[*c[:2], problem.z_mean]]))[0][0, 0]

    def result(ok: bool, reason: str | None, message: str, cov: Array | None = None
               ) -> Registration:
        planar = planar_pose(*planar_of(transform))
        centre = transform[:3, :3] @ moved_centre + transform[:3, 3]
        return Registration(ok, reason, message, transform, planar, best.ncc, math.nan,
                            np.full((3, 3), np.inf) if cov is None else cov, centre,
                            best.points, time.perf_counter() - t0)

    if best.points < opt.min_points:
        return result(False, "too_few_points", f"only {best.points} model points seen in two "
                      f"views (need {opt.min_points})")
    if best.support < opt.min_support:
        return result(False, "low_fitness", f"the best fit puts the model where the views "
                      f"see bare table (support {best.support:.2f}, need "
                      f"{opt.min_support:.2f}): a wrong model, or views that do not see it")
    if best.ncc < opt.min_ncc:
        return result(False, "low_fitness", f"the views agree with the model only to a mean "
                      f"patch correlation of {best.ncc:.2f} (need {opt.min_ncc:.2f}): a "
                      f"wrong model, or views that do not see it")
    # starts that converged near the best and score about as well are one optimum (the
    # texture leaves its top flat): their mean is the fit and their spread enters the
    # covariance; one that fits as well farther away makes the pose ambiguous
    near = [best]
    for other in fits[1:]:
        move, angle = _apart(best.delta, other.delta, c)
        if other.value <= best.value - opt.rival_margin:
            continue
        if move > opt.distinct_position or angle > opt.distinct_angle:
            return result(False, "ambiguous", f"another start fits about as well (patch "
                          f"correlation {other.ncc:.2f} vs {best.ncc:.2f}) {move * 1000:.1f} mm"
                          f" / {math.degrees(angle):.1f}° away: the views leave the pose "
                          f"ambiguous")
        near.append(other)
    deltas = np.array([f.delta for f in near])
    mean_delta = deltas.mean(axis=0)
    spread = np.max(np.abs(deltas - mean_delta), axis=0)
    transform = np.linalg.inv(_as_transform(mean_delta, c))
    moved_centre = problem.moved(mean_delta[None], np.array([[*c[:2], problem.z_mean]]))[0][0, 0]
    cov = _covariance(problem, mean_delta, transform, opt) + np.diag(spread**2)
    sig = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    if not np.isfinite(sig).all() or sig[0] > opt.max_sigma_theta or \
            max(sig[1:]) > opt.max_sigma_xy:
        return result(False, "ambiguous", f"the views do not pin the object's planar pose "
                      f"(1σ {math.degrees(sig[0]):.2f}°, {sig[1] * 1000:.1f} × "
                      f"{sig[2] * 1000:.1f} mm): e.g. a body of revolution's turn", cov)
    reg = result(True, None, f"registered {best.points} model points to {len(stack)} views "
                 f"(patch correlation {best.ncc:.2f}; coarse search {t_coarse:.2f} s)", cov)
    return reg


def _apart(a: Array, b: Array, c: Array) -> tuple[float, float]:
    """(m, rad) between two planar poses δ (θ, x, y) about ``c``: how far the model's
    centre moves, and the turn."""
    rel = _as_transform(b, c) @ np.linalg.inv(_as_transform(a, c))
    at = np.array([c[0] + a[1], c[1] + a[2], 0.0])
    return float(np.linalg.norm((rel[:3, :3] @ at + rel[:3, 3] - at)[:2])), abs(
        float(b[0] - a[0]))


def _as_transform(delta: Array, c: Array) -> Array:
    """The model → observed 4×4 of the planar pose δ = (θ, x, y) about ``c``."""
    turn = planar_pose(0.0, 0.0, float(delta[0]))
    out = planar_pose(c[0] + delta[1], c[1] + delta[2], 0.0) @ turn @ planar_pose(
        -c[0], -c[1], 0.0)
    return out


def _covariance(problem: _Problem, delta: Array, transform: Array,
                opt: ViewRegistrationOptions) -> Array:
    """3×3 over (δθ about the model's centre, δx, δy) of the observed → model fit (rad²,
    m²), as :class:`perception.register.Registration` has it: σ²·H⁻¹ of the patch
    residuals at the finest level (see the module docstring)."""
    level = problem.levels[opt.levels[-1]]
    spacing = opt.patch_spacing[-1]
    vis = problem.fixed_visibility(delta, level)
    c = problem.c
    steps = np.array([math.radians(0.4), 0.001, 0.001])  # wider than the texture's noise
    offsets = [np.zeros(3)]
    for i in range(3):
        for j in range(i, 3):
            ei, ej = np.eye(3)[i] * steps[i], np.eye(3)[j] * steps[j]
            offsets += ([ei, -ei] if i == j else [ei + ej, ei - ej, -ei + ej, -ei - ej])
    deltas = []
    for e in offsets:
        # a left perturbation of the observed → model fit about the model's centre
        tweak = planar_pose(e[1], e[2], 0.0) @ planar_pose(c[0], c[1], 0.0) @ \
            planar_pose(0.0, 0.0, e[0]) @ planar_pose(-c[0], -c[1], 0.0)
        s = np.linalg.inv(tweak @ transform)
        th = math.atan2(s[1, 0], s[0, 0])
        deltas.append([th, *(s[:2, 3] + s[:2, :2] @ c[:2] - c[:2])])
    _, _, seen, sse = problem.scores(np.array(deltas), problem.fp, problem.fn, level, spacing,
                                     vis)
    f0, rest = sse[0], iter(sse[1:])
    hess = np.zeros((3, 3))
    for i in range(3):
        for j in range(i, 3):
            if i == j:
                hess[i, i] = (next(rest) - 2 * f0 + next(rest)) / steps[i] ** 2
            else:
                a, b, cc, d = (next(rest) for _ in range(4))
                hess[i, j] = hess[j, i] = (a - b - cc + d) / (4 * steps[i] * steps[j])
    dof = max(3 * opt.patch_size**2 * int(seen[0]) - 3, 1)
    sigma2 = f0 / dof
    try:
        cov = 2.0 * sigma2 * np.linalg.inv(hess) * opt.covariance_inflation
    except np.linalg.LinAlgError:
        return np.full((3, 3), np.inf)
    if not np.isfinite(cov).all() or np.any(np.linalg.eigvalsh(0.5 * (cov + cov.T)) <= 0):
        return np.full((3, 3), np.inf)
    floor_xy, floor_th = opt.covariance_floor
    cov = cov + np.diag([floor_th**2, floor_xy**2, floor_xy**2])
    return 0.5 * (cov + cov.T)
