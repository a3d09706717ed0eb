"""The grasp planner: oriented cloud in, ranked two-finger grasps out (METHOD.md §2–§6).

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
from grasp.cloud import CloudError, OrientedCloud
from grasp.collision import hand_collides
from grasp.config import PlannerConfig
from grasp.contact import ContactResult, PairTable, Reject, evaluate_contacts, pair_table
from grasp.frames import grasp_poses, reference_axes
from grasp.model import VoxelModel, build_model
from grasp.reach import ReachTerm, plane_angles

Array = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class Grasp:
    """One ranked grasp. ``pose`` is the 4×4 grasp frame of METHOD.md §5 in the cloud frame."""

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
        }


@dataclass(frozen=True, eq=False)
class Candidates:
    """Flat candidate arrays: P1 (index into the model's surface voxels) and rotation."""

    p1: NDArray[np.int64]
    angle: Array
    f1: Array
    width: Array
    contacts: NDArray[np.int64]
    reject: NDArray[np.int8]


def _unit_gravity(gravity: ArrayLike) -> Array:
    g = np.asarray(gravity, dtype=np.float64).reshape(-1)
    if g.shape != (3,) or not np.isfinite(g).all() or np.linalg.norm(g) < 1e-12:
        raise CloudError(f"gravity must be a finite, non-zero 3-vector, got {gravity!r}")
    return g / np.linalg.norm(g)


def _footprint_radius(config: PlannerConfig) -> float:
    return math.hypot(0.5 * config.hand.pad_width, 0.5 * config.hand.pad_length)


def _grid_candidates(
    pairs: PairTable, normals: Array, x: Array, config: PlannerConfig
) -> Candidates:
    """Every surface voxel × every rotation step. The pad rectangle is symmetric, so the
    contact term at θ + π equals that at θ: half the rotations are evaluated."""
    count = config.rotations
    angles = np.arange(count) * (2 * np.pi / count)
    half = count // 2 if count % 2 == 0 else count
    res = evaluate_contacts(
        pairs, normals, x, np.cos(angles[:half])[:, None], np.sin(angles[:half])[:, None], config
    )
    if half != count:
        res = ContactResult(*(np.concatenate([v, v]) for v in
                              (res.f1, res.width, res.contacts, res.reject)))
    groups = x.shape[0]
    return Candidates(
        p1=np.tile(np.arange(groups), count),
        angle=np.repeat(angles, groups),
        f1=res.f1.reshape(-1), width=res.width.reshape(-1),
        contacts=res.contacts.reshape(-1), reject=res.reject.reshape(-1),
    )


def _explicit_candidates(
    pairs: PairTable, normals: Array, x: Array, p1: NDArray[np.int64], angle: Array,
    config: PlannerConfig,
) -> Candidates:
    """Given (P1, rotation) candidates: expand each P1's pair rows once per candidate."""
    sizes = np.diff(np.append(pairs.group_start, len(pairs.group)))
    rows = np.concatenate([np.arange(pairs.group_start[p], pairs.group_start[p] + sizes[p])
                           for p in p1]) if len(p1) else np.zeros(0, dtype=np.int64)
    counts = sizes[p1]
    cand_of_row = np.repeat(np.arange(len(p1)), counts)
    start = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
    table = PairTable(start, cand_of_row, pairs.voxel[rows], pairs.a[rows], pairs.b[rows],
                      pairs.d[rows])
    row_angle = angle[cand_of_row]
    res = evaluate_contacts(table, normals, x[p1], np.cos(row_angle)[None, :],
                            np.sin(row_angle)[None, :], config)
    return Candidates(p1, angle, res.f1[0], res.width[0], res.contacts[0], res.reject[0])


def _constrained_candidates(
    pairs: PairTable, model: VoxelModel, x: Array, z0: Array, y0: Array,
    reach: ReachTerm, config: PlannerConfig,
) -> Candidates:
    """The rotations whose approach lies in the arm's plane V through the grasp origin.

    V depends on the origin, which depends on the width found at that rotation: iterate
    (rotation from the origin, width from the rotation) until the width no longer changes.
    """
    plane = reach.constraint
    assert plane is not None
    centres = model.surface_centres
    n = len(centres)
    p1 = np.repeat(np.arange(n), 2)
    side = np.tile([0, 1], n)
    origin = centres[p1].copy()
    width = np.zeros(len(p1))
    free = np.zeros(len(p1), dtype=bool)
    for _ in range(4):
        normal, defined = plane.normals(origin)
        angles, specific = plane_angles(x[p1], z0[p1], y0[p1], normal)
        angle = angles[np.arange(len(p1)), side]
        free = ~(specific & defined)
        cand = _explicit_candidates(pairs, model.surface_normals, x, p1, angle, config)
        new_width = np.nan_to_num(cand.width, nan=0.0)
        settled = np.allclose(new_width, width, atol=1e-12)
        width = new_width
        origin = centres[p1] + 0.5 * width[:, None] * x[p1]
        if settled:
            break
    keep = ~free
    fixed = Candidates(p1[keep], cand.angle[keep], cand.f1[keep], cand.width[keep],
                       cand.contacts[keep], cand.reject[keep])
    loose = np.unique(p1[free])
    if loose.size == 0:
        return fixed
    # x ⟂ V: every approach about x lies in V, so all the rotation steps qualify.
    count = config.rotations
    steps = np.arange(count) * (2 * np.pi / count)
    grid = _explicit_candidates(pairs, model.surface_normals, x, np.repeat(loose, count),
                                np.tile(steps, loose.size), config)
    return Candidates(*(np.concatenate([getattr(fixed, f), getattr(grid, f)]) for f in
                        ("p1", "angle", "f1", "width", "contacts", "reject")))


def _dedupe_order(poses: Array, order: NDArray[np.int64], voxel: float, angle: float,
                  top: int) -> list[int]:
    """The first ``top`` of ``order`` that are not the same grasp as a better one."""
    cos_limit = math.cos(angle) + 1e-9  # strictly within: neighbouring rotation steps stay
    kept: list[int] = []
    for i in order:
        if kept:
            k = poses[kept]
            close = np.linalg.norm(k[:, :3, 3] - poses[i, :3, 3], axis=1) <= voxel + 1e-12
            same_x = np.abs(k[:, :3, 0] @ poses[i, :3, 0]) > cos_limit
            same_z = k[:, :3, 2] @ poses[i, :3, 2] > cos_limit
            if (close & same_x & same_z).any():
                continue
        kept.append(int(i))
        if len(kept) >= top:
            break
    return kept


def _reason(rejected: dict[str, int], candidates: int, config: PlannerConfig) -> str:
    if candidates == 0:
        return "no candidate: the model has no surface voxels"
    parts = [f"{name.replace('_', ' ')}: {n}" for name, n in rejected.items() if n]
    return (f"no feasible grasp among {candidates} candidates "
            f"(max opening {config.hand.max_opening * 1000:.0f} mm; rejected — "
            + "; ".join(parts) + ")")


def _prefilter(pairs: PairTable, config: PlannerConfig) -> tuple[NDArray[np.int8], PairTable]:
    """Reject, for every rotation at once, the P1s that fail F1 whatever the rotation.

    A voxel within the pad rectangle's inscribed circle is in the footprint at every
    rotation: if one lies behind finger 1 or beyond the opening, the P1 is out. Returns the
    per-group reject code and the table restricted to the surviving groups (renumbered).
    """
    hand, delta = config.hand, config.contact_threshold
    inner = min(hand.pad_width, hand.pad_length) / 2
    always = pairs.a**2 + pairs.b**2 <= inner * inner
    groups = len(pairs.group_start)
    behind = np.zeros(groups, dtype=bool)
    wide = np.zeros(groups, dtype=bool)
    behind[pairs.group[always & (pairs.d < -delta)]] = True
    wide[pairs.group[always & (pairs.d > hand.max_opening + 1e-9)]] = True
    code = np.zeros(groups, dtype=np.int8)
    code[wide] = Reject.TOO_WIDE
    code[behind] = Reject.FINGER1_COLLIDES
    keep_row = code[pairs.group] == Reject.NONE
    survivors = np.flatnonzero(code == Reject.NONE)
    renumber = np.full(groups, -1, dtype=np.int64)
    renumber[survivors] = np.arange(survivors.size)
    group = renumber[pairs.group[keep_row]]
    start = np.flatnonzero(np.r_[True, group[1:] != group[:-1]]) if group.size else group
    sub = PairTable(start, group, pairs.voxel[keep_row], pairs.a[keep_row], pairs.b[keep_row],
                    pairs.d[keep_row])
    return code, sub


def _candidates(
    model: VoxelModel, x: Array, z0: Array, y0: Array, reach: ReachTerm | None,
    config: PlannerConfig,
) -> Candidates:
    """All (P1, rotation) candidates with F1, P1 indexing the model's surface voxels."""
    centres, normals = model.surface_centres, model.surface_normals
    pairs = pair_table(centres, np.arange(len(centres)), x, z0, y0, _footprint_radius(config))
    code, sub = _prefilter(pairs, config)
    live = np.flatnonzero(code == Reject.NONE)
    if live.size == 0:
        cand = Candidates(*(np.zeros(0, dtype=t) for t in
                            (np.int64, np.float64, np.float64, np.float64, np.int64, np.int8)))
    elif reach is not None and reach.constraint is not None:
        sub_model = VoxelModel(model.voxel_size, model.oriented_points, model.thinned_points,
                               centres[live], normals[live], model.solid_centres, model.timing)
        cand = _constrained_candidates(sub, sub_model, x[live], z0[live], y0[live], reach, config)
    else:
        cand = _grid_candidates(sub, normals, x[live], config)
    dead = np.flatnonzero(code != Reject.NONE)
    per_p1 = config.rotations if reach is None or reach.constraint is None else 2
    return Candidates(
        p1=np.concatenate([live[cand.p1], np.repeat(dead, per_p1)]),
        angle=np.concatenate([cand.angle, np.tile(np.arange(per_p1) * (2 * np.pi / per_p1),
                                                  dead.size)]),
        f1=np.concatenate([cand.f1, np.full(dead.size * per_p1, np.inf)]),
        width=np.concatenate([cand.width, np.full(dead.size * per_p1, np.nan)]),
        contacts=np.concatenate([cand.contacts, np.zeros(dead.size * per_p1, dtype=np.int64)]),
        reject=np.concatenate([cand.reject, np.repeat(code[dead], per_p1)]),
    )


def plan(
    cloud: OrientedCloud,
    config: PlannerConfig | None = None,
    *,
    gravity: ArrayLike = (0.0, 0.0, -1.0),
    table: float | None = None,
    reach: ReachTerm | None = None,
    top: int = 10,
    exhaustive: bool = False,
    batch: int = 256,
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
    model = build_model(cloud, config, g)
    t_model = time.perf_counter()

    centres = model.surface_centres
    x = -model.surface_normals
    z0, y0 = reference_axes(x, g)
    cand = _candidates(model, x, z0, y0, reach, config)
    t_f1 = time.perf_counter()

    reject = cand.reject.copy()
    alive = reject == Reject.NONE
    moment = np.full(len(centres), np.nan)
    f2_p = np.full(len(centres), np.inf)
    used = np.unique(cand.p1[alive])
    if used.size:
        moment[used], f2_p[used] = gravity_balance(centres[used], x[used], model.solid_centres,
                                                   g, config)
    f2 = f2_p[cand.p1]
    reject[alive & ~np.isfinite(f2)] = Reject.UNBALANCED
    alive = np.flatnonzero(reject == Reject.NONE)
    t_f2 = time.perf_counter()

    base = config.w1 * cand.f1[alive] + config.w2 * f2[alive]
    m_alive = moment[cand.p1[alive]]
    order = alive[np.lexsort((cand.angle[alive], cand.p1[alive], m_alive,
                              -cand.contacts[alive], base))]
    bound = (config.w1 * cand.f1 + config.w2 * f2)  # lower bound of F before F3
    found_idx: list[NDArray[np.int64]] = []
    found_pose: list[Array] = []
    found_f3: list[Array] = []
    kept: list[int] = []
    t_col = t_reach = 0.0
    evaluated = 0
    for lo in range(0, len(order), batch):
        idx = order[lo:lo + batch]
        evaluated += len(idx)
        p1 = cand.p1[idx]
        t0 = time.perf_counter()
        poses = grasp_poses(centres[p1], x[p1], z0[p1], y0[p1], cand.angle[idx], cand.width[idx])
        hits = hand_collides(poses, cand.width[idx], model.solid_centres, table, config)
        reject[idx[hits]] = Reject.HAND_COLLIDES
        idx, poses = idx[~hits], poses[~hits]
        t1 = time.perf_counter()
        f3 = np.zeros(len(idx))
        if reach is not None and len(idx):
            f3 = np.asarray(reach.evaluate(poses), dtype=np.float64)
            if f3.shape != (len(idx),):
                raise ValueError(f"reach term returned shape {f3.shape}, expected ({len(idx)},)")
            out = ~(f3 >= 0)  | ~(f3 < np.inf)
            reject[idx[out]] = Reject.UNREACHABLE
            idx, poses, f3 = idx[~out], poses[~out], f3[~out]
        t_col += t1 - t0
        t_reach += time.perf_counter() - t1
        found_idx.append(idx)
        found_pose.append(poses)
        found_f3.append(f3)
        if exhaustive or lo + batch >= len(order):
            continue
        all_idx = np.concatenate(found_idx)
        all_f3 = np.concatenate(found_f3)
        score = bound[all_idx] + config.w3 * all_f3
        rank = _rank(all_idx, score, cand, moment)
        kept = _dedupe_order(np.concatenate(found_pose), rank, config.voxel_size,
                             config.dedupe_angle, top)
        if len(kept) == top:
            nxt = order[lo + batch]
            worst = all_idx[kept[-1]]
            if (score[kept[-1]], -cand.contacts[worst]) < (bound[nxt], -cand.contacts[nxt]):
                break
    t_rank0 = time.perf_counter()
    idx = np.concatenate(found_idx) if found_idx else np.zeros(0, dtype=np.int64)
    poses = np.concatenate(found_pose) if found_pose else np.zeros((0, 4, 4))
    f3 = np.concatenate(found_f3) if found_f3 else np.zeros(0)
    score = bound[idx] + config.w3 * f3
    kept = _dedupe_order(poses, _rank(idx, score, cand, moment), config.voxel_size,
                         config.dedupe_angle, top)
    grasps = tuple(
        Grasp(
            pose=poses[k], width=float(cand.width[idx[k]]), contacts=int(cand.contacts[idx[k]]),
            f1=float(cand.f1[idx[k]]), f2=float(f2[idx[k]]),
            f3=float(f3[k]) if reach is not None else None,
            score=float(score[k]), moment=float(moment[cand.p1[idx[k]]]),
            contact_point=centres[cand.p1[idx[k]]].copy(),
            approach_angle=float(cand.angle[idx[k]]),
        )
        for k in kept
    )
    t_end = time.perf_counter()

    rejected = {r.name.lower(): int((reject == r).sum()) for r in Reject if r != Reject.NONE}
    candidates = len(cand.p1)
    timing = {
        "total_s": t_end - t_start, **model.timing, "model_s": t_model - t_start,
        "contact_s": t_f1 - t_model, "balance_s": t_f2 - t_f1, "collision_s": t_col,
        "reach_s": t_reach, "rank_s": t_end - t_rank0,
    }
    complete = exhaustive or evaluated == len(order)
    return PlanResult(
        model=model, grasps=grasps, candidates=candidates, feasible=len(idx),
        evaluated=evaluated, exhaustive=complete, rejected=rejected,
        reason=None if grasps else _reason(rejected, candidates, config), timing=timing,
    )


def _rank(idx: NDArray[np.int64], score: Array, cand: Candidates, moment: Array) -> NDArray:
    """Positions into ``idx``, best first: F, then more contacts, smaller M, then P1, θ."""
    return np.lexsort((cand.angle[idx], cand.p1[idx], moment[cand.p1[idx]],
                       -cand.contacts[idx], score))
