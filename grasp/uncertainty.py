"""E_r: the hand-pose error after the base has driven to a stop pose η (docs/f3.md).

Frames (REP-103/105): the object model (the planner's cloud) is in ``map``; the base's
pose η = (x, y, θ) is base_link in map; the arm's base frame A (for the Katana: on the
joint-1 axis at the shoulder height, z up) sits at the fixed ``base_from_arm`` on the
base. A grasp pose G (docs/method.md §5, 4×4 in map) is reached by the arm at
``arm_from_grasp = inv(map_from_base(η) · base_from_arm) · G``.

Error model, a Gaussian over e = (δx, δy, δθ, δox, δoy, δoz):
- (δx, δy, δθ): where the base truly stops relative to η (m, m, rad; map frame), the
  covariance the base's EKF predicts at η;
- (δox, δoy, δoz): the error of the object model's position in map (m), e.g. from the
  base's uncertainty while the model was built.
The true grasp in the true arm frame is ``inv(map_from_base(η ⊕ δ) · base_from_arm) ·
Trans(δo) · G`` — what the arm must reach instead of the nominal pose.

Everything here is arm-agnostic and pure (numpy); an arm's F3 term (e.g.
hardware/katana/reach.py) turns these poses into joint corrections.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]

__all__ = [
    "PlaneFit",
    "Stance",
    "check_covariance",
    "hand_error_covariance",
    "hand_error_jacobian",
    "planar_of",
    "planar_pose",
    "planar_poses",
    "rotation_angle",
    "sigma_offsets",
    "to_approach_plane",
    "true_grasps_in_arm",
]


def planar_pose(x: float, y: float, theta: float, z: float = 0.0) -> Array:
    """4×4 pose of a frame at (x, y, z) m turned by ``theta`` rad about z."""
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s, 0.0, x], [s, c, 0.0, y], [0.0, 0.0, 1.0, z], [0.0, 0.0, 0.0, 1.0]])


def planar_poses(eta: ArrayLike) -> Array:
    """(…, 4, 4) planar poses of (…, 3) arrays (x, y, θ) (m, rad)."""
    eta = np.asarray(eta, dtype=np.float64)
    c, s = np.cos(eta[..., 2]), np.sin(eta[..., 2])
    out = np.zeros(eta.shape[:-1] + (4, 4))
    out[..., 0, 0], out[..., 0, 1], out[..., 1, 0], out[..., 1, 1] = c, -s, s, c
    out[..., 0, 3], out[..., 1, 3] = eta[..., 0], eta[..., 1]
    out[..., 2, 2] = out[..., 3, 3] = 1.0
    return out


def planar_of(pose: ArrayLike) -> Array:
    """(x, y, θ) of a 4×4 pose: its position's x, y and the heading of its x axis (rad)."""
    t = np.asarray(pose, dtype=np.float64)
    return np.array([t[0, 3], t[1, 3], math.atan2(t[1, 0], t[0, 0])])


def rotation_angle(rotation: ArrayLike) -> Array:
    """Angle (rad, in [0, π]) of rotation matrices (…, 3, 3) (or the rotation block of
    (…, 4, 4) poses)."""
    r = np.asarray(rotation, dtype=np.float64)[..., :3, :3]
    return np.arccos(np.clip((np.trace(r, axis1=-2, axis2=-1) - 1) / 2, -1.0, 1.0))


def check_covariance(cov: ArrayLike, size: int, name: str) -> Array:
    """``cov`` as a finite, symmetric, positive semi-definite size×size array, or one
    ValueError naming ``name`` and what is wrong."""
    c = np.asarray(cov, dtype=np.float64)
    if c.shape != (size, size):
        raise ValueError(f"{name} must be {size}×{size}, got shape {c.shape}")
    if not np.isfinite(c).all():
        raise ValueError(f"{name} holds NaN or infinity")
    if not np.allclose(c, c.T, atol=1e-12, rtol=1e-9):
        raise ValueError(f"{name} is not symmetric")
    if np.linalg.eigvalsh(0.5 * (c + c.T)).min() < -1e-12 * max(1.0, float(np.abs(c).max())):
        raise ValueError(f"{name} is not positive semi-definite")
    return 0.5 * (c + c.T)


@dataclass(frozen=True, eq=False)
class Stance:
    """A base stop pose with its uncertainty: everything E_r is made of.

    ``eta``: base_link (x, y, θ) in map (m, rad). ``base_from_arm``: the arm's base frame
    on the robot (4×4, m). ``base_covariance``: 3×3 over (x, y, θ) in map (m², m·rad,
    rad²), the EKF's prediction at η. ``model_covariance``: 3×3 of the object model's
    position in map (m²).
    """

    eta: Array
    base_from_arm: Array
    base_covariance: Array = field(default_factory=lambda: np.zeros((3, 3)))
    model_covariance: Array = field(default_factory=lambda: np.zeros((3, 3)))

    def __post_init__(self) -> None:
        eta = np.asarray(self.eta, dtype=np.float64).reshape(-1)
        if eta.shape != (3,) or not np.isfinite(eta).all():
            raise ValueError(f"eta must be three finite numbers (x, y, theta), got {self.eta!r}")
        mount = np.asarray(self.base_from_arm, dtype=np.float64)
        if mount.shape != (4, 4) or not np.isfinite(mount).all():
            raise ValueError("base_from_arm must be a finite 4×4 matrix")
        if not np.allclose(mount[:3, :3].T @ mount[:3, :3], np.eye(3), atol=1e-9):
            raise ValueError("base_from_arm must be a rigid transform")
        object.__setattr__(self, "eta", eta)
        object.__setattr__(self, "base_from_arm", mount)
        object.__setattr__(self, "base_covariance",
                           check_covariance(self.base_covariance, 3, "base_covariance"))
        object.__setattr__(self, "model_covariance",
                           check_covariance(self.model_covariance, 3, "model_covariance"))

    @property
    def map_from_arm(self) -> Array:
        """The arm's base frame in map at the nominal η (4×4)."""
        return planar_pose(*self.eta) @ self.base_from_arm

    @property
    def error_covariance(self) -> Array:
        """6×6 covariance of e = (δx, δy, δθ, δox, δoy, δoz)."""
        out = np.zeros((6, 6))
        out[:3, :3], out[3:, 3:] = self.base_covariance, self.model_covariance
        return out

    def with_covariance(self, base_covariance: ArrayLike) -> Stance:
        """The same stance with another base covariance (e.g. after an EKF update)."""
        return Stance(self.eta, self.base_from_arm, np.asarray(base_covariance),
                      self.model_covariance)


def sigma_offsets(cov: ArrayLike, spread: float = 2.0) -> tuple[Array, float]:
    """Symmetric sigma points of zero-mean Gaussians: ±``spread``·√λ·v along each
    principal axis (λ, v) of each covariance (…, n, n), as offsets (…, 2n, n), and the
    weight w of each point.

    With these weights Σ w·f(e_i)² is the exact second moment E[f(e)²] of any linear f,
    whatever the spread: w = 1 / (2 spread²). Axes of zero variance give zero offsets, so a
    zero covariance leaves every point on the nominal pose: F3 is then exactly the
    fixed-base value.
    """
    c = np.asarray(cov, dtype=np.float64)
    if not (math.isfinite(spread) and spread > 0):
        raise ValueError(f"spread must be a positive number of σ, got {spread!r}")
    lam, vec = np.linalg.eigh(0.5 * (c + np.swapaxes(c, -1, -2)))
    axes = np.swapaxes(vec * np.sqrt(np.clip(lam, 0.0, None))[..., None, :], -1, -2) * spread
    return np.concatenate([axes, -axes], axis=-2), 1.0 / (2.0 * spread**2)


def true_grasps_in_arm(grasps: ArrayLike, eta: ArrayLike, base_from_arm: ArrayLike,
                       offsets: ArrayLike) -> Array:
    """The arm-frame poses (M, S, 4, 4) the hand must reach for grasps (M, 4, 4, map)
    planned with the base at ``eta`` (M, 3) when the errors are ``offsets`` (M, S, 6) =
    (δx, δy, δθ, δox, δoy, δoz) (exact, not linearised)."""
    g = np.asarray(grasps, dtype=np.float64)
    e = np.asarray(offsets, dtype=np.float64)
    base = planar_poses(np.asarray(eta, dtype=np.float64)[:, None] + e[..., :3])
    arm_from_map = np.linalg.inv(base @ np.asarray(base_from_arm, dtype=np.float64))
    shifted = np.broadcast_to(g[:, None], e.shape[:2] + (4, 4)).copy()
    shifted[..., :3, 3] += e[..., 3:]
    return arm_from_map @ shifted


def hand_error_jacobian(grasps: ArrayLike, stance: Stance) -> Array:
    """A (N, 6, 6): the hand-pose error ξ = (δp, δφ) in the arm frame (δp of the grasp
    origin in m, δφ a rotation vector in rad, R_true = exp([δφ]) R) per unit error e, to
    first order at e = 0."""
    g = np.asarray(grasps, dtype=np.float64)
    map_from_arm = stance.map_from_arm
    r_t = map_from_arm[:3, :3].T
    lever = g[:, :3, 3] - np.array([stance.eta[0], stance.eta[1], 0.0])
    up = np.array([0.0, 0.0, 1.0])
    out = np.zeros((len(g), 6, 6))
    out[:, :3, 0] = -r_t[:, 0]
    out[:, :3, 1] = -r_t[:, 1]
    out[:, :3, 2] = -(np.cross(up, lever) @ r_t.T)
    out[:, :3, 3:] = r_t
    out[:, 3:, 2] = -(r_t @ up)
    return out


def hand_error_covariance(grasps: ArrayLike, stance: Stance) -> Array:
    """E_r (N, 6, 6): covariance of the hand-pose error ξ = (δp, δφ) in the arm frame
    (m², m·rad, rad²), first order: A Σ_e Aᵀ with A from :func:`hand_error_jacobian`."""
    a = hand_error_jacobian(grasps, stance)
    return a @ stance.error_covariance @ a.transpose(0, 2, 1)


@dataclass(frozen=True, eq=False)
class PlaneFit:
    """Grasp poses turned into the approach plane (see :func:`to_approach_plane`)."""

    poses: Array
    ok: NDArray[np.bool_]
    reaim: Array
    """Rotation about the closing axis x (rad): keeps both pads on their contacts."""
    tilt: Array
    """Residual turn of the hand off the planned pose (rad), where re-aiming was too far."""


def _unit(v: Array) -> tuple[Array, Array]:
    n = np.linalg.norm(v, axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return v / n[..., None], n


def _rotate(v: Array, axis: Array, angle: Array) -> Array:
    """Rodrigues: v turned by ``angle`` about unit ``axis`` (broadcast over …)."""
    c, s = np.cos(angle)[..., None], np.sin(angle)[..., None]
    dot = np.einsum("...i,...i->...", axis, v)[..., None]
    return v * c + np.cross(axis, v) * s + axis * dot * (1 - c)


def to_approach_plane(poses: ArrayLike, reaim_limit: float, tilt_limit: float) -> PlaneFit:
    """Turn arm-frame grasp poses (…, 4, 4) so that the approach z lies in the vertical
    plane through the arm's z axis and the grasp origin (a 5-DOF arm's only approaches).

    First choice: turn the hand by the smallest rotation that puts z in the plane (the
    pads tilt on the object by that angle, which their sponge takes up), if ≤
    ``tilt_limit`` (rad): the smallest change, continuous in the error. Otherwise rotate
    about the closing axis x (both pads stay on their contacts, the approach changes) by
    the smaller of the two angles that put z in the plane, if ≤ ``reaim_limit`` (rad).
    Otherwise ``ok`` is False. A pose whose approach lies in the plane is unchanged.
    """
    h = np.array(poses, dtype=np.float64)
    p, x, z = h[..., :3, 3], h[..., :3, 0], h[..., :3, 2]
    n_v, r = _unit(np.stack([-p[..., 1], p[..., 0], np.zeros_like(p[..., 0])], axis=-1))
    on_axis = r < 1e-9
    n_v = np.where(on_axis[..., None], 0.0, n_v)
    d, dn = _unit(np.cross(x, n_v))
    sign = np.where(np.einsum("...i,...i->...", d, z) < 0, -1.0, 1.0)
    z_a = d * sign[..., None]
    cos_a = np.clip(np.einsum("...i,...i->...", z_a, z), -1.0, 1.0)
    reaim = np.where(dn > 1e-9, np.arccos(cos_a), 0.0)
    reaim = np.where(on_axis, 0.0, reaim)
    # smallest turn: z onto its projection in the plane
    z_b, zb_n = _unit(z - np.einsum("...i,...i->...", z, n_v)[..., None] * n_v)
    tilt = np.arccos(np.clip(np.einsum("...i,...i->...", z_b, z), -1.0, 1.0))
    tilt = np.where(on_axis, 0.0, tilt)
    axis, an = _unit(np.cross(z, z_b))
    axis = np.where((an > 1e-12)[..., None], axis, 0.0)
    x_b = _rotate(x, axis, np.where(an > 1e-12, tilt, 0.0))
    use_b = ~on_axis & (zb_n > 1e-9) & (tilt <= tilt_limit)
    use_a = ~use_b & (reaim <= reaim_limit)
    new_z = np.where(use_a[..., None], np.where((dn > 1e-9)[..., None], z_a, z), z_b)
    new_x = np.where(use_a[..., None], x, x_b)
    ok = use_a | use_b
    new_z = np.where(ok[..., None], new_z, z)
    new_x = np.where(ok[..., None], new_x, x)
    h[..., :3, 0], h[..., :3, 1], h[..., :3, 2] = new_x, np.cross(new_z, new_x), new_z
    return PlaneFit(poses=h, ok=ok, reaim=np.where(use_a, reaim, 0.0),
                    tilt=np.where(use_b, tilt, np.where(ok, 0.0, tilt)))
