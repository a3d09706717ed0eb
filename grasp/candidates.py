"""Grasp candidates with their contact term F1 (METHOD.md §3).

A candidate is a *frame* (a contact voxel P1 with closing axis x and the θ = 0 references
z0, y0 of :mod:`grasp.frames`) and a rotation θ of the approach about x. Without an arm
constraint every surface voxel's frame (x = −n) is tried at every rotation step. With the
5-DOF constraint of a reach term (approach in the plane V through the arm's base axis and
the grasp origin) each frame is tried at exactly the rotations whose approach lies in V;
a frame whose closing axis is within ``arm_axis_snap`` of V's normal gets x = ±n_V exactly
(a few degrees off the contact normal, well inside the opposition tolerance) and then every
rotation step, since each approach ⊥ x lies in V.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

import numpy as np
from numpy.typing import NDArray

from grasp.config import PlannerConfig
from grasp.contact import ContactResult, PairTable, Reject, evaluate_contacts, pair_table
from grasp.frames import reference_axes
from grasp.reach import ApproachPlane, plane_angles

Array = NDArray[np.float64]


class _Columns:
    """Dataclasses of equally long arrays: concatenated field by field."""

    def join(self, other):
        return type(self)(*(np.concatenate([getattr(self, f.name), getattr(other, f.name)])
                            for f in fields(self)))


@dataclass(frozen=True, eq=False)
class Frames(_Columns):
    """Candidate frames: P1 (index of a surface voxel) and the frame's unit axes (F×3)."""

    p1: NDArray[np.int64]
    x: Array
    z0: Array
    y0: Array

    def __len__(self) -> int:
        return len(self.p1)


@dataclass(frozen=True, eq=False)
class Candidates(_Columns):
    """Flat candidate arrays: frame index, rotation θ (rad), and the contact term."""

    frame: NDArray[np.int64]
    angle: Array
    f1: Array
    width: Array
    contacts: NDArray[np.int64]
    reject: NDArray[np.int8]


def footprint_radius(config: PlannerConfig) -> float:
    return math.hypot(0.5 * config.hand.pad_width, 0.5 * config.hand.pad_length)


def _rotation_steps(config: PlannerConfig) -> Array:
    return np.arange(config.rotations) * (2 * np.pi / config.rotations)


def _frame_pairs(centres: Array, frames: Frames, config: PlannerConfig
                 ) -> tuple[NDArray[np.int8], PairTable]:
    return pair_table(centres, frames.p1, frames.x, frames.z0, frames.y0, config)


def _subtable(pairs: PairTable, groups: NDArray[np.int64]) -> PairTable:
    """The rows of ``groups`` (sorted indices), renumbered 0…len(groups)−1."""
    renumber = np.full(len(pairs.group_start), -1, dtype=np.int64)
    renumber[groups] = np.arange(groups.size)
    keep = renumber[pairs.group] >= 0
    group = renumber[pairs.group[keep]]
    start = np.flatnonzero(np.r_[True, group[1:] != group[:-1]]) if group.size else group
    return PairTable(start, group, pairs.voxel[keep], pairs.a[keep], pairs.b[keep], pairs.d[keep])


def _grid(pairs: PairTable, normals: Array, frames: Frames, frame_ids: NDArray[np.int64],
          config: PlannerConfig) -> Candidates:
    """Every group × every rotation step. The pad rectangle is symmetric, so the contact
    term at θ + π equals that at θ: half the rotations are evaluated."""
    angles = _rotation_steps(config)
    count = len(angles)
    half = count // 2 if count % 2 == 0 else count
    res = evaluate_contacts(pairs, normals, frames.x[frame_ids], np.cos(angles[:half])[:, None],
                            np.sin(angles[:half])[:, None], config)
    if half != count:
        res = ContactResult(*(np.concatenate([v, v]) for v in
                              (res.f1, res.width, res.contacts, res.reject)))
    return Candidates(np.tile(frame_ids, count), np.repeat(angles, len(frame_ids)),
                      res.f1.reshape(-1), res.width.reshape(-1), res.contacts.reshape(-1),
                      res.reject.reshape(-1))


def _explicit(pairs: PairTable, normals: Array, frames: Frames, frame_ids: NDArray[np.int64],
              group: NDArray[np.int64], angle: Array, config: PlannerConfig) -> Candidates:
    """Given (group, θ) candidates: each group's rows once per candidate."""
    return _explicit_with_farthest(pairs, normals, frames, frame_ids, group, angle, config,
                                   False)[0]


def _explicit_with_farthest(
    pairs: PairTable, normals: Array, frames: Frames, frame_ids: NDArray[np.int64],
    group: NDArray[np.int64], angle: Array, config: PlannerConfig, want_farthest: bool,
) -> tuple[Candidates, NDArray[np.int64] | None]:
    sizes = np.diff(np.append(pairs.group_start, len(pairs.group)))
    counts = sizes[group]
    cand_of_row = np.repeat(np.arange(len(group)), counts)
    first = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
    rows = pairs.group_start[group][cand_of_row] + np.arange(counts.sum()) - first[cand_of_row]
    table = PairTable(first, cand_of_row, pairs.voxel[rows], pairs.a[rows], pairs.b[rows],
                      pairs.d[rows])
    row_angle = angle[cand_of_row]
    res = evaluate_contacts(table, normals, frames.x[frame_ids[group]],
                            np.cos(row_angle)[None, :], np.sin(row_angle)[None, :], config,
                            want_farthest)
    cand = Candidates(frame_ids[group], angle, res.f1[0], res.width[0], res.contacts[0],
                      res.reject[0])
    return cand, (res.farthest[0] if res.farthest is not None else None)


def _in_plane(pairs: PairTable, centres: Array, normals: Array, frames: Frames,
              frame_ids: NDArray[np.int64], plane: ApproachPlane, config: PlannerConfig
              ) -> Candidates:
    """The two rotations per frame whose approach lies in V through the grasp origin.

    V depends on the origin, which depends on the width found at that rotation: iterate
    (rotation from the origin, width from the rotation) until the widths settle.
    """
    n = len(frame_ids)
    group = np.repeat(np.arange(n), 2)
    side = np.tile([0, 1], n)
    ids = frame_ids[group]
    p1, x = centres[frames.p1[ids]], frames.x[ids]
    count = len(group)
    angle, width = np.zeros(count), np.zeros(count)
    f1, contacts = np.full(count, np.inf), np.zeros(count, dtype=np.int64)
    reject = np.zeros(count, dtype=np.int8)
    todo = np.arange(count)
    for _ in range(4):
        normal, _ = plane.normals(p1[todo] + 0.5 * width[todo, None] * x[todo])
        angles, _ = plane_angles(x[todo], frames.z0[ids[todo]], frames.y0[ids[todo]], normal)
        angle[todo] = angles[np.arange(todo.size), side[todo]]
        cand = _explicit(pairs, normals, frames, frame_ids, group[todo], angle[todo], config)
        found = np.nan_to_num(cand.width, nan=0.0)
        settled = found == width[todo]
        f1[todo], contacts[todo], reject[todo] = cand.f1, cand.contacts, cand.reject
        width[todo] = found
        todo = todo[~settled]
        if todo.size == 0:
            break
    reject[todo] = Reject.UNREACHABLE  # the width kept changing with the plane: no exact pose
    good = reject == Reject.NONE
    return Candidates(ids, angle, np.where(good, f1, np.inf), np.where(good, width, np.nan),
                      contacts, reject)


def make_candidates(centres: Array, normals: Array, gravity: Array, plane: ApproachPlane | None,
                    config: PlannerConfig) -> tuple[Frames, Candidates]:
    """All candidates with F1; rejected ones keep their reason (see :class:`Reject`)."""
    x = -normals
    z0, y0 = reference_axes(x, gravity)
    frames = Frames(np.arange(len(centres)), x, z0, y0)
    code, sub = _frame_pairs(centres, frames, config)
    live = np.flatnonzero(code == Reject.NONE)
    dead = np.flatnonzero(code != Reject.NONE)
    per_frame = config.rotations if plane is None else 2
    out = Candidates(np.repeat(dead, per_frame), np.tile(np.arange(per_frame, dtype=float),
                                                         dead.size),
                     np.full(dead.size * per_frame, np.inf), np.full(dead.size * per_frame, np.nan),
                     np.zeros(dead.size * per_frame, dtype=np.int64),
                     np.repeat(code[dead], per_frame))
    if live.size == 0:
        return frames, out
    if plane is None:
        return frames, out.join(_grid(sub, normals, frames, live, config))

    n_v, defined = plane.normals(centres[live])
    cos_snap = math.cos(config.arm_axis_snap)
    along = np.einsum("ij,ij->i", frames.x[live], n_v)
    snap = ~defined | (np.abs(along) >= cos_snap)
    fixed = ~snap
    if fixed.any():
        kept = np.flatnonzero(fixed)
        out = out.join(_in_plane(_subtable(sub, kept), centres, normals, frames, live[kept],
                                 plane, config))
    if snap.any():
        extra, cand = _snapped(centres, normals, gravity, plane, frames.p1[live[snap]],
                               np.sign(along[snap] + (along[snap] == 0)), config)
        cand = replace(cand, frame=cand.frame + len(frames))
        frames = frames.join(extra)
        out = out.join(cand)
    return frames, out


def _horizontal(v: Array, up: Array) -> Array:
    h = v - (v @ up)[:, None] * up
    return h / np.linalg.norm(h, axis=1, keepdims=True)


def _snapped(centres: Array, normals: Array, gravity: Array, plane: ApproachPlane,
             p1: NDArray[np.int64], sign: Array, config: PlannerConfig
             ) -> tuple[Frames, Candidates]:
    """Candidates for contact voxels whose closing axis is almost normal to V.

    Each gets a horizontal closing axis x and every rotation step. For the approach to lie
    in V through the grasp origin o = P1 + w/2 · x, x must be normal to that plane, i.e.
    perpendicular to the horizontal offset of o from the base axis: with d̂ that offset's
    direction from P1 and r its length, x = cos λ · s + sin λ · d̂ with sin λ = −w/(2r) (s
    the horizontal unit ⊥ d̂). The width w found at x is the depth of the farthest
    footprint voxel, q·x = A cos λ + B sin λ for its offset q (A = q·s, B = q·d̂), so that
    w = A cos λ(w) + B sin λ(w) has the closed form
    w = A / √((1 + B/2r)² + (A/2r)²); an evaluation at that x confirms w (to 0.1 nm) or,
    when finger 2 now stops at another voxel, gives the next step. A candidate that has not
    settled after a few steps is dropped as unreachable.
    """
    up = -plane.direction / np.linalg.norm(plane.direction)
    steps = _rotation_steps(config)
    voxel = np.repeat(p1, len(steps))
    theta = np.tile(steps, len(p1))
    n_v, _ = plane.normals(centres[p1])
    start = np.repeat(sign[:, None] * n_v, len(steps), axis=0)
    offset = centres[voxel] - plane.point
    offset -= (offset @ up)[:, None] * up
    reach = np.maximum(np.linalg.norm(offset, axis=1), 1e-9)
    toward = offset / reach[:, None]
    side = _horizontal(start - (start * toward).sum(1)[:, None] * toward, up)

    def evaluate(lean: Array, which: NDArray[np.int64]
                 ) -> tuple[Array, Candidates, NDArray[np.int64]]:
        """The candidates ``which`` with their closing axes turned by ``lean``, and the
        voxel finger 2 stops at for each (−1 where rejected before)."""
        x = np.cos(lean)[:, None] * side[which] + np.sin(lean)[:, None] * toward[which]
        z0, y0 = reference_axes(x, gravity)
        frames = Frames(voxel[which], x, z0, y0)
        code, pairs = _frame_pairs(centres, frames, config)
        live = np.flatnonzero(code == Reject.NONE)
        found, far = _explicit_with_farthest(pairs, normals, frames, live, np.arange(live.size),
                                             theta[which][live], config, True)
        n = len(which)
        f1, width = np.full(n, np.inf), np.full(n, np.nan)
        contacts, reject = np.zeros(n, dtype=np.int64), code.copy()
        farthest = np.full(n, -1, dtype=np.int64)
        f1[live], width[live], contacts[live] = found.f1, found.width, found.contacts
        reject[live], farthest[live] = found.reject, far
        return x, Candidates(which, theta[which], f1, width, contacts, reject), farthest

    count = len(voxel)
    everyone = np.arange(count)
    x_final = side.copy()
    _, cand, farthest = evaluate(np.zeros(count), everyone)
    f1, width, contacts, reject = cand.f1, cand.width, cand.contacts, cand.reject.copy()
    todo = everyone[reject == Reject.NONE]
    for _ in range(3):  # one step settles nearly all; the rest flip between voxels
        if todo.size == 0:
            break
        # finger 2 stops at voxel q: w(λ) = q·x(λ) = A cos λ + B sin λ; solve w = w(λ(w))
        q = centres[farthest[todo]] - centres[voxel[todo]]
        big_a = np.einsum("ij,ij->i", q, side[todo])
        big_b = np.einsum("ij,ij->i", q, toward[todo])
        r = reach[todo]
        target = big_a / np.sqrt((1 + big_b / (2 * r)) ** 2 + (big_a / (2 * r)) ** 2)
        lean = np.arcsin(np.clip(-0.5 * target / r, -1.0, 1.0))
        x, cand, far = evaluate(lean, todo)
        x_final[todo] = x
        f1[todo], width[todo], contacts[todo] = cand.f1, cand.width, cand.contacts
        reject[todo], farthest[todo] = cand.reject, far
        found = np.nan_to_num(cand.width, nan=0.0)
        settled = (cand.reject != Reject.NONE) | (np.abs(found - target) <= 1e-10)
        todo = todo[~settled]
    reject[todo] = Reject.UNREACHABLE  # the farthest voxel kept changing: no exact x
    good = reject == Reject.NONE
    z0, y0 = reference_axes(x_final, gravity)
    return Frames(voxel, x_final, z0, y0), Candidates(
        everyone, theta, np.where(good, f1, np.inf), np.where(good, width, np.nan), contacts,
        reject)
