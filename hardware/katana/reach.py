"""F3 for the Katana: the grasp planner's reach term (grasp.reach.ReachTerm) from its IK.

Frames: poses arrive in the cloud frame C (for the mobile robot: map); ``cloud_from_base``
is the arm's base frame B (docs/katana.md: on the joint-1 axis at the shoulder height, z up)
in C. The 5-DOF hand can only approach within the vertical plane through the joint-1 axis
and the grasp origin, which the planner is told through ``constraint`` so that it
evaluates exactly those rotations.

Without a ``stance`` (the paper's experiment: the arm fixed beside the object) F3 = 0
where the analytic IK has a solution within the joint limits and ∞ where it has none.

With a :class:`grasp.uncertainty.Stance` (the base stopped at η with the EKF's predicted
covariance, plus the model's position error) F3 = S_q(E_r) / ``joint_scale``
(docs/f3.md): sigma points of the error, each grasp re-expressed in the true arm frame,
turned into the approach plane (:func:`grasp.uncertainty.to_approach_plane`) and solved
by the IK on the nominal solution's branch; S_q is the RMS joint correction (rad) over
the sigma points; ∞ when the nominal pose has no solution or more than
``max_failed`` of the sigma points have none. Zero covariance gives exactly the fixed-base
value. With a ``table`` (grasp.stance.TableTop, map) a solution whose links come within
``F3Options.link_clearance`` of it counts as none.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from grasp.reach import ApproachPlane
from grasp.stance import TableTop
from grasp.uncertainty import (
    Stance,
    planar_poses,
    rotation_angle,
    sigma_offsets,
    to_approach_plane,
    true_grasps_in_arm,
)

from .kinematics import _candidates, _check, inverse_batch
from .model import ArmModel, default_model

F = NDArray[np.float64]


def base_pose(x: float, y: float, z: float, yaw: float) -> F:
    """B in C (4×4) for the arm's base frame at (x, y, z) m, turned by ``yaw`` rad about z."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0, x], [s, c, 0, y], [0, 0, 1, z], [0, 0, 0, 1.0]])


@dataclass(frozen=True)
class F3Options:
    """How S_q is computed and scaled (docs/f3.md).

    - ``spread``: sigma points at ±spread·σ along each principal axis of E_r's inputs.
    - ``joint_scale`` (rad): F3 = S_q / joint_scale, so F3 = 1 is an RMS correction of
      that size; with w3 = 1 it weighs as much as F1 or F2 leaving saturation.
    - ``joint_weights``: per-joint factors on the correction (dimensionless).
    - ``reaim_limit`` / ``tilt_limit`` (rad): how far a grasp may be turned about its
      closing axis / tilted on its pads to fit the arm's approach plane
      (grasp.uncertainty.to_approach_plane). The default tilt, 5°, moves the ends of the
      60 mm pads by ±2.6 mm, what 3–5 mm of sponge takes up.
    - ``max_failed``: the fraction of sigma points allowed to have no IK solution; each
      then counts as a joint correction of ``failure_cost`` (rad; default 1 rad, about a
      re-plan), so that fewer failures always rank better.
    - ``link_clearance`` (m): with a table, how close the arm's links may come to it.
    - ``approach`` / ``lift`` (m): the pre-grasp (this far back along the tool's z) and
      the lift (this far up, +z of the poses' frame, map) that the arm must also reach at
      the nominal stop pose; 0: not asked. A grasp the arm reaches but cannot come in to
      or lift from is out of reach: the planner's best-first search then goes on to the
      next instead of returning grasps that all fail as the pick moves through them.
    """

    spread: float = 2.0
    joint_scale: float = 0.1
    joint_weights: tuple[float, float, float, float, float] = (1.0, 1.0, 1.0, 1.0, 1.0)
    reaim_limit: float = math.radians(15.0)
    tilt_limit: float = math.radians(5.0)
    max_failed: float = 0.0
    link_clearance: float = 0.02
    failure_cost: float = 1.0
    approach: float = 0.0
    lift: float = 0.0

    def __post_init__(self) -> None:
        for name in ("spread", "joint_scale"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"F3Options.{name} must be positive, got {v!r}")
        for name in ("reaim_limit", "tilt_limit", "max_failed", "link_clearance",
                     "failure_cost", "approach", "lift"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"F3Options.{name} must be ≥ 0, got {v!r}")
        if self.max_failed >= 1:
            raise ValueError("F3Options.max_failed must be below 1")
        w = np.asarray(self.joint_weights, dtype=float)
        if w.shape != (5,) or not np.isfinite(w).all() or (w < 0).any():
            raise ValueError("F3Options.joint_weights must be five numbers ≥ 0")


@dataclass(frozen=True, eq=False)
class F3Detail:
    """Per grasp: F3, S_q (rad), the nominal joints (NaN where none), the failed sigma
    points' fraction, the hand-pose error's RMS position (m) and angle (rad) at the
    sigma points (what a correction must undo)."""

    f3: F
    s_q: F
    q: F
    failed: F
    hand_position_rms: F
    hand_angle_rms: F


def solve_near(poses: ArrayLike, reference: ArrayLike, model: ArmModel) -> tuple[F, NDArray]:
    """IK of poses (M, 4, 4, base frame), each the solution nearest (in encoder ticks) to
    its own ``reference`` row (M, 5): the branch a small correction stays on."""
    pa = np.asarray(poses, dtype=np.float64)
    ref = np.asarray(reference, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        cand = _candidates(pa, model)
        good = _check(cand, pa, model)
    cost = np.sum(((cand - ref[:, None]) * model.ticks_per_rad) ** 2, axis=-1)
    cost = np.where(good & np.isfinite(cost), cost, np.inf)
    best = np.argmin(cost, axis=1)
    rows = np.arange(len(pa))
    ok = np.isfinite(cost[rows, best])
    q = cand[rows, best]
    q[~ok] = np.nan
    return q, ok


@dataclass(frozen=True, eq=False)
class KatanaReach:
    """Reachability (and, with a ``stance``, the joint correction for the base's pose
    error) of grasp poses for a Katana whose base frame is ``cloud_from_base``."""

    cloud_from_base: F
    model: ArmModel = field(default_factory=default_model)
    q_current: F | None = None
    stance: Stance | None = None
    options: F3Options = field(default_factory=F3Options)
    table: TableTop | None = None
    """With a table (map), a solution whose links (upper arm, forearm, wrist to flange)
    come within ``options.link_clearance`` of it does not count."""

    def __post_init__(self) -> None:
        t = np.asarray(self.cloud_from_base, dtype=np.float64)
        if t.shape != (4, 4) or not np.isfinite(t).all():
            raise ValueError("cloud_from_base must be a finite 4×4 matrix")
        if not np.allclose(t[:3, :3].T @ t[:3, :3], np.eye(3), atol=1e-9):
            raise ValueError("cloud_from_base must be a rigid transform")
        if self.stance is not None and not np.allclose(t, self.stance.map_from_arm, atol=1e-9):
            raise ValueError("cloud_from_base must be the stance's arm frame (use at_stance)")
        object.__setattr__(self, "cloud_from_base", t)

    @classmethod
    def at_stance(
        cls,
        stance: Stance,
        model: ArmModel | None = None,
        options: F3Options | None = None,
        q_current: F | None = None,
        table: TableTop | None = None,
    ) -> KatanaReach:
        """The term for the arm on a base stopped at ``stance.eta`` with its uncertainty."""
        return cls(stance.map_from_arm, model or default_model(), q_current, stance,
                   options or F3Options(), table)

    @property
    def constraint(self) -> ApproachPlane:
        return ApproachPlane(
            point=self.cloud_from_base[:3, 3].copy(), direction=self.cloud_from_base[:3, 2].copy()
        )

    def solve(self, poses: ArrayLike) -> tuple[F, NDArray[np.bool_]]:
        """Joint solutions (N×5, rad; NaN rows where none) for grasp poses in C."""
        base_from_cloud = np.linalg.inv(self.cloud_from_base)
        in_base = base_from_cloud @ np.asarray(poses, dtype=np.float64)
        return inverse_batch(in_base, self.q_current, self.model)

    def evaluate(self, poses: ArrayLike) -> F:
        """F3 (N,) for grasp poses (N, 4, 4) in C: 0/∞ on a fixed base, S_q/joint_scale
        (or ∞) with a stance."""
        if self.stance is None and self.table is None:
            g = np.asarray(poses, dtype=np.float64)
            q, ok = self.solve(g)
            ok &= entry_and_lift(np.linalg.inv(self.cloud_from_base) @ g, q, self.options,
                                 self.model)
            return np.where(ok, 0.0, np.inf)
        return self.detail(poses).f3

    def detail(self, poses: ArrayLike) -> F3Detail:
        """F3 and what it is made of, for grasp poses (N, 4, 4) in C."""
        g = np.asarray(poses, dtype=np.float64)
        if g.ndim != 3 or g.shape[1:] != (4, 4):
            raise ValueError(f"poses must have shape (N, 4, 4), got {g.shape}")
        stance = self.stance or Stance(np.zeros(3), self.cloud_from_base)
        n = len(g)
        return joint_corrections(
            g,
            np.broadcast_to(stance.eta, (n, 3)),
            stance.base_from_arm,
            np.broadcast_to(stance.error_covariance, (n, 6, 6)),
            self.model,
            self.options,
            self.q_current,
            self.table,
        )


def link_points(q: ArrayLike, model: ArmModel, samples: int = 6) -> F:
    """Points (…, 3·samples, 3) in the arm's base frame along the upper arm, the forearm
    and the wrist-to-flange segment for joints q (…, 5); NaN joints give NaN points. The
    hand beyond the flange is the planner's (grasp.collision)."""
    qa = np.asarray(q, dtype=np.float64)
    l1, l2, l3 = model.segment_lengths[:3]
    q1, q2, q3, q4 = (qa[..., i] for i in range(4))
    zero = np.zeros_like(q1)
    u = np.stack([np.cos(q1), np.sin(q1), zero], -1)
    up = np.stack([zero, zero, np.ones_like(q1)], -1)

    def along(angle: F) -> F:
        return np.cos(angle)[..., None] * u + np.sin(angle)[..., None] * up

    elbow = l1 * along(q2)
    wrist = elbow + l2 * along(q2 + q3)
    flange = wrist + l3 * along(q2 + q3 - q4)
    t = np.linspace(0.0, 1.0, samples)[:, None]
    segments = [a[..., None, :] + t * (b - a)[..., None, :]
                for a, b in ((np.zeros_like(elbow), elbow), (elbow, wrist), (wrist, flange))]
    return np.concatenate(segments, axis=-2)


def links_hit_table(q: ArrayLike, map_from_arm: ArrayLike, table: TableTop, clearance: float,
                    model: ArmModel) -> NDArray[np.bool_]:
    """Whether the arm's links at joints q (…, 5) come within ``clearance`` (m) of the
    table (a slab from the floor to its top) with the arm's base at ``map_from_arm``
    (…, 4, 4); False where q is NaN."""
    pts = link_points(q, model)
    m = np.asarray(map_from_arm, dtype=np.float64)
    world = np.einsum("...ij,...pj->...pi", m[..., :3, :3], pts) + m[..., None, :3, 3]
    near = table.distance(world[..., :2]) < clearance
    low = world[..., 2] < table.height + clearance
    return np.any(near & low, axis=-1)


def entry_and_lift(in_arm: F, q: F, options: F3Options, model: ArmModel,
                   map_from_arm: F | None = None, table: TableTop | None = None
                   ) -> NDArray[np.bool_]:
    """Whether the arm also reaches each grasp's pre-grasp and lift (``options.approach``,
    ``options.lift``; grasp poses (N, 4, 4) in the arm's frame, whose z is the map's up,
    solved (N, 5) NaN where not): True where neither is asked. With a ``table`` (map) and
    the arm's frames ``map_from_arm`` (N, 4, 4), the links at the pre-grasp must clear it
    too: the approach comes in from there."""
    ok = np.isfinite(q).all(axis=1)
    for distance, along in ((options.approach, None), (options.lift, 2)):
        if distance <= 0 or not ok.any():
            continue
        idx = np.flatnonzero(ok)
        moved = np.array(in_arm[idx], dtype=np.float64)
        if along is None:
            moved[:, :3, 3] -= distance * moved[:, :3, 2]
        else:
            moved[:, 2, 3] += distance
        q_moved, reached = inverse_batch(moved, None, model)
        if along is None and table is not None and map_from_arm is not None:
            reached &= ~links_hit_table(q_moved, np.asarray(map_from_arm)[idx], table,
                                        options.link_clearance, model)
        ok[idx] = reached
    return ok


def joint_corrections(
    poses: ArrayLike,
    eta: ArrayLike,
    base_from_arm: ArrayLike,
    covariance: ArrayLike,
    model: ArmModel | None = None,
    options: F3Options | None = None,
    q_current: ArrayLike | None = None,
    table: TableTop | None = None,
) -> F3Detail:
    """F3 = S_q(E_r) / joint_scale for M grasps, each with its own stop pose.

    ``poses`` (M, 4, 4) in map, planned with base_link at ``eta`` (M, 3) and the arm at
    ``base_from_arm`` (4, 4) on the base; ``covariance`` (M, 6, 6) over (δx, δy, δθ, δox,
    δoy, δoz) (grasp.uncertainty.Stance.error_covariance). The nominal pose is solved
    exactly (nearest to ``q_current``); each sigma point's true pose is fitted to the
    approach plane and solved on the nominal's branch (docs/f3.md). With a ``table``
    (map), solutions whose links come within ``options.link_clearance`` of it fail.
    """
    model = model or default_model()
    opt = options or F3Options()
    g = np.asarray(poses, dtype=np.float64)
    eta = np.asarray(eta, dtype=np.float64)
    mount = np.asarray(base_from_arm, dtype=np.float64)
    n = len(g)
    map_from_arm = planar_poses(eta) @ mount
    nominal = np.linalg.inv(map_from_arm) @ g
    q0, ok0 = (
        inverse_batch(nominal, q_current, model) if n else (np.zeros((0, 5)), np.zeros(0, bool))
    )
    if table is not None and n:
        ok0 &= ~links_hit_table(q0, map_from_arm, table, opt.link_clearance, model)
    if n:
        ok0 &= entry_and_lift(nominal, q0, opt, model, map_from_arm, table)
        q0[~ok0] = np.nan
    f3 = np.where(ok0, 0.0, np.inf)
    zeros = np.zeros(n)
    idx = np.flatnonzero(ok0)
    if not idx.size:
        return F3Detail(f3, f3.copy(), q0, np.where(ok0, 0.0, 1.0), zeros, zeros.copy())
    offsets, weight = sigma_offsets(np.asarray(covariance, dtype=np.float64)[idx], opt.spread)
    s = offsets.shape[1]
    true = true_grasps_in_arm(g[idx], eta[idx], mount, offsets)  # (k, s, 4, 4)
    fit = to_approach_plane(true, opt.reaim_limit, opt.tilt_limit)
    q, ok = solve_near(fit.poses.reshape(-1, 4, 4), np.repeat(q0[idx], s, axis=0), model)
    ok = ok.reshape(len(idx), s) & fit.ok
    if table is not None:
        true_arm = planar_poses(eta[idx, None] + offsets[..., :3]) @ mount  # (k, s, 4, 4)
        ok &= ~links_hit_table(q.reshape(len(idx), s, 5), true_arm, table, opt.link_clearance,
                               model)
    dq = (q.reshape(len(idx), s, 5) - q0[idx, None]) * np.asarray(opt.joint_weights)
    sq = np.einsum("ksj,ksj->ks", dq, dq)
    failed = 1.0 - ok.mean(axis=1)
    sq = np.where(ok, sq, opt.failure_cost**2)
    s_q = np.where(failed > opt.max_failed + 1e-12, np.inf, np.sqrt(weight * sq.sum(axis=1)))
    s_q_all = f3.copy()
    s_q_all[idx] = s_q
    failed_all = np.where(ok0, 0.0, 1.0)
    failed_all[idx] = failed
    nom = nominal[idx]
    dp = true[..., :3, 3] - nom[:, None, :3, 3]
    rel = np.einsum("kji,ksjl->ksil", nom[:, :3, :3], true[..., :3, :3])
    angle = rotation_angle(rel)
    pos_rms, ang_rms = zeros.copy(), zeros.copy()
    pos_rms[idx] = np.sqrt(weight * np.einsum("ksi,ksi->k", dp, dp))
    ang_rms[idx] = np.sqrt(weight * np.sum(angle**2, axis=1))
    return F3Detail(s_q_all / opt.joint_scale, s_q_all, q0, failed_all, pos_rms, ang_rms)


@dataclass(frozen=True)
class KatanaStanceReach:
    """F3 of many (stop pose, grasp) pairs at once, for grasp.stance's search."""

    model: ArmModel = field(default_factory=default_model)
    options: F3Options = field(default_factory=F3Options)
    table: TableTop | None = None

    def evaluate_stances(self, stances: Sequence[Stance], poses: ArrayLike, usable: ArrayLike) -> F:
        """F3 (K, G) of the pool poses (K, G, 4, 4, map) at each of the K stances; ∞
        where ``usable`` (K, G) is False."""
        p = np.asarray(poses, dtype=np.float64)
        use = np.asarray(usable, dtype=bool)
        out = np.full(use.shape, np.inf)
        k, j = np.nonzero(use)
        if not len(k):
            return out
        eta = np.stack([st.eta for st in stances])[k]
        cov = np.stack([st.error_covariance for st in stances])[k]
        mount = stances[0].base_from_arm
        if any(not np.array_equal(st.base_from_arm, mount) for st in stances):
            raise ValueError("all stances must share one base_from_arm (the arm's mount)")
        out[k, j] = joint_corrections(p[k, j], eta, mount, cov, self.model, self.options,
                                      table=self.table).f3
        return out
