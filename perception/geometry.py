"""Camera values shared by the whole perception pipeline: pinhole intrinsics and poses.

Conventions (used by every module of ``perception`` and by ``sim_stubs``)
---------------------------------------------------------------------------
- Camera axes are OpenCV's: +z forward (optical axis), +x right, +y down.
- A pose is a 4×4 homogeneous ``world_from_camera`` matrix (metres): its columns are the
  camera axes expressed in the world frame, its last column the camera centre.
- Pixel coordinates are OpenCV's: the centre of the first pixel is at (0, 0); ``cx, cy``
  are in that convention. COLMAP puts that centre at (0.5, 0.5): the conversion lives in
  :meth:`CameraIntrinsics.colmap_params` and nowhere else.
- The world frame is REP-103 (z up); the table top is the plane z = 0 in the simulator.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray


class InputError(ValueError):
    """Malformed camera or pose input; the message names the problem."""


@dataclass(frozen=True)
class CameraIntrinsics:
    """OpenCV pinhole camera without distortion: image size (px), focal lengths and
    principal point (px, first pixel centre at (0, 0))."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 8:
                raise InputError(f"camera {name} must be an integer of at least 8, got {value!r}")
        for name in ("fx", "fy", "cx", "cy"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float | np.floating):
                raise InputError(f"camera {name} must be a number, got {value!r}")
            if not np.isfinite(value):
                raise InputError(f"camera {name} must be finite, got {value!r}")
        if self.fx <= 0 or self.fy <= 0:
            raise InputError(f"focal lengths must be positive, got fx={self.fx}, fy={self.fy}")

    @staticmethod
    def default(width: int = 640, height: int = 480, fovy: float = np.radians(50.0)
                ) -> CameraIntrinsics:
        """Square pixels, principal point at the image centre, vertical field of view (rad)."""
        if not 0 < fovy < np.pi:
            raise InputError(f"vertical field of view must be in (0, π) rad, got {fovy!r}")
        f = 0.5 * height / np.tan(fovy / 2)
        return CameraIntrinsics(width, height, float(f), float(f),
                                (width - 1) / 2.0, (height - 1) / 2.0)

    @property
    def matrix(self) -> NDArray[np.float64]:
        """The 3×3 calibration matrix K (OpenCV pixel convention)."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def colmap_params(self) -> str:
        """``fx,fy,cx,cy`` for COLMAP's PINHOLE model (pixel centres at 0.5)."""
        return f"{self.fx!r},{self.fy!r},{self.cx + 0.5!r},{self.cy + 0.5!r}"

    def scaled(self, factor: float) -> CameraIntrinsics:
        """The same camera for an image resized by ``factor`` (pixel centres kept exact)."""
        w, h = round(self.width * factor), round(self.height * factor)
        return CameraIntrinsics(w, h, self.fx * factor, self.fy * factor,
                                (self.cx + 0.5) * factor - 0.5, (self.cy + 0.5) * factor - 0.5)

    def to_json(self) -> dict[str, float | int]:
        """The CAMERA.json object of docs/interfaces.md."""
        return {"width": self.width, "height": self.height, "fx": self.fx, "fy": self.fy,
                "cx": self.cx, "cy": self.cy}

    @staticmethod
    def from_json(data: Any) -> CameraIntrinsics:
        """Parse a CAMERA.json object; :class:`InputError` names a missing or bad key."""
        if not isinstance(data, Mapping):
            raise InputError("camera file must hold a JSON object")
        missing = [k for k in ("width", "height", "fx", "fy", "cx", "cy") if k not in data]
        if missing:
            raise InputError(f"camera file lacks {', '.join(missing)}")
        w, h = data["width"], data["height"]
        if isinstance(w, float) and w.is_integer():
            w = int(w)
        if isinstance(h, float) and h.is_integer():
            h = int(h)
        return CameraIntrinsics(w, h, data["fx"], data["fy"], data["cx"], data["cy"])


def as_pose(matrix: ArrayLike, name: str = "pose") -> NDArray[np.float64]:
    """Validate a 4×4 rigid transform (rotation orthonormal within 1e-4, det +1)."""
    try:
        t = np.asarray(matrix, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"{name} is not a numeric 4×4 matrix") from None
    if t.shape != (4, 4) or not np.isfinite(t).all():
        raise InputError(f"{name} must be a finite 4×4 matrix, got shape {t.shape}")
    r = t[:3, :3]
    if (not np.allclose(r @ r.T, np.eye(3), atol=1e-4) or np.linalg.det(r) < 0
            or not np.allclose(t[3], [0, 0, 0, 1])):
        raise InputError(f"{name} is not a rigid transform (rotation not orthonormal)")
    return t


def as_views(images: Sequence[ArrayLike], camera: CameraIntrinsics, poses: ArrayLike,
             table_z: float, what: str, views: tuple[int, int]) -> NDArray[np.float64]:
    """Validate wrist views for a fit against the table: ``camera`` an intrinsics,
    ``table_z`` a finite height (m), ``views`` (min, max) images of ``camera``'s size
    (H×W×3 uint8 RGB), one rigid world_from_camera pose each; ``what`` names the fit in
    the messages. The poses as a (V,4,4) array."""
    if not isinstance(camera, CameraIntrinsics):
        raise InputError("camera must be a perception.geometry.CameraIntrinsics")
    if not (isinstance(table_z, (int, float)) and not isinstance(table_z, bool)
            and math.isfinite(table_z)):
        raise InputError(f"table_z must be a finite height (m), got {table_z!r}")
    n = len(images)
    if not views[0] <= n <= views[1]:
        raise InputError(f"{what} takes {views[0]}–{views[1]} views, got {n}")
    try:
        stack = np.asarray(poses, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError("poses must be numeric (V,4,4) world_from_camera matrices") from None
    if stack.ndim != 3 or stack.shape[1:] != (4, 4):
        raise InputError(f"poses must be (V,4,4) world_from_camera, got shape {stack.shape}")
    if len(stack) != n:
        raise InputError(f"{n} images but {len(stack)} poses: the poses must be one per view")
    for i, pose in enumerate(stack):
        as_pose(pose, f"pose of view {i}")
    for i, image in enumerate(images):
        image = np.asarray(image)
        if image.shape != (camera.height, camera.width, 3) or image.dtype != np.uint8:
            raise InputError(f"view {i} is {image.shape} {image.dtype}, expected "
                             f"{camera.height}×{camera.width}×3 uint8 RGB")
    return stack


def invert_pose(pose: NDArray[np.float64]) -> NDArray[np.float64]:
    """The inverse of a rigid 4×4 transform (also works on (N,4,4) stacks)."""
    r = pose[..., :3, :3]
    t = pose[..., :3, 3]
    out = np.zeros_like(pose)
    rt = np.swapaxes(r, -1, -2)
    out[..., :3, :3] = rt
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", rt, t)
    out[..., 3, 3] = 1.0
    return out


def look_at(eye: ArrayLike, target: ArrayLike, up: ArrayLike = (0.0, 0.0, 1.0)
            ) -> NDArray[np.float64]:
    """world_from_camera (OpenCV axes) of cameras at ``eye`` (N×3 or 3) looking at ``target``.

    The image's x axis is horizontal (perpendicular to ``up``), its y axis points down.
    A view straight along ``up`` is ill-posed and raises :class:`InputError`.
    """
    eye = np.atleast_2d(np.asarray(eye, dtype=np.float64))
    forward = np.asarray(target, dtype=np.float64) - eye
    forward /= np.linalg.norm(forward, axis=1, keepdims=True)
    right = np.cross(forward, np.asarray(up, dtype=np.float64))
    norm = np.linalg.norm(right, axis=1, keepdims=True)
    if (norm < 1e-9).any():
        raise InputError("camera looks along the up direction: its roll is undefined")
    right /= norm
    down = np.cross(forward, right)
    poses = np.tile(np.eye(4), (eye.shape[0], 1, 1))
    poses[:, :3, 0], poses[:, :3, 1], poses[:, :3, 2], poses[:, :3, 3] = right, down, forward, eye
    return poses


def rotation_about(axis: ArrayLike, angle: float) -> NDArray[np.float64]:
    """Rotation matrix for ``angle`` (rad) about ``axis`` (Rodrigues)."""
    a = np.asarray(axis, dtype=np.float64)
    a = a / np.linalg.norm(a)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * (k @ k)


def perturb_poses(poses: NDArray[np.float64], position_sigma: float, angle_sigma: float,
                  rng: np.random.Generator) -> NDArray[np.float64]:
    """Poses with arm-like errors: each centre moved by N(0, σ_p) per axis (m), each
    orientation turned about a random axis by N(0, σ_a) (rad)."""
    out = np.array(poses, dtype=np.float64, copy=True)
    for pose in out:
        pose[:3, 3] += rng.normal(0.0, position_sigma, 3)
        turn = rotation_about(rng.normal(size=3), rng.normal(0.0, angle_sigma))
        pose[:3, :3] = turn @ pose[:3, :3]
    return out
