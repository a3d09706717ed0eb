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
    sizes = np.diff(np.append(pairs.group_start, len(pairs.group)))
    counts = sizes[group]
    cand_of_row = np.repeat(np.arange(len(group)), counts)
    first = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
    rows = pairs.group_start[group][cand_of_row] + np.arange(counts.sum()) - first[cand_of_row]
    table = PairTable(first, cand_of_row, pairs.voxel[rows], pairs.a[rows], pairs.b[rows],
                      pairs.d[rows])
    row_angle = angle[cand_of_row]
    res = evaluate_contacts(table, normals, frames.x[frame_ids[group]],
                            np.cos(row_angle)[None, :], np.sin(row_angle)[None, :], config)
    return Candidates(frame_ids[group], angle, res.f1[0], res.width[0], res.contacts[0],
                      res.reject[0])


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
    width = np.zeros(len(group))
    origin = p1
    for _ in range(4):
        normal, _ = plane.normals(origin)
        angles, _ = plane_angles(x, frames.z0[ids], frames.y0[ids], normal)
        cand = _explicit(pairs, normals, frames, frame_ids, group,
                         angles[np.arange(len(group)), side], config)
        new_width = np.nan_to_num(cand.width, nan=0.0)
        settled = np.array_equal(new_width, width)
        width = new_width
        origin = p1 + 0.5 * width[:, None] * x
        if settled:
            break
    return cand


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
    perpendicular to the horizontal offset of o from the base axis: (P1 − b)·x = −w/2.
    Each (P1, step) is thus its own frame; x (with the approach turned alongside it about
    the vertical) and w are iterated until the width settles.
    """
    up = -plane.direction / np.linalg.norm(plane.direction)
    steps = _rotation_steps(config)
    voxel = np.repeat(p1, len(steps))
    theta = np.tile(steps, len(p1))
    n_v, _ = plane.normals(centres[p1])
    x = np.repeat(sign[:, None] * n_v, len(steps), axis=0)
    offset = centres[voxel] - plane.point
    offset -= (offset @ up)[:, None] * up
    reach = np.linalg.norm(offset, axis=1)
    width = np.zeros(len(voxel))
    for _ in range(12):  # w depends on x continuously here: a contraction by ~w/(2r) a step
        # x: horizontal, (P1 − b)·x = −w/2, the solution nearest the current x
        side = _horizontal(x - ((x * offset).sum(1) / reach**2)[:, None] * offset, up)
        lean = np.arcsin(np.clip(-0.5 * width / np.maximum(reach, 1e-9), -1, 1))
        x = np.cos(lean)[:, None] * side + np.sin(lean)[:, None] * (offset / reach[:, None])
        z0, y0 = reference_axes(x, gravity)
        frames = Frames(voxel, x, z0, y0)
        code, pairs = _frame_pairs(centres, frames, config)
        live = np.flatnonzero(code == Reject.NONE)
        found = _explicit(pairs, normals, frames, live, np.arange(live.size), theta[live], config)
        f1, width_now = np.full(len(voxel), np.inf), np.full(len(voxel), np.nan)
        contacts, reject = np.zeros(len(voxel), dtype=np.int64), code.copy()
        f1[live], width_now[live], contacts[live] = found.f1, found.width, found.contacts
        reject[live] = found.reject
        cand = Candidates(np.arange(len(voxel)), theta, f1, width_now, contacts, reject)
        new_width = np.nan_to_num(cand.width, nan=0.0)
        settled = np.allclose(new_width, width, rtol=0, atol=1e-10)
        width = new_width
        if settled:
            break
    return frames, cand
