"""Where the base stops: choose η around the table jointly with the grasp (docs/f3.md §2).

Frames: map (REP-105), metres and radians. The table is a rectangle in map (centre,
size, yaw) whose top is at ``height``; the object stands on it at ``target`` (x, y).
The base is a disc of ``radius`` around base_link; the arm's base frame sits at
``base_from_arm`` on it.

Candidates η: base_link on lines parallel to each table edge at the standoffs
``radius + clearance + extra`` (so the disc keeps ``clearance`` from the table), every
``spacing`` m, heading towards the table (± the ``headings`` offsets); kept when the
arm's joint-1 axis lies within [reach_min, reach_max] of the target horizontally and the
caller's ``free`` test (room, obstacles; default: everywhere) allows the pose.

Score of (grasp, η): F = w1·F1 + w2·F2 + w3·F3(grasp, η), F1 and F2 from an arm-free
plan (the pool) and F3 from the arm's reach term built for the stance with the base
covariance the EKF predicts for the drive start → η. Pool grasps are first turned into
the arm's approach plane at η (grasp.uncertainty.to_approach_plane) and dropped where
that puts the hand into the table. The executive then plans once more at the chosen η
with the reach term, which evaluates the arm's exact in-plane rotations.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from grasp.collision import below_table
from grasp.config import PlannerConfig
from grasp.reach import ReachTerm
from grasp.uncertainty import Stance, check_covariance, to_approach_plane

Array = NDArray[np.float64]
CovariancePredictor = Callable[[Array, Array], Array]
"""(start (3,), goal (3,)) → 3×3 covariance over (x, y, θ) at the goal, map frame."""
ReachFactory = Callable[[Stance], ReachTerm]


class StanceReach(Protocol):
    """An arm's F3 for many stop poses at once (hardware.katana.reach.KatanaStanceReach)."""

    def evaluate_stances(self, stances: Sequence[Stance], poses: Array,
                         usable: NDArray[np.bool_]) -> Array:
        """F3 (K, G) of poses (K, G, 4, 4, map) at K stances; ∞ where not ``usable``."""
        ...


@dataclass(frozen=True, eq=False)
class PerStance:
    """A :class:`StanceReach` from any planner reach term factory, one stance at a time."""

    reach_at: ReachFactory

    def evaluate_stances(self, stances: Sequence[Stance], poses: Array,
                         usable: NDArray[np.bool_]) -> Array:
        out = np.full(np.shape(usable), np.inf)
        for k, stance in enumerate(stances):
            cols = np.flatnonzero(usable[k])
            if cols.size:
                out[k, cols] = self.reach_at(stance).evaluate(poses[k, cols])
        return out


@dataclass(frozen=True)
class TableTop:
    """The table in map: ``center`` (x, y) m, ``size`` (sx, sy) m along its own axes,
    ``yaw`` rad, ``height`` = z of its top (m)."""

    center: tuple[float, float]
    size: tuple[float, float]
    yaw: float = 0.0
    height: float = 0.0

    def __post_init__(self) -> None:
        vals = (*self.center, *self.size, self.yaw, self.height)
        if len(self.center) != 2 or len(self.size) != 2 or not all(map(math.isfinite, vals)):
            raise ValueError("table needs a finite centre (x, y), size (sx, sy), yaw, height")
        if min(self.size) <= 0:
            raise ValueError(f"table size must be positive, got {self.size!r}")

    def local(self, xy: ArrayLike) -> Array:
        """Points (…, 2) in map → the table's own frame (…, 2)."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        d = np.asarray(xy, dtype=np.float64) - np.asarray(self.center)
        return np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], -1)

    def distance(self, xy: ArrayLike) -> Array:
        """Distance (m) of points (…, 2) in map from the table's footprint (0 inside)."""
        q = np.abs(self.local(xy)) - 0.5 * np.asarray(self.size)
        return np.linalg.norm(np.maximum(q, 0.0), axis=-1)


@dataclass(frozen=True)
class BaseGeometry:
    """The mobile base and how stop poses are sampled (m, rad; see the module docstring).

    Defaults ([ext], configuration): a Pioneer 3-DX's circumscribed radius, the Katana on
    its front 0.13 m ahead of the wheel axle with its shoulder 0.45 m above the floor
    (``base_from_arm`` is in base_link, whose origin is on the floor), and a reach band
    that the 0.64 m arm covers with room for the wrist.
    """

    radius: float = 0.30
    clearance: float = 0.03
    extra_standoffs: tuple[float, ...] = (0.0, 0.06)
    spacing: float = 0.06
    headings: tuple[float, ...] = (0.0, math.radians(-30.0), math.radians(30.0))
    base_from_arm: Array = field(default_factory=lambda: _mount(0.13, 0.45))
    reach_min: float = 0.15
    reach_max: float = 0.60

    def __post_init__(self) -> None:
        for name in ("radius", "spacing", "reach_max"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"BaseGeometry.{name} must be positive, got {v!r}")
        if not (0 <= self.reach_min < self.reach_max) or self.clearance < 0:
            raise ValueError("BaseGeometry needs 0 ≤ reach_min < reach_max and clearance ≥ 0")


def _mount(forward: float, height: float) -> Array:
    out = np.eye(4)
    out[0, 3], out[2, 3] = forward, height
    return out


def stance_candidates(table: TableTop, target: ArrayLike, geometry: BaseGeometry,
                      free: Callable[[Array], NDArray[np.bool_]] | None = None) -> Array:
    """Base stop poses η (K, 3) = (x, y, θ) in map around ``table`` from which the arm
    reaches ``target`` (x, y), ordered deterministically (see the module docstring)."""
    tgt = np.asarray(target, dtype=np.float64).reshape(-1)[:2]
    if tgt.shape != (2,) or not np.isfinite(tgt).all():
        raise ValueError(f"target must be a finite (x, y), got {target!r}")
    hx, hy = 0.5 * np.asarray(table.size)
    out = []
    for extra in geometry.extra_standoffs:
        off = geometry.radius + geometry.clearance + extra
        # (outward normal, half-length along the edge, distance of the edge line)
        for nx, ny, half, dist in ((1, 0, hy, hx), (-1, 0, hy, hx), (0, 1, hx, hy),
                                   (0, -1, hx, hy)):
            count = int(math.floor(2 * half / geometry.spacing)) + 1
            t = (np.arange(count) - (count - 1) / 2) * geometry.spacing
            along = np.array([-ny, nx], float)
            pts = (dist + off) * np.array([nx, ny], float) + t[:, None] * along
            facing = math.atan2(-ny, -nx)
            for h in geometry.headings:
                out.append(np.column_stack([pts, np.full(count, facing + h)]))
    local = np.concatenate(out)
    c, s = math.cos(table.yaw), math.sin(table.yaw)
    xy = local[:, :2] @ np.array([[c, s], [-s, c]]) + np.asarray(table.center)
    eta = np.column_stack([xy, np.angle(np.exp(1j * (local[:, 2] + table.yaw)))])
    mount = geometry.base_from_arm[:2, 3]
    ce, se = np.cos(eta[:, 2]), np.sin(eta[:, 2])
    arm = eta[:, :2] + np.column_stack([ce * mount[0] - se * mount[1],
                                        se * mount[0] + ce * mount[1]])
    r = np.linalg.norm(arm - tgt, axis=1)
    keep = (r >= geometry.reach_min) & (r <= geometry.reach_max)
    keep &= table.distance(eta[:, :2]) >= geometry.radius + geometry.clearance - 1e-9
    if free is not None:
        keep &= np.asarray(free(eta), dtype=bool)
    return eta[keep]


@dataclass(frozen=True, eq=False)
class StanceOption:
    """One stop pose with its best grasp: ``stance`` (η, predicted covariance, …), the
    grasp's index in the pool and its pose turned into the arm's plane (4×4, map),
    F3 and F = w1·F1 + w2·F2 + w3·F3, and the drive length from the start (m)."""

    stance: Stance
    grasp: int
    pose: Array
    f3: float
    score: float
    drive: float

    def to_json(self) -> dict:
        return {"eta": self.stance.eta.tolist(),
                "covariance": self.stance.base_covariance.tolist(), "grasp": self.grasp,
                "pose": self.pose.tolist(), "F3": self.f3, "F": self.score,
                "drive_m": self.drive}


@dataclass(frozen=True, eq=False)
class StanceChoice:
    """The chosen stop pose (None with a ``reason`` when nothing works), the runner-up
    stop poses (each with its own best grasp, best first), how many stop poses were
    scored, the seconds it took and whether the fallback scorer chose."""

    best: StanceOption | None
    runner_ups: tuple[StanceOption, ...]
    considered: int
    reason: str | None
    seconds: float
    fallback: bool = False
    """True when no stop pose met the strict F3 and these come from the fallback scorer."""

    def to_json(self) -> dict:
        return {"best": None if self.best is None else self.best.to_json(),
                "runner_ups": [o.to_json() for o in self.runner_ups],
                "considered": self.considered, "reason": self.reason, "seconds": self.seconds,
                "fallback": self.fallback}


@dataclass(frozen=True, eq=False)
class StanceSearch:
    """The start-independent part of the search for one object on one table: the
    candidate stop poses and, for each, the pool grasps turned into the arm's plane
    that keep clear of the table. Build with :func:`prepare_stances`; call
    :meth:`choose` per drive start."""

    etas: Array
    poses: Array
    """(K, G, 4, 4) pool grasps in the arm's plane at each η (map frame)."""
    usable: NDArray[np.bool_]
    """(K, G) whether that grasp fits the plane at η and clears the table."""
    base_scores: Array
    """(G,) w1·F1 + w2·F2 of the pool grasps."""
    geometry: BaseGeometry
    model_covariance: Array
    reach: StanceReach
    w3: float

    def choose(self, start: ArrayLike, predict: CovariancePredictor,
               runner_ups: int = 4, fallback: StanceReach | None = None) -> StanceChoice:
        """Minimise F over (grasp, η) for a drive from ``start`` (x, y, θ in map);
        ``predict(start, η)`` gives the base covariance (3×3, map) expected at η.

        When no pair is finite and a ``fallback`` scorer is given (e.g. the arm's term
        tolerating some failed sigma points), its choice is returned with ``fallback``
        set: the least bad stop pose, to be re-checked after the drive (§3)."""
        t0 = time.perf_counter()
        s = np.asarray(start, dtype=np.float64).reshape(-1)
        if s.shape != (3,) or not np.isfinite(s).all():
            raise ValueError(f"start must be a finite (x, y, theta), got {start!r}")
        rows = np.flatnonzero(self.usable.any(axis=1))
        stances = [Stance(self.etas[k], self.geometry.base_from_arm,
                          check_covariance(predict(s, self.etas[k]), 3, "predicted covariance"),
                          self.model_covariance) for k in rows]
        options = self._options(s, rows, stances, self.reach)
        used_fallback = False
        if not options and fallback is not None:
            options, used_fallback = self._options(s, rows, stances, fallback), True
        reason = None if options else (
            f"no stop pose among {len(self.etas)} around the table lets the arm reach a "
            f"grasp under the predicted base error")
        return StanceChoice(options[0] if options else None, tuple(options[1:1 + runner_ups]),
                            len(self.etas), reason, time.perf_counter() - t0,
                            used_fallback and bool(options))

    def _options(self, s: Array, rows: NDArray[np.int64], stances: list[Stance],
                 reach: StanceReach) -> list[StanceOption]:
        """Each stop pose's best finite (grasp, F), best first."""
        options = []
        if stances:
            f3 = np.asarray(reach.evaluate_stances(stances, self.poses[rows],
                                                   self.usable[rows]), dtype=np.float64)
            score = self.base_scores[None] + self.w3 * f3
            score[~self.usable[rows]] = np.inf
            for i, k in enumerate(rows):
                j = int(np.argmin(score[i]))
                if not np.isfinite(score[i, j]):
                    continue
                drive = float(np.hypot(*(self.etas[k, :2] - s[:2])))
                options.append(StanceOption(stances[i], j, self.poses[k, j], float(f3[i, j]),
                                            float(score[i, j]), drive))
        options.sort(key=lambda o: (o.score, o.drive, tuple(o.stance.eta)))
        return options


def prepare_stances(poses: ArrayLike, base_scores: ArrayLike, widths: ArrayLike,
                    table: TableTop, target: ArrayLike, reach: StanceReach,
                    geometry: BaseGeometry | None = None,
                    model_covariance: ArrayLike | None = None,
                    config: PlannerConfig | None = None,
                    free: Callable[[Array], NDArray[np.bool_]] | None = None,
                    reaim_limit: float = math.radians(8.0),
                    tilt_limit: float = math.radians(5.0)) -> StanceSearch:
    """Candidate stop poses and the pool grasps (poses (G, 4, 4, map), F1+F2 weighted
    ``base_scores`` (G,), ``widths`` (G,) m) fitted to each stop pose's approach plane.

    ``reach`` scores them (:class:`StanceReach`; wrap a planner reach-term factory in
    :class:`PerStance`); here it runs once with zero covariance, so that the search keeps
    only the pairs the arm reaches at all. ``reaim_limit`` defaults to a little over half
    the planner's 15° rotation step: each pool grasp stands for the approaches within half
    a step of it.
    """
    geometry = geometry or BaseGeometry()
    config = config or PlannerConfig()
    g = np.asarray(poses, dtype=np.float64)
    if g.ndim != 3 or g.shape[1:] != (4, 4) or not np.isfinite(g).all():
        raise ValueError(f"pool poses must be finite (G, 4, 4), got shape {g.shape}")
    scores = np.asarray(base_scores, dtype=np.float64).reshape(-1)
    w = np.asarray(widths, dtype=np.float64).reshape(-1)
    if scores.shape != (len(g),) or w.shape != (len(g),):
        raise ValueError("base_scores and widths need one value per pool grasp")
    model_cov = check_covariance(np.zeros((3, 3)) if model_covariance is None
                                 else model_covariance, 3, "model_covariance")
    etas = stance_candidates(table, target, geometry, free)
    fitted = np.zeros((len(etas), len(g), 4, 4))
    usable = np.zeros((len(etas), len(g)), dtype=bool)
    for k, eta in enumerate(etas):
        arm = Stance(eta, geometry.base_from_arm).map_from_arm
        fit = to_approach_plane(np.linalg.inv(arm) @ g, reaim_limit, tilt_limit)
        in_map = arm @ fit.poses
        ok = fit.ok.copy()
        if ok.any():
            ok[ok] = ~below_table(in_map[ok], w[ok], table.height, config)
        fitted[k], usable[k] = in_map, ok
    fixed = [Stance(eta, geometry.base_from_arm) for eta in etas]
    if fixed:
        usable &= np.isfinite(reach.evaluate_stances(fixed, fitted, usable))
    return StanceSearch(etas, fitted, usable, scores, geometry, model_cov, reach, config.w3)


def pool_from_grasps(grasps: Sequence, config: PlannerConfig | None = None
                     ) -> tuple[Array, Array, Array]:
    """(poses, w1·F1 + w2·F2, widths) of planner grasps (grasp.planner.Grasp)."""
    config = config or PlannerConfig()
    if not grasps:
        raise ValueError("the pool holds no grasps")
    poses = np.stack([g.pose for g in grasps])
    scores = np.array([config.w1 * g.f1 + config.w2 * g.f2 for g in grasps])
    return poses, scores, np.array([g.width for g in grasps])
