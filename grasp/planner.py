"""The grasp planner: oriented cloud in, ranked two-finger grasps out (docs/method.md §2–§6).

Pipeline: voxel model (thin, vote, carve) → candidates (every surface voxel as P1, every
rotation step, or the arm-compatible rotations when the reach term constrains the approach)
→ F1 contact area → F2 gravity balance → hand collision → F3 reach → rank, drop
finger-swapped duplicates. Deterministic for the same input. Pure: no I/O, no globals.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from grasp.balance import gravity_balance
from grasp.candidates import Candidates, Frames, make_candidates
from grasp.cloud import CloudError, OrientedCloud, bounds
from grasp.collision import below_table, hand_collides
from grasp.config import PlannerConfig
from grasp.contact import Reject
from grasp.frames import grasp_poses
from grasp.model import VoxelModel, build_model
from grasp.outliers import drop_far_clusters
from grasp.reach import ReachTerm

Array = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class Grasp:
    """One ranked grasp. ``pose`` is the 4×4 grasp frame of docs/method.md §5 in the cloud frame."""

    pose: Array
    width: float
    contacts: int
    f1: float
    f2: float
    f3: float | None
    score: float
    moment: float
    contact_point: Array
    """P1: finger 1's pad centre on the object (m)."""
    approach_angle: float
    """θ (rad) about the contact normal, from the gravity-derived reference."""

    def to_json(self) -> dict:
        return {
            "pose": self.pose.tolist(), "width": self.width, "contacts": self.contacts,
            "F1": self.f1, "F2": self.f2, "F3": self.f3, "F": self.score,
        }


@dataclass(frozen=True, eq=False)
class PlanResult:
    model: VoxelModel
    grasps: tuple[Grasp, ...]
    candidates: int
    feasible: int
    """Feasible candidates among the ``evaluated`` ones (all of them when ``exhaustive``)."""
    evaluated: int
    exhaustive: bool
    rejected: dict[str, int]
    reason: str | None
    timing: dict[str, float] = field(default_factory=dict)
    notes: tuple[str, ...] = ()
    """What the planner did to the input (e.g. far outlier clusters dropped)."""

    def to_json(self) -> dict:
        return {
            "model": {
                "oriented_points": self.model.oriented_points,
                "voxels": self.model.voxels,
                "solid_voxels": self.model.solid_voxels,
                "voxel_size": self.model.voxel_size,
            },
            "grasps": [g.to_json() for g in self.grasps],
            "reason": self.reason,
            "candidates": self.candidates,
            "feasible": self.feasible,
            "evaluated": self.evaluated,
            "exhaustive": self.exhaustive,
            "rejected": self.rejected,
            "timing": self.timing,
            "notes": list(self.notes),
        }


MAX_COORDINATE = 1.0e4
"""Largest |coordinate| (m) of a cloud: beyond it a cloud is not an object model in metres
(and float64 no longer resolves millimetres)."""
MAX_GRID_CELLS = 8_000_000
"""Largest voxel grid (cells over the model's bounding box) the planner builds: a few MB."""


def _unit_gravity(gravity: ArrayLike) -> Array:
    try:
        g = np.asarray(gravity, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise CloudError(f"gravity must be a finite, non-zero 3-vector, got {gravity!r}") from None
    if g.shape != (3,) or not np.isfinite(g).all() or not np.any(g):
        raise CloudError(f"gravity must be a finite, non-zero 3-vector, got {gravity!r}")
    g = g / np.abs(g).max()  # a tiny vector still has a direction
    return g / np.linalg.norm(g)


def check_extent(cloud: OrientedCloud, voxel_size: float) -> None:
    """Raise :class:`CloudError` when the cloud's coordinates or its voxel grid are out of
    bounds (see ``MAX_COORDINATE``, ``MAX_GRID_CELLS``); the message names the limit."""
    lo, hi = bounds(cloud.points)
    biggest = float(max(-lo.min(), hi.max()))
    if biggest > MAX_COORDINATE:
        raise CloudError(f"cloud coordinates reach {biggest:.3g} m, beyond ±{MAX_COORDINATE:g} m: "
                         "not an object model in metres")
    extent = hi - lo
    cells = float(np.prod(np.floor(extent / voxel_size) + 3))
    if cells > MAX_GRID_CELLS:
        raise CloudError(
            f"voxel size {voxel_size:g} m over the cloud's extent "
            f"{' × '.join(f'{e:.3g}' for e in extent)} m needs {cells:.3g} grid cells, more "
            f"than the limit {MAX_GRID_CELLS:.0e}: use a larger voxel size")


def _dedupe_order(poses: Array, order: NDArray[np.int64], voxel: float, angle: float,
                  top: int, block: int = 128) -> list[int]:
    """The first ``top`` of ``order`` that are not the same grasp as a better one.

    Two grasps are the same when their origins lie within a voxel and their closing axes
    (up to sign) and approaches agree within ``angle``. The order goes in blocks: one
    block's pairwise sameness and its sameness to the grasps kept so far are a few
    array operations, and the greedy pass over the block reads them.
    """
    cos_limit = math.cos(angle) + 1e-9  # strictly within: neighbouring rotation steps stay
    kept: list[int] = []

    def same(a: Array, b: Array) -> NDArray[np.bool_]:
        close = np.linalg.norm(a[:, None, :3, 3] - b[None, :, :3, 3], axis=2) <= voxel + 1e-12
        same_x = np.abs(a[:, :3, 0] @ b[:, :3, 0].T) > cos_limit
        same_z = a[:, :3, 2] @ b[:, :3, 2].T > cos_limit
        return close & same_x & same_z

    for lo in range(0, len(order), block):
        idx = order[lo:lo + block]
        here = poses[idx]
        blocked = (same(here, poses[kept]).any(axis=1) if kept
                   else np.zeros(len(idx), dtype=bool))
        pairwise = same(here, here)
        for j in range(len(idx)):
            if blocked[j]:
                continue
            kept.append(int(idx[j]))
            if len(kept) >= top:
                return kept
            blocked |= pairwise[j]
    return kept


def _reason(rejected: dict[str, int], candidates: int, config: PlannerConfig) -> str:
    if candidates == 0:
        return ("no candidate: the cloud gives no surface voxel (its normals cancel out "
                "wherever its points meet)")
    if rejected.get("unreachable"):
        return (f"out of the arm's reach: all {rejected['unreachable']} grasps that pass the "
                f"contact, balance and collision checks fail the inverse kinematics")
    parts = [f"{name.replace('_', ' ')}: {n}" for name, n in rejected.items() if n]
    return (f"no feasible grasp among {candidates} candidates "
            f"(max opening {config.hand.max_opening * 1000:.0f} mm; rejected — "
            + "; ".join(parts) + ")")


def plan(
    cloud: OrientedCloud,
    config: PlannerConfig | None = None,
    *,
    gravity: ArrayLike = (0.0, 0.0, -1.0),
    table: float | None = None,
    reach: ReachTerm | None = None,
    top: int = 10,
    exhaustive: bool = False,
    batch: int = 512,
) -> PlanResult:
    """Rank the grasps on ``cloud``; best first, duplicates removed, at most ``top``.

    ``gravity``: direction in the cloud frame (normalised here). ``table``: the support
    plane z = table (m) that no part of the hand may cross, or None. ``reach``: the F3 term
    (see :mod:`grasp.reach`); without it F3 contributes nothing and is reported as None.

    F1 and F2 are computed for every candidate; the costlier hand-collision and reach
    checks run best-first in batches until the ``top`` best distinct grasps are certain
    (F3 ≥ 0, so an untested candidate can score no better than its F1 + F2).
    ``exhaustive=True`` checks every candidate, so that ``feasible`` counts them all.
    """
    config = config or PlannerConfig()
    if not isinstance(cloud, OrientedCloud):
        raise CloudError("plan() needs an OrientedCloud")
    if top < 1 or batch < 1:
        raise ValueError("top and batch must be at least 1")
    if table is not None and not math.isfinite(table):
        raise CloudError(f"table height must be finite, got {table!r}")
    g = _unit_gravity(gravity)
    t_start = time.perf_counter()
    check_extent(cloud, np.inf)  # coordinates first: the clusters need finite cells
    cloud, note = drop_far_clusters(cloud)
    notes = (note,) if note else ()
    check_extent(cloud, config.voxel_size)
    model = build_model(cloud, config, g)
    t_model = time.perf_counter()

    centres = model.surface_centres
    if len(centres) == 0:
        return PlanResult(model=model, grasps=(), candidates=0, feasible=0, evaluated=0,
                          exhaustive=True, rejected={r.name.lower(): 0 for r in Reject if r},
                          reason=_reason({}, 0, config), notes=notes,
                          timing={"total_s": time.perf_counter() - t_start, **model.timing})
    plane = reach.constraint if reach is not None else None
    frames, cand = make_candidates(centres, model.surface_normals, g, plane, config, table)
    t_f1 = time.perf_counter()

    reject = cand.reject.copy()
    alive = reject == Reject.NONE
    moment = np.full(len(frames), np.nan)
    f2_frame = np.full(len(frames), np.inf)
    used = np.unique(cand.frame[alive])
    if used.size:
        moment[used], f2_frame[used] = gravity_balance(
            centres[frames.p1[used]], frames.x[used], model.solid_centres, g, config)
    f2 = f2_frame[cand.frame]
    reject[alive & ~np.isfinite(f2)] = Reject.UNBALANCED
    alive = np.flatnonzero(reject == Reject.NONE)
    t_f2 = time.perf_counter()

    pose_of = _PoseMaker(centres, frames, cand)
    if table is not None and alive.size:
        # The table test is a few corners a candidate: run it on all of them up front, so
        # that the best-first search does not spend its object tests on grasps in the table.
        low = below_table(pose_of(alive), cand.width[alive], table, config)
        reject[alive[low]] = Reject.HAND_COLLIDES
        alive = alive[~low]
    t_table = time.perf_counter()
    bound = config.w1 * cand.f1 + config.w2 * f2  # F before F3: a lower bound of F
    order = alive[_rank(alive, bound[alive], cand, moment)]
    search = _best_first(order, bound, pose_of, cand, moment, model.solid_centres, reach,
                         reject, config, top, batch, exhaustive)
    idx, poses, f3, evaluated, t_col, t_reach = search
    t_rank0 = time.perf_counter()
    score = bound[idx] + config.w3 * f3
    kept = _dedupe_order(poses, _rank(idx, score, cand, moment), config.voxel_size,
                         config.dedupe_angle, top)
    grasps = tuple(
        Grasp(
            pose=poses[k], width=float(cand.width[idx[k]]), contacts=int(cand.contacts[idx[k]]),
            f1=float(cand.f1[idx[k]]), f2=float(f2[idx[k]]),
            f3=float(f3[k]) if reach is not None else None,
            score=float(score[k]), moment=float(moment[cand.frame[idx[k]]]),
            contact_point=centres[frames.p1[cand.frame[idx[k]]]].copy(),
            approach_angle=float(cand.angle[idx[k]]),
        )
        for k in kept
    )
    t_end = time.perf_counter()

    rejected = {r.name.lower(): int((reject == r).sum()) for r in Reject if r != Reject.NONE}
    candidates = len(cand.frame)
    timing = {
        "total_s": t_end - t_start, **model.timing, "model_s": t_model - t_start,
        "contact_s": t_f1 - t_model, "balance_s": t_f2 - t_f1,
        "collision_s": t_table - t_f2 + t_col,
        "reach_s": t_reach, "rank_s": t_end - t_rank0,
    }
    complete = exhaustive or evaluated == len(order)
    return PlanResult(
        model=model, grasps=grasps, candidates=candidates, feasible=len(idx),
        evaluated=evaluated, exhaustive=complete, rejected=rejected,
        reason=None if grasps else _reason(rejected, candidates, config), timing=timing,
        notes=notes,
    )


@dataclass(frozen=True, eq=False)
class _PoseMaker:
    """Grasp poses (docs/method.md §5) of candidates by index."""

    centres: Array
    frames: Frames
    cand: Candidates

    def __call__(self, idx: NDArray[np.int64]) -> Array:
        f = self.cand.frame[idx]
        fr = self.frames
        return grasp_poses(self.centres[fr.p1[f]], fr.x[f], fr.z0[f], fr.y0[f],
                           self.cand.angle[idx], self.cand.width[idx], self.cand.near[idx],
                           self.cand.offset[idx])


def _best_first(
    order: NDArray[np.int64], bound: Array, pose_of: _PoseMaker, cand: Candidates,
    moment: Array, solid: Array, reach: ReachTerm | None, reject: NDArray[np.int8],
    config: PlannerConfig, top: int, batch: int, exhaustive: bool,
) -> tuple[NDArray[np.int64], Array, Array, int, float, float]:
    """Hand collision and reach on ``order`` (best F1 + F2 first), in growing batches.

    Stops once the ``top`` best distinct grasps are certain: F3 ≥ 0, so every untested
    candidate ranks at or after the next one, and the worst kept grasp ranks strictly
    before it. Marks rejections in ``reject``. Returns the feasible candidates (indices,
    poses, F3), how many were checked, and the seconds spent on collision and on reach.
    """
    found_idx: list[NDArray[np.int64]] = [np.zeros(0, dtype=np.int64)]
    found_pose: list[Array] = [np.zeros((0, 4, 4))]
    found_f3: list[Array] = [np.zeros(0)]
    t_col = t_reach = 0.0
    lo, size = 0, min(batch, 32)
    while lo < len(order):
        idx = order[lo:lo + size]
        lo += len(idx)
        size = min(size + size // 2, batch)  # small first: the best are usually near the top
        t0 = time.perf_counter()
        poses = pose_of(idx)
        hits = hand_collides(poses, cand.width[idx], solid, config)
        reject[idx[hits]] = Reject.HAND_COLLIDES
        idx, poses = idx[~hits], poses[~hits]
        t1 = time.perf_counter()
        f3 = np.zeros(len(idx))
        if reach is not None and len(idx):
            f3 = np.asarray(reach.evaluate(poses), dtype=np.float64)
            if f3.shape != (len(idx),):
                raise ValueError(f"reach term returned shape {f3.shape}, expected ({len(idx)},)")
            out = ~(f3 >= 0) | ~(f3 < np.inf)
            reject[idx[out]] = Reject.UNREACHABLE
            idx, poses, f3 = idx[~out], poses[~out], f3[~out]
        t_col += t1 - t0
        t_reach += time.perf_counter() - t1
        found_idx.append(idx)
        found_pose.append(poses)
        found_f3.append(f3)
        if exhaustive or lo >= len(order):
            continue
        all_idx = np.concatenate(found_idx)
        score = bound[all_idx] + config.w3 * np.concatenate(found_f3)
        kept = _dedupe_order(np.concatenate(found_pose), _rank(all_idx, score, cand, moment),
                             config.voxel_size, config.dedupe_angle, top)
        if len(kept) == top:
            nxt, worst = order[lo], all_idx[kept[-1]]
            if _key(score[kept[-1]], worst, cand, moment) < _key(bound[nxt], nxt, cand, moment):
                break
    return (np.concatenate(found_idx), np.concatenate(found_pose), np.concatenate(found_f3),
            lo, t_col, t_reach)


def _ranking(idx: NDArray[np.int64], score: Array, cand: Candidates, moment: Array
             ) -> tuple[Array, ...]:
    """THE ranking key (docs/method.md, Ranking), most significant first: F, then more
    contacts, smaller M, then frame and θ (deterministic)."""
    return (score, -cand.contacts[idx], moment[cand.frame[idx]], cand.frame[idx],
            cand.angle[idx])


def _key(score: float, i: int, cand: Candidates, moment: Array) -> tuple:
    """One candidate's ranking key (:func:`_ranking`), comparable as a tuple."""
    return tuple(c[0] for c in _ranking(np.array([i]), np.array([score]), cand, moment))


def _rank(idx: NDArray[np.int64], score: Array, cand: Candidates, moment: Array) -> NDArray:
    """Positions into ``idx``, best first by :func:`_ranking`."""
    return np.lexsort(_ranking(idx, score, cand, moment)[::-1])
