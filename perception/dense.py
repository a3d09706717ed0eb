"""Dense oriented points from a sparse model and its images (CPU only).

Conventions: world frame and poses as in :mod:`perception.geometry` (world_from_camera,
OpenCV axes, metres, OpenCV pixels). Output normals are unit vectors pointing out of the
object, i.e. towards the cameras that saw the point.

Two methods:

``patches`` (the seed paper's, docs/method.md §1)
    For each view and its nearest views (a pair from nearby poses), take the sparse points
    both images observed, join their pixels in the first image into Delaunay triangles,
    give each triangle the plane through its three 3D points, and keep the patch only if
    the plane explains both images: the second image warped onto the first through the
    plane-induced homography must match it (normalised cross-correlation). Every pixel of
    a kept patch becomes a 3D point (its ray cut with the plane) carrying the patch normal.
``sgbm``
    Rectified stereo of the same pairs with OpenCV's StereoSGBM; normals from the
    gradient of the point map, turned towards the camera. Each pair also leaves a depth map
    of its reference view (every valid pixel, at ``depth_scale`` of the image size), which
    :mod:`perception.fusion` uses to check the points of the other views against.

Pairs run on ``DenseOptions.workers`` threads (OpenCV releases the GIL); the output is in
pair order whatever the threads do. See docs/perception.md.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace

import cv2
import numpy as np
from numpy.typing import NDArray
from scipy.spatial import Delaunay

from perception.geometry import invert_pose
from perception.sfm import SparseModel

METHODS = ("sgbm", "patches")
"""Dense methods; the first is the default, chosen by ``python -m perception.bench``: on the
rendered objects both are well under 1 mm median error, SGBM covers 98–100 % of the visible
surface where the paper's patches cover 85–98 % (they stop short of edges and rims)."""

Progress = Callable[[str], None]
Images = Sequence[NDArray[np.uint8]] | Mapping[int, NDArray[np.uint8]]
"""The images by view index (RGB uint8 H×W×3)."""
Focus = tuple[NDArray[np.float64], float]
"""Where the object is: a ball (centre (3,) m, radius m) in the world frame."""


@dataclass(frozen=True)
class DenseOptions:
    """``method`` (one of :data:`METHODS`), ``neighbours`` (partner views per view),
    ``min_baseline_angle`` (rad; partners closer than this are skipped), ``step`` (px
    between output samples), ``max_edge`` (longest patch edge as a
    fraction of its distance from the camera: scale-free, 0.04 is 12 mm at 0.3 m),
    ``max_slant`` (rad,
    largest angle between a patch normal and the line of sight), ``min_ncc`` (photometric
    agreement of a patch), ``workers`` (threads over pairs), ``depth_scale`` (size of the
    depth maps kept for fusion, as a fraction of the image's); StereoSGBM's ``block`` (px),
    ``uniqueness`` (%) and ``smoothness`` (its P2 per block pixel; P1 is 8)."""

    method: str = "sgbm"
    neighbours: int = 2
    min_baseline_angle: float = np.radians(5.0)
    step: int = 2
    max_edge: float = 0.04
    max_slant: float = np.radians(80.0)
    min_ncc: float = 0.7
    workers: int = 2
    depth_scale: float = 0.5
    block: int = 5
    uniqueness: int = 10
    smoothness: int = 32

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ValueError(f"unknown dense method '{self.method}' (one of {', '.join(METHODS)})")


@dataclass(frozen=True, eq=False)
class DensePoints:
    """Oriented points (N×3 m, N×3 unit normals, world frame) with the view each came from,
    and ``depths``: view index → depth map of that view (m along its optical axis, ``inf``
    where nothing was matched; size ``DenseOptions.depth_scale`` × the image's)."""

    points: NDArray[np.float64]
    normals: NDArray[np.float64]
    view: NDArray[np.int64]
    depths: dict[int, NDArray[np.float32]] = field(default_factory=dict)


def view_pairs(model: SparseModel, neighbours: int, min_angle: float) -> list[tuple[int, int]]:
    """(reference, partner) pairs: each registered view with its ``neighbours`` nearest
    registered views by optical-axis angle, skipping partners closer than ``min_angle``."""
    idx = np.nonzero(model.registered)[0]
    axes = model.poses[idx, :3, 2]
    angle = np.arccos(np.clip(axes @ axes.T, -1, 1))
    pairs = []
    for a, i in enumerate(idx):
        order = [b for b in np.argsort(angle[a]) if b != a and angle[a, b] >= min_angle]
        pairs += [(int(i), int(idx[b])) for b in order[:neighbours]]
    return pairs


def _gray(image: NDArray[np.uint8]) -> NDArray[np.float32]:
    return cv2.cvtColor(image, cv2.COLOR_RGB2GRAY).astype(np.float32)


def _project(points: NDArray[np.float64], pose: NDArray[np.float64], k: NDArray[np.float64]
             ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    cam = points @ invert_pose(pose)[:3, :3].T + invert_pose(pose)[:3, 3]
    z = cam[:, 2]
    uv = (cam[:, :2] / np.where(np.abs(z) < 1e-9, 1e-9, z)[:, None]) * [k[0, 0], k[1, 1]] + k[:2, 2]
    return uv, z


def patch_points(model: SparseModel, images: Sequence[NDArray[np.uint8]], ref: int, other: int,
                 options: DenseOptions) -> DensePoints | None:
    """The paper's triangle patches for one pair (``ref`` image, ``other`` image)."""
    ids_a, uv_a = model.observations[ref]
    ids_b = model.observations[other][0]
    common, where, _ = np.intersect1d(ids_a, ids_b, return_indices=True)
    if len(common) < 3:
        return None
    uv = uv_a[where]
    xyz = model.points[common]
    try:
        tri = Delaunay(uv)
    except Exception:  # noqa: BLE001 - qhull raises its own error type on degenerate input
        return None
    simplices = tri.simplices
    a, b, c = (xyz[simplices[:, i]] for i in range(3))
    normal = np.cross(b - a, c - a)
    length = np.linalg.norm(normal, axis=1)
    edges = np.stack([np.linalg.norm(b - a, axis=1), np.linalg.norm(c - b, axis=1),
                      np.linalg.norm(a - c, axis=1)], 1).max(1)
    normal = normal / np.maximum(length, 1e-15)[:, None]
    centroid = (a + b + c) / 3
    centre_a = model.poses[ref, :3, 3]
    centre_b = model.poses[other, :3, 3]
    to_a = centre_a - centroid
    flip = np.einsum("ij,ij->i", normal, to_a) < 0
    normal[flip] *= -1
    cos_a = np.einsum("ij,ij->i", normal, to_a) / np.linalg.norm(to_a, axis=1)
    to_b = centre_b - centroid
    cos_b = np.einsum("ij,ij->i", normal, to_b) / np.linalg.norm(to_b, axis=1)
    good = ((edges <= options.max_edge * np.linalg.norm(to_a, axis=1)) & (length > 1e-12)
            & (cos_a >= np.cos(options.max_slant))
            & (cos_b >= np.cos(options.max_slant)))
    if not good.any():
        return None
    k = model.intrinsics.matrix
    h, w = model.intrinsics.height, model.intrinsics.width
    lo = np.floor(uv.min(0)).astype(int).clip(0, [w - 1, h - 1])
    hi = np.ceil(uv.max(0)).astype(int).clip(0, [w - 1, h - 1])
    us, vs = np.meshgrid(np.arange(lo[0], hi[0] + 1), np.arange(lo[1], hi[1] + 1))
    pix = np.stack([us.ravel(), vs.ravel()], 1).astype(np.float64)
    simplex = tri.find_simplex(pix)
    inside = simplex >= 0
    inside[inside] = good[simplex[inside]]
    pix, simplex = pix[inside], simplex[inside]
    if len(pix) == 0:
        return None
    rot_a = model.poses[ref, :3, :3]
    rays = np.column_stack([(pix[:, 0] - k[0, 2]) / k[0, 0], (pix[:, 1] - k[1, 2]) / k[1, 1],
                            np.ones(len(pix))]) @ rot_a.T
    n = normal[simplex]
    depth = (np.einsum("ij,ij->i", n, centroid[simplex] - centre_a)
             / np.einsum("ij,ij->i", n, rays))
    world = centre_a + depth[:, None] * rays
    uv_b, z_b = _project(world, model.poses[other], k)
    gray_a = _gray(images[ref])
    gray_b = _gray(images[other])
    sample_b = cv2.remap(gray_b, uv_b[:, 0].astype(np.float32).reshape(-1, 1),
                         uv_b[:, 1].astype(np.float32).reshape(-1, 1), cv2.INTER_LINEAR,
                         borderMode=cv2.BORDER_CONSTANT, borderValue=-1.0).ravel()
    sample_a = gray_a[pix[:, 1].astype(int), pix[:, 0].astype(int)]
    valid = (depth > 0) & (z_b > 0) & (sample_b >= 0)
    ncc = _ncc_by_label(sample_a, sample_b, simplex, valid, len(simplices))
    keep = valid & (ncc[simplex] >= options.min_ncc)
    on_grid = (pix[:, 0] % options.step == 0) & (pix[:, 1] % options.step == 0)
    keep &= on_grid
    if not keep.any():
        return None
    return DensePoints(world[keep], n[keep], np.full(int(keep.sum()), ref, np.int64))


def _ncc_by_label(x: NDArray[np.float32], y: NDArray[np.float32], label: NDArray[np.int64],
                  valid: NDArray[np.bool_], count: int) -> NDArray[np.float64]:
    """Normalised cross-correlation of x and y within each label (−1 where undefined)."""
    wgt = valid.astype(np.float64)
    xs, ys = x * wgt, y * wgt
    num = np.bincount(label, wgt, count)
    sx, sy = np.bincount(label, xs, count), np.bincount(label, ys, count)
    sxx, syy = np.bincount(label, xs * x, count), np.bincount(label, ys * y, count)
    sxy = np.bincount(label, xs * y, count)
    with np.errstate(invalid="ignore", divide="ignore"):
        cov = sxy - sx * sy / num
        var = (sxx - sx**2 / num) * (syy - sy**2 / num)
        ncc = cov / np.sqrt(var)
    ncc[~np.isfinite(ncc) | (num < 6)] = -1.0
    return ncc


def _refocused(p2: NDArray[np.float64], focal: float, rect_points: NDArray[np.float64],
               size: tuple[int, int]
               ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Rectified projections (P1, P2) and the disparity-to-depth matrix Q at the images'
    own `focal` length (px), centred on `rect_points` (rectified frame of the first view).

    Why: OpenCV's rectification with alpha = 0 zooms into the region both rectified
    images cover; for two views turned far apart about their optical axes (the wrist's
    roll differs between the orbit's views) that region is small and the zoom tens of
    times, which leaves the object outside the matched window."""
    tx = float(p2[0, 3] / p2[0, 0])  # baseline along rectified x, in units of the focal
    centre = np.median(rect_points[:, :2] / rect_points[:, 2:3], axis=0)
    cx, cy = size[0] / 2 - focal * centre[0], size[1] / 2 - focal * centre[1]
    p1 = np.array([[focal, 0.0, cx, 0.0], [0.0, focal, cy, 0.0], [0.0, 0.0, 1.0, 0.0]])
    p2 = p1.copy()
    p2[0, 3] = focal * tx
    q = np.array([[1.0, 0.0, 0.0, -cx], [0.0, 1.0, 0.0, -cy], [0.0, 0.0, 0.0, focal],
                  [0.0, 0.0, -1.0 / tx, 0.0]])
    return p1, p2, q


_QUARTER = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
"""turned_from_camera: the camera of an image turned a quarter clockwise (OpenCV axes)."""


def _quarter_turned(model: SparseModel, images: Images, ref: int,
                    other: int, options: DenseOptions, focus: Focus | None
                    ) -> DensePoints | None:
    """:func:`sgbm_points` of the pair in both images turned a quarter clockwise (pixel
    (u, v) → (H−1−v, u); the camera turned with them): a vertical baseline becomes
    horizontal. Points and normals are in the world frame either way; the depth map of
    ``ref`` is turned back."""
    k = model.intrinsics
    turned_k = type(k)(k.height, k.width, k.fy, k.fx, k.height - 1 - k.cy, k.cx)
    poses = model.poses.copy()
    poses[:, :3, :3] = model.poses[:, :3, :3] @ _QUARTER.T
    turned_model = replace(model, intrinsics=turned_k, poses=poses)
    turned_images = {i: np.ascontiguousarray(cv2.rotate(images[i], cv2.ROTATE_90_CLOCKWISE))
                     for i in (ref, other)}
    part = sgbm_points(turned_model, turned_images, ref, other, options, focus, turned=True)
    if part is None:
        return None
    depths = {v: np.ascontiguousarray(cv2.rotate(d, cv2.ROTATE_90_COUNTERCLOCKWISE))
              for v, d in part.depths.items()}
    return DensePoints(part.points, part.normals, part.view, depths)


def sgbm_points(model: SparseModel, images: Images, ref: int, other: int,
                options: DenseOptions, focus: Focus | None = None, turned: bool = False,
                swapped: bool = False) -> DensePoints | None:
    """Rectified StereoSGBM for one pair; points of the ``ref`` image with gradient normals
    (of ``other`` when the partner lies left of it after rectification). A vertical
    baseline is matched in images turned a quarter (:func:`_quarter_turned`).

    ``focus`` (centre (3,), radius, m): only the part of the rectified pair where the
    sparse points inside that ball project is matched, over their disparity range."""
    k = model.intrinsics.matrix
    size = (model.intrinsics.width, model.intrinsics.height)
    b_from_a = invert_pose(model.poses[other]) @ model.poses[ref]
    zeros = np.zeros(5)
    r1, r2, p1, p2, q, _, _ = cv2.stereoRectify(k, zeros, k, zeros, size, b_from_a[:3, :3].copy(),
                                                b_from_a[:3, 3].reshape(3, 1).copy(), alpha=0,
                                                flags=cv2.CALIB_ZERO_DISPARITY)
    if abs(p2[0, 3]) < 1e-12 or abs(p2[1, 3]) > 1e-6 * abs(p2[0, 3]) + 1e-9:
        # a vertical baseline (views above one another, as a wrist moved in elevation
        # takes them): the same pair in images turned a quarter, where it is horizontal
        return None if turned else _quarter_turned(model, images, ref, other, options, focus)
    if p2[0, 3] > 0:  # the partner is on the left after rectification: swap the roles
        return None if swapped else sgbm_points(model, images, other, ref, options, focus,
                                                turned, swapped=True)
    common = np.intersect1d(model.observations[ref][0], model.observations[other][0])
    if focus is not None:
        near = np.linalg.norm(model.points[common] - focus[0], axis=1) <= focus[1]
        common = common[near]
    if len(common) < 10:
        return None
    cam_a = model.points[common] @ invert_pose(model.poses[ref])[:3, :3].T \
        + invert_pose(model.poses[ref])[:3, 3]
    rect_a = cam_a @ r1.T
    rect_b = cam_a @ b_from_a[:3, :3].T @ r2.T + (r2 @ b_from_a[:3, 3])
    if not 0.8 <= p1[0, 0] / k[0, 0] <= 1.25:
        p1, p2, q = _refocused(p2, float(k[0, 0]), rect_a, size)
    x_a = p1[0, 0] * rect_a[:, 0] / rect_a[:, 2] + p1[0, 2]
    y_a = p1[1, 1] * rect_a[:, 1] / rect_a[:, 2] + p1[1, 2]
    expected = x_a - (p2[0, 0] * rect_b[:, 0] / rect_b[:, 2] + p2[0, 2])
    low, high = np.percentile(expected, [2, 98])
    min_disp = int(np.floor(low / 16.0) * 16) - 16
    num_disp = int(np.ceil((high - min_disp + 16) / 16.0) * 16)
    block = options.block
    # the window of the left image to match (all of it without a focus) and the shift of
    # the right image's window, so that the search starts at disparity 0 inside the crop
    x0, x1, y0, y1 = 0, size[0], 0, size[1]
    if focus is not None:
        margin = 24
        x0 = int(np.clip(np.percentile(x_a, 1) - margin, 0, size[0]))
        x1 = int(np.clip(np.percentile(x_a, 99) + margin, 0, size[0]))
        y0 = int(np.clip(np.percentile(y_a, 1) - margin, 0, size[1]))
        y1 = int(np.clip(np.percentile(y_a, 99) + margin, 0, size[1]))
    shift = int(np.clip(min_disp, x1 - size[0], x0))
    room = (x1 - x0) - block - (min_disp - shift)  # SGBM needs the search range inside
    num_disp = min(num_disp, int(np.floor(room / 16.0) * 16))
    if num_disp < 16 or y1 - y0 < 2 * block:
        return None
    maps_a = cv2.initUndistortRectifyMap(k, zeros, r1, p1, size, cv2.CV_32FC1)
    maps_b = cv2.initUndistortRectifyMap(k, zeros, r2, p2, size, cv2.CV_32FC1)
    maps_a = tuple(m[y0:y1, x0:x1] for m in maps_a)
    maps_b = tuple(m[y0:y1, x0 - shift:x1 - shift] for m in maps_b)
    left = cv2.remap(_gray(images[ref]).astype(np.uint8), *maps_a, cv2.INTER_LINEAR)
    right = cv2.remap(_gray(images[other]).astype(np.uint8), *maps_b, cv2.INTER_LINEAR)
    matcher = cv2.StereoSGBM_create(minDisparity=min_disp - shift, numDisparities=num_disp,
                                    blockSize=block, P1=8 * block * block,
                                    P2=options.smoothness * block * block,
                                    uniquenessRatio=options.uniqueness, speckleWindowSize=100,
                                    speckleRange=2,
                                    disp12MaxDiff=1, mode=cv2.STEREO_SGBM_MODE_SGBM)
    disparity = np.full((size[1], size[0]), min_disp - 1.0, np.float32)
    disparity[y0:y1, x0:x1] = matcher.compute(left, right).astype(np.float32) / 16.0 + shift
    cloud = cv2.reprojectImageTo3D(disparity, q)
    valid = disparity > min_disp
    valid &= np.isfinite(cloud).all(2)
    depth = _depth_map(cloud[valid].astype(np.float64) @ r1, model.intrinsics.matrix,
                       model.intrinsics.width, model.intrinsics.height, options.depth_scale)
    weight = cv2.blur(valid.astype(np.float32), (7, 7))
    smooth = cv2.blur(np.where(valid[..., None], cloud, 0).astype(np.float32), (7, 7))
    smooth /= np.maximum(weight, 1e-6)[..., None]
    valid &= weight > 0.999  # normals only where the whole window holds valid points
    du = np.gradient(smooth, axis=1)
    dv = np.gradient(smooth, axis=0)
    normal = np.cross(du, dv)
    length = np.linalg.norm(normal, axis=2)
    ok = valid & np.isfinite(cloud).all(2) & (length > 0)
    grid = np.zeros_like(ok)
    grid[:: options.step, :: options.step] = True
    ok &= grid
    pts_rect = cloud[ok].astype(np.float64)
    nrm_rect = normal[ok].astype(np.float64) / length[ok][:, None]
    if len(pts_rect) == 0:
        return None
    world_from_rect = model.poses[ref].copy()
    world_from_rect[:3, :3] = model.poses[ref, :3, :3] @ r1.T
    pts = pts_rect @ world_from_rect[:3, :3].T + world_from_rect[:3, 3]
    nrm = nrm_rect @ world_from_rect[:3, :3].T
    to_cam = model.poses[ref, :3, 3] - pts
    flip = np.einsum("ij,ij->i", nrm, to_cam) < 0
    nrm[flip] *= -1
    slant = np.einsum("ij,ij->i", nrm, to_cam) / np.linalg.norm(to_cam, axis=1)
    keep = slant >= np.cos(options.max_slant)
    return DensePoints(pts[keep], nrm[keep], np.full(int(keep.sum()), ref, np.int64),
                       {ref: depth})


def _depth_map(points_cam: NDArray[np.float64], k: NDArray[np.float64], width: int,
               height: int, scale: float) -> NDArray[np.float32]:
    """Nearest depth (m) per cell of a ``scale``-sized image of camera-frame points."""
    w, h = max(1, round(width * scale)), max(1, round(height * scale))
    depth = np.full(h * w, np.inf, np.float32)
    z = points_cam[:, 2]
    front = z > 1e-6
    u = ((k[0, 0] * points_cam[front, 0] / z[front] + k[0, 2] + 0.5) * scale).astype(np.int64)
    v = ((k[1, 1] * points_cam[front, 1] / z[front] + k[1, 2] + 0.5) * scale).astype(np.int64)
    inside = (u >= 0) & (u < w) & (v >= 0) & (v < h)
    np.minimum.at(depth, v[inside] * w + u[inside], z[front][inside].astype(np.float32))
    return depth.reshape(h, w)


def densify(model: SparseModel, images: Sequence[NDArray[np.uint8]],
            options: DenseOptions = DenseOptions(), progress: Progress | None = None,
            focus: Focus | None = None) -> DensePoints:
    """Dense oriented points of the scene seen by ``model``'s registered views (with
    ``focus``, of the part of the images where that ball is; the ``sgbm`` method only);
    empty arrays when nothing could be reconstructed."""
    one = patch_points if options.method == "patches" else sgbm_points
    pairs = view_pairs(model, options.neighbours, options.min_baseline_angle)
    if options.method == "sgbm":  # a rectified pair gives the points of one of its views
        pairs = list({frozenset(p): p for p in reversed(pairs)}.values())[::-1]
    parts = []
    with ThreadPoolExecutor(max(1, options.workers)) as pool:
        extra = (focus,) if options.method == "sgbm" else ()
        running = [pool.submit(one, model, images, ref, other, options, *extra)
                   for ref, other in pairs]
        for count, future in enumerate(running, 1):
            part = future.result()
            if part is not None:
                parts.append(part)
            if progress is not None:
                progress(f"dense {count}/{len(pairs)}")
    if not parts:
        return DensePoints(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, np.int64))
    depths: dict[int, NDArray[np.float32]] = {}
    for part in parts:
        for view, depth in part.depths.items():
            depths[view] = depth if view not in depths else np.minimum(depths[view], depth)
    return DensePoints(np.concatenate([p.points for p in parts]),
                       np.concatenate([p.normals for p in parts]),
                       np.concatenate([p.view for p in parts]), depths)
