"""Forward and inverse kinematics of the Katana 6M180 arm (pure functions, SI units).

Frames and conventions
----------------------
Base frame ``B``: KNI's origin, on the joint-1 (base pan) axis at the height of the joint-2
(shoulder) axis; z up, x the direction the arm points at q1 = 0, y = z × x. The arm stands
``ArmModel.base_height`` above its mounting plate (`mount_pose`; poses here are in the base
frame).

Tool frame ``T`` (the grasp frame of docs/method.md §5): origin at the grasp origin, the midpoint
between the pads, ``ArmModel.tool_length`` from the wrist pitch axis along the approach;
z = approach (wrist → tool point); x = closing axis, horizontal and normal to the arm's
vertical plane at wrist roll 0 (x = (−sin q1, cos q1, 0)); y = z × x. Positive wrist roll
q5 turns the hand by −q5 about its z axis (KNI: ψ = −t5).

Joints ``q`` (5,): the ROS convention of katana_description, rad. With q = 0 the arm is
stretched out horizontally along +x (q2 = π/2 points the upper arm straight up). In the
arm's vertical plane the elevation angles above the horizontal are e1 = q2 (upper arm),
e2 = q2 + q3 (forearm), e3 = q2 + q3 − q4 (hand), so that

    ρ = L1 cos e1 + L2 cos e2 + L_tool cos e3,   z = L1 sin e1 + L2 sin e2 + L_tool sin e3,
    p = (ρ cos q1, ρ sin q1, z),

which is KNI's KatanaKinematics6M180 with t1 = q1 + π, t3 = q3 + π, t4 = q4 + π,
t5 = q5 + π (t2 = q2).

The hand has 5 DOF: the approach z must lie in the vertical plane through the base axis
and the tool point. `inverse` returns None (never a nearby different pose) for a pose
that violates it, is out of reach or needs joints outside the limits; every returned
solution is checked by forward kinematics to `POSITION_TOL` m and `ANGLE_TOL` rad.

Poses are 4 × 4 homogeneous matrices ``B_T_T`` (the tool frame in the base frame).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .model import NUM_JOINTS, ArmModel, default_model, wrap_angle

POSITION_TOL = 1e-6  # m
ANGLE_TOL = 1e-6  # rad
_AXIS_EPS = 1e-9  # m / unit vector component: "on the base axis", "vertical"

__all__ = [
    "ANGLE_TOL",
    "POSITION_TOL",
    "approach_plane_normal",
    "forward",
    "forward_batch",
    "inverse",
    "inverse_batch",
    "jacobian",
    "jacobian_batch",
    "mount_pose",
]

F = NDArray[np.float64]


def _model(model: ArmModel | None) -> ArmModel:
    return default_model() if model is None else model


def _parts(q: F, model: ArmModel) -> tuple[F, F, F, F]:
    """Tool position p, approach d, closing axis x and y (each (…, 3)) of joints (…, 5)."""
    l1, l2 = model.segment_lengths[:2]
    lt = model.tool_length
    q1, q2, q3, q4, q5 = np.moveaxis(q, -1, 0)
    e1, e2 = q2, q2 + q3
    e3 = e2 - q4
    c1, s1 = np.cos(q1), np.sin(q1)
    ce3, se3 = np.cos(e3), np.sin(e3)
    rho = l1 * np.cos(e1) + l2 * np.cos(e2) + lt * ce3
    zz = l1 * np.sin(e1) + l2 * np.sin(e2) + lt * se3
    zero = np.zeros_like(c1)
    p = np.stack([rho * c1, rho * s1, zz], axis=-1)
    d = np.stack([ce3 * c1, ce3 * s1, se3], axis=-1)
    v = np.stack([-s1, c1, zero], axis=-1)
    y0 = np.stack([-se3 * c1, -se3 * s1, ce3], axis=-1)
    c5, s5 = np.cos(q5)[..., None], np.sin(q5)[..., None]
    x = c5 * v - s5 * y0
    y = c5 * y0 + s5 * v
    return p, d, x, y


def forward_batch(q: ArrayLike, model: ArmModel | None = None) -> F:
    """Tool poses (N, 4, 4) in the base frame of joint vectors q (N, 5) in rad."""
    qa = np.asarray(q, dtype=float)
    if qa.shape[-1:] != (NUM_JOINTS,):
        raise ValueError(f"q must have shape (..., {NUM_JOINTS}), got {qa.shape}")
    p, d, x, y = _parts(qa, _model(model))
    out = np.zeros(qa.shape[:-1] + (4, 4))
    out[..., :3, 0], out[..., :3, 1], out[..., :3, 2], out[..., :3, 3] = x, y, d, p
    out[..., 3, 3] = 1.0
    return out


def forward(q: ArrayLike, model: ArmModel | None = None) -> F:
    """Tool pose (4, 4) in the base frame of the joint vector q (5,) in rad."""
    qa = np.asarray(q, dtype=float)
    if qa.shape != (NUM_JOINTS,):
        raise ValueError(f"q must have shape ({NUM_JOINTS},), got {qa.shape}")
    return forward_batch(qa, model)


def mount_pose(model: ArmModel | None = None) -> F:
    """Pose (4, 4) of the base frame in the mounting-plate frame (same axes, z up, the
    origin `base_height` m above the plate on the joint-1 axis): p_plate = M @ p_base."""
    out = np.eye(4)
    out[2, 3] = _model(model).base_height
    return out


def approach_plane_normal(points: ArrayLike) -> F:
    """Unit normals (…, 3) of the vertical planes through the base axis and `points`
    (…, 3, base frame, m): the approach axis of a reachable pose is ⊥ to it. NaN for
    points on the base axis (every vertical plane through the axis contains them)."""
    pts = np.asarray(points, dtype=float)
    r = np.hypot(pts[..., 0], pts[..., 1])
    with np.errstate(invalid="ignore", divide="ignore"):
        n = np.stack([-pts[..., 1] / r, pts[..., 0] / r, np.zeros_like(r)], axis=-1)
    n[r < _AXIS_EPS] = np.nan
    return n


def _candidates(poses: F, model: ArmModel) -> F:
    """The up to four analytic IK candidates (N, 4, 5) (two base angles × elbow up/down),
    NaN where the wrist is out of reach; not yet limit- or FK-checked."""
    l1, l2 = model.segment_lengths[:2]
    lt = model.tool_length
    p, zt, xt = poses[:, :3, 3], poses[:, :3, 2], poses[:, :3, 0]
    rxy = np.hypot(p[:, 0], p[:, 1])
    dxy = np.hypot(zt[:, 0], zt[:, 1])
    base = np.where(
        rxy > _AXIS_EPS,
        np.arctan2(p[:, 1], p[:, 0]),
        np.where(dxy > _AXIS_EPS, np.arctan2(zt[:, 1], zt[:, 0]), np.arctan2(-xt[:, 0], xt[:, 1])),
    )
    q1 = wrap_angle(np.stack([base, base + np.pi], axis=1))[:, [0, 0, 1, 1]]  # (N, 4)
    c1, s1 = np.cos(q1), np.sin(q1)
    du = zt[:, None, 0] * c1 + zt[:, None, 1] * s1
    dz = np.broadcast_to(zt[:, None, 2], du.shape)
    e3 = np.arctan2(dz, du)
    ce3, se3 = np.cos(e3), np.sin(e3)
    rho_w = p[:, None, 0] * c1 + p[:, None, 1] * s1 - lt * ce3
    z_w = p[:, None, 2] - lt * se3
    cos3 = (rho_w**2 + z_w**2 - l1**2 - l2**2) / (2 * l1 * l2)
    reach = np.abs(cos3) <= 1.0 + 1e-12
    q3 = np.arccos(np.clip(cos3, -1.0, 1.0)) * np.array([1.0, -1.0, 1.0, -1.0])
    q2 = np.arctan2(z_w, rho_w) - np.arctan2(l2 * np.sin(q3), l1 + l2 * np.cos(q3))
    q4 = q2 + q3 - e3
    # closing axis: x = cos q5 · v − sin q5 · y0 with v, y0 of _parts
    xv = -xt[:, None, 0] * s1 + xt[:, None, 1] * c1
    xy0 = -se3 * (xt[:, None, 0] * c1 + xt[:, None, 1] * s1) + ce3 * xt[:, None, 2]
    q5 = np.arctan2(-xy0, xv)
    cand = wrap_angle(np.stack([q1, q2, q3, q4, q5], axis=-1))
    cand[~reach] = np.nan
    return cand


def _check(cand: F, poses: F, model: ArmModel) -> NDArray[np.bool_]:
    """Which candidates (N, K, 5) lie within the joint limits and reproduce their pose's
    position, approach and closing axis (forward kinematics)."""
    inside = np.all((cand >= model.lower) & (cand <= model.upper), axis=-1)
    p, d, x, _ = _parts(cand, model)
    ep = _sq(p - poses[:, None, :3, 3])
    ed = _sq(d - poses[:, None, :3, 2])
    ex = _sq(x - poses[:, None, :3, 0])
    return inside & (ep <= POSITION_TOL**2) & (ed <= ANGLE_TOL**2) & (ex <= ANGLE_TOL**2)


def _sq(a: F) -> F:
    """Squared norms over the last axis."""
    return np.einsum("...i,...i->...", a, a)


def inverse_batch(
    poses: ArrayLike, q_current: ArrayLike | None = None, model: ArmModel | None = None
) -> tuple[F, NDArray[np.bool_]]:
    """Joint solutions of many tool poses (N, 4, 4, base frame).

    Returns (q (N, 5), ok (N,)): for each pose with a solution inside the joint limits,
    the candidate closest to `q_current` (5,) (distance in encoder ticks; the centre of
    the joint ranges when None); rows with ok False are NaN.
    """
    m = _model(model)
    pa = np.asarray(poses, dtype=float)
    if pa.ndim != 3 or pa.shape[1:] != (4, 4):
        raise ValueError(f"poses must have shape (N, 4, 4), got {pa.shape}")
    ref = 0.5 * (m.lower + m.upper) if q_current is None else np.asarray(q_current, float)
    if ref.shape != (NUM_JOINTS,):
        raise ValueError(f"q_current must have shape ({NUM_JOINTS},), got {ref.shape}")
    with np.errstate(invalid="ignore"):
        cand = _candidates(pa, m)
        good = _check(cand, pa, m)
    cost = np.sum(((cand - ref) * m.ticks_per_rad) ** 2, axis=-1)
    cost = np.where(good, cost, np.inf)
    best = np.argmin(cost, axis=1)
    ok = np.isfinite(cost[np.arange(len(pa)), best])
    q = cand[np.arange(len(pa)), best]
    q[~ok] = np.nan
    return q, ok


def inverse(
    pose: ArrayLike, q_current: ArrayLike | None = None, model: ArmModel | None = None
) -> F | None:
    """Joint angles (5,) in rad reaching the tool pose (4, 4, base frame), the solution
    closest to `q_current`; None when no solution within the joint limits meets the
    position, approach and closing axis."""
    pa = np.asarray(pose, dtype=float)
    if pa.shape != (4, 4):
        raise ValueError(f"pose must have shape (4, 4), got {pa.shape}")
    q, ok = inverse_batch(pa[None], q_current, model)
    return q[0] if ok[0] else None


def jacobian_batch(q: ArrayLike, model: ArmModel | None = None) -> F:
    """Geometric Jacobians (N, 6, 5) of the tool point in the base frame: rows linear
    velocity x, y, z (m/rad) then angular velocity x, y, z (rad/rad)."""
    m = _model(model)
    qa = np.asarray(q, dtype=float)
    l1, l2 = m.segment_lengths[:2]
    q1, q2, q3 = qa[..., 0], qa[..., 1], qa[..., 2]
    p, d, _, _ = _parts(qa, m)
    c1, s1 = np.cos(q1), np.sin(q1)
    zero = np.zeros_like(c1)
    u = np.stack([c1, s1, zero], -1)
    v = np.stack([-s1, c1, zero], -1)
    up = np.stack([zero, zero, np.ones_like(c1)], -1)
    elbow = l1 * (np.cos(q2)[..., None] * u + np.sin(q2)[..., None] * up)
    e2 = q2 + q3
    wrist = elbow + l2 * (np.cos(e2)[..., None] * u + np.sin(e2)[..., None] * up)
    axes = np.stack([up, -v, -v, v, -d], axis=-1)  # (…, 3, 5)
    origins = np.stack([np.zeros_like(p), np.zeros_like(p), elbow, wrist, wrist], axis=-1)
    lin = np.cross(axes, p[..., None] - origins, axisa=-2, axisb=-2, axisc=-2)
    return np.concatenate([lin, axes], axis=-2)


def jacobian(q: ArrayLike, model: ArmModel | None = None) -> F:
    """Geometric Jacobian (6, 5) of the tool point at joints q (5,), base frame."""
    qa = np.asarray(q, dtype=float)
    if qa.shape != (NUM_JOINTS,):
        raise ValueError(f"q must have shape ({NUM_JOINTS},), got {qa.shape}")
    return jacobian_batch(qa, model)
