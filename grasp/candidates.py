"""Grasp candidates with their contact term F1 (docs/method.md §3).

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
from grasp.contact import PairTable, Reject, evaluate_contacts, evaluate_grid, pair_table, pairs_of
from grasp.frames import reference_axes
from grasp.lattice import LatticeIndex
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
    near: Array
    """d1 (m, ≤ 0): finger 1's pad face along x from P1."""
    offset: Array
    """The pad centres' place along the approach z from P1's line (m)."""


def footprint_radius(config: PlannerConfig) -> float:
    return math.hypot(0.5 * config.hand.pad_width, 0.5 * config.hand.pad_length)


@dataclass(frozen=True, eq=False)
class Support:
    """The table a candidate's hand must stay above: heights (m) of the surface voxels
    above the plane z = ``table`` of the cloud frame (up = +z); None: no table."""

    table: float | None
    heights: Array | None
    column_top: Array | None = None
    """Per surface voxel, the height of the highest voxel in its and the 8 neighbouring
    voxel columns: how tall the object is there."""
    index: LatticeIndex | None = None
    """The surface voxels' neighbourhood index (:mod:`grasp.lattice`), shared by every
    pair table of one plan; None: each builds its own."""

    @staticmethod
    def of(centres: Array, table: float | None, voxel: float) -> Support:
        """Heights and column tops of voxel centres (on one lattice of edge ``voxel``)."""
        if table is None:
            return Support(None, None, None)
        from scipy.ndimage import maximum_filter

        heights = centres[:, 2] - table
        cols = np.rint((centres[:, :2] - centres[:, :2].min(axis=0)) / voxel).astype(np.int64)
        grid = np.full(tuple(cols.max(axis=0) + 1), -np.inf)
        np.maximum.at(grid, (cols[:, 0], cols[:, 1]), heights)
        around = maximum_filter(grid, size=3, mode="constant", cval=-np.inf)
        return Support(table, heights, around[cols[:, 0], cols[:, 1]])

    def shift_bound(self, p1: NDArray[np.int64], x: Array, config: PlannerConfig) -> Array:
        """Per frame, how far its pad centre may need to move along z (m), over every
        rotation: the hand reaches at most ``reach`` below P1 (its x-extent along the
        closing axis's tilt, the pad's half-diagonal), so a contact higher than that needs
        nothing, and a lower one at most the difference (up to :func:`shift_cap`)."""
        if self.table is None:
            return np.zeros(len(p1))
        hand = config.hand
        reach = (np.abs(x[:, 2]) * (hand.max_opening + hand.finger_thickness)
                 + math.hypot(0.5 * hand.pad_width, 0.5 * hand.pad_length)
                 + config.table_clearance + 1e-4)
        need = reach - self.heights[p1]
        low = self.column_top[p1] < LOW_COLUMN * hand.pad_length
        return np.where((need > 0) & low, np.minimum(need / _MOVE_STEEP, shift_cap(config)),
                        0.0)

    def offsets(self, p1: NDArray[np.int64], x: Array, z0: Array, y0: Array, cos: Array,
                sin: Array, config: PlannerConfig) -> Array | None:
        """Pad offsets along z (m) per candidate: (R×G) for cos/sin R×1, (1×G) for 1×G."""
        if self.table is None:
            return None
        zz = cos * z0[:, 2][None, :] + sin * y0[:, 2][None, :]
        yz = cos * y0[:, 2][None, :] - sin * z0[:, 2][None, :]
        shift = pad_offset(self.heights[p1][None, :], x[:, 2][None, :], yz, zz, config)
        bound = self.shift_bound(p1, x, config)[None, :]
        return np.where(np.abs(shift) <= bound + 1e-12, shift, 0.0)


_STEEP = 0.2
"""Approaches with a smaller up-component (|z·up|) do not move their pads: moving along a
nearly horizontal approach hardly lifts the hand."""


LOW_COLUMN = 0.8
"""**[ext]** Pads move along the approach only where the object is lower than this fraction
of the pad's length (its local column top): there no contact is high enough for a centred
pad to clear the table and still hold the object's body (docs/method.md)."""
_MOVE_STEEP = 0.7
"""Pads move fully only on approaches at least this steep (|z·up|, about 45°); shallower
ones within the rows their frame keeps (:meth:`Support.shift_bound`)."""


def shift_cap(config: PlannerConfig) -> float:
    """The farthest the pad centre moves from P1 along the approach (m): P1 stays at least
    δ inside the pad's edge."""
    return max(0.0, 0.5 * config.hand.pad_length - config.contact_threshold)


def pad_offset(height: Array, xz: Array, yz: Array, zz: Array, config: PlannerConfig) -> Array:
    """**[ext]** Where the pad centre goes along the approach z from P1 (m) so that the hand
    clears the table: fingertip grasps of low objects (docs/method.md).

    ``height``: P1 above the table (m); ``xz``, ``yz``, ``zz``: the up-components of the
    candidate's axes. The hand's lowest point relative to P1, bounded over every width
    (its x-extent from −opening/2 − t to opening + t about P1), is
    low = min(xz·(−W/2 − t), xz·(W + t)) − (pad_width/2)|yz| + min(zz·L/2, −zz·(L/2 + D + palm));
    when P1 + low lies below the table by a deficit and the approach is steep enough
    (|zz| > 0.2), the hand moves back along its approach by deficit/|zz|, up to
    :func:`shift_cap`; otherwise (no deficit, or more than the cap) the pad stays centred.
    """
    hand = config.hand
    t, w = hand.finger_thickness, hand.max_opening
    low = (np.minimum(xz * (-0.5 * w - t), xz * (w + t)) - 0.5 * hand.pad_width * np.abs(yz)
           + np.minimum(zz * 0.5 * hand.pad_length,
                        -zz * (0.5 * hand.pad_length + hand.approach_distance + hand.palm_depth)))
    deficit = config.table_clearance + 1e-4 - (height + low)
    steep = np.abs(zz) > _STEEP
    with np.errstate(divide="ignore", invalid="ignore"):
        shift = np.where(steep & (deficit > 0), deficit / np.where(steep, zz, 1.0), 0.0)
    return np.where(np.abs(shift) <= shift_cap(config), shift, 0.0)


def _rotation_steps(config: PlannerConfig) -> Array:
    return np.arange(config.rotations) * (2 * np.pi / config.rotations)


def _frame_pairs(centres: Array, frames: Frames, config: PlannerConfig, support: Support,
                 rows_shift: Array | None = None) -> tuple[NDArray[np.int8], PairTable]:
    return pair_table(centres, frames.p1, frames.x, frames.z0, frames.y0, config,
                      shift=support.shift_bound(frames.p1, frames.x, config),
                      rows_shift=rows_shift, index=support.index)


def _subtable(pairs: PairTable, groups: NDArray[np.int64]) -> PairTable:
    """The rows of ``groups`` (sorted indices), renumbered 0…len(groups)−1."""
    renumber = np.full(len(pairs.group_start), -1, dtype=np.int64)
    renumber[groups] = np.arange(groups.size)
    keep = renumber[pairs.group] >= 0
    group = renumber[pairs.group[keep]]
    start = np.flatnonzero(np.r_[True, group[1:] != group[:-1]]) if group.size else group
    return PairTable(start, group, pairs.voxel[keep], pairs.a[keep], pairs.b[keep], pairs.d[keep])


_FIELDS = ("f1", "width", "contacts", "reject", "near")


def _grid(pairs: PairTable, centres: Array, normals: Array, frames: Frames,
          frame_ids: NDArray[np.int64], config: PlannerConfig, support: Support) -> Candidates:
    """Every group × every rotation step.

    With the pads centred the pad rectangle is symmetric, so the contact term at θ + π
    equals that at θ: half the rotations are evaluated. The candidates whose pads move
    along the approach (:func:`pad_offset`, a minority: low contacts, steep approaches)
    are then evaluated again, each on its own, with the rows their moved pads reach.
    """
    angles = _rotation_steps(config)
    count = len(angles)
    half = count // 2 if count % 2 == 0 else count
    x = frames.x[frame_ids]
    res = evaluate_grid(pairs, normals, x, np.cos(angles[:half])[:, None],
                        np.sin(angles[:half])[:, None], config)
    values = [getattr(res, f) for f in _FIELDS]
    if half != count:
        values = [np.concatenate([v, v]) for v in values]
    f1, width, contacts, reject, near = (v.reshape(-1) for v in values)
    frame = np.tile(frame_ids, count)
    angle = np.repeat(angles, len(frame_ids))
    offset = np.zeros(len(frame))
    if support.table is not None:
        p1 = frames.p1[frame_ids]
        shift = support.offsets(p1, x, frames.z0[frame_ids], frames.y0[frame_ids],
                                np.cos(angles)[:, None], np.sin(angles)[:, None], config)
        moved = np.flatnonzero(shift.reshape(-1) != 0)
        if moved.size:
            offset[moved] = shift.reshape(-1)[moved]
            again = _moved(centres, normals, frames, frame_ids, shift, config, support)
            for f, column in zip(_FIELDS, (f1, width, contacts, reject, near), strict=True):
                column[moved] = getattr(again, f)
    return Candidates(frame, angle, f1, width, contacts, reject, near, offset)


def _moved(centres: Array, normals: Array, frames: Frames, frame_ids: NDArray[np.int64],
           shift: Array, config: PlannerConfig, support: Support) -> Candidates:
    """The contact term of the moved candidates (``shift`` ≠ 0 in the R×G ``shift``, in
    its row-major order), each on its own with the rows its moved pad reaches: only the
    moved (rotation, frame) cells, not every rotation of their frames."""
    angles = _rotation_steps(config)
    r, g = np.nonzero(shift)
    groups, col = np.unique(g, return_inverse=True)
    ids = frame_ids[groups]
    sub = Frames(frames.p1[ids], frames.x[ids], frames.z0[ids], frames.y0[ids])
    code, pairs = _frame_pairs(centres, sub, config, support)
    live = np.flatnonzero(code == Reject.NONE)
    position = np.full(len(groups), -1, dtype=np.int64)
    position[live] = np.arange(live.size)
    n = r.size
    out = Candidates(g, angles[r], np.full(n, np.inf), np.full(n, np.nan),
                     np.zeros(n, dtype=np.int64), code[col].copy(), np.full(n, np.nan),
                     shift[r, g])
    ok = np.flatnonzero(position[col] >= 0)
    if ok.size:
        cand = _explicit(pairs, normals, sub, live, position[col[ok]], angles[r[ok]], config,
                         support)
        for f in _FIELDS:
            getattr(out, f)[ok] = getattr(cand, f)
    return out


def _explicit(pairs: PairTable, normals: Array, frames: Frames, frame_ids: NDArray[np.int64],
              group: NDArray[np.int64], angle: Array, config: PlannerConfig,
              support: Support) -> Candidates:
    """Given (group, θ) candidates: each group's rows once per candidate."""
    return _explicit_with_farthest(pairs, normals, frames, frame_ids, group, angle, config,
                                   support, False)[0]


def _explicit_with_farthest(
    pairs: PairTable, normals: Array, frames: Frames, frame_ids: NDArray[np.int64],
    group: NDArray[np.int64], angle: Array, config: PlannerConfig, support: Support,
    want_farthest: bool,
) -> tuple[Candidates, NDArray[np.int64] | None]:
    if len(group) == 0:
        empty = np.zeros(0)
        return Candidates(np.zeros(0, dtype=np.int64), empty, empty, empty,
                          np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int8), empty,
                          empty), (np.zeros(0, dtype=np.int64) if want_farthest else None)
    table = pairs_of(pairs, group)
    row_angle = angle[table.group]
    ids = frame_ids[group]
    offset = support.offsets(frames.p1[ids], frames.x[ids], frames.z0[ids], frames.y0[ids],
                             np.cos(angle)[None, :], np.sin(angle)[None, :], config)
    res = evaluate_contacts(table, normals, frames.x[ids],
                            np.cos(row_angle)[None, :], np.sin(row_angle)[None, :], config,
                            want_farthest, offset=offset)
    offset = np.zeros(len(group)) if offset is None else offset[0]
    cand = Candidates(ids, angle, res.f1[0], res.width[0], res.contacts[0], res.reject[0],
                      res.near[0], offset)
    return cand, (res.farthest[0] if res.farthest is not None else None)


def _in_plane(pairs: PairTable, centres: Array, normals: Array, frames: Frames,
              frame_ids: NDArray[np.int64], plane: ApproachPlane, config: PlannerConfig,
              support: Support) -> Candidates:
    """The two rotations per frame whose approach lies in V through the grasp origin.

    V depends on the origin, which depends on the pads' place found at that rotation:
    iterate (rotation from the origin, pads from the rotation) until they settle. (The
    pads' offset along z moves the origin within V, so it does not change V.)
    """
    n = len(frame_ids)
    group = np.repeat(np.arange(n), 2)
    side = np.tile([0, 1], n)
    ids = frame_ids[group]
    p1, x = centres[frames.p1[ids]], frames.x[ids]
    count = len(group)
    angle, mid = np.zeros(count), np.zeros(count)
    out = {f: np.zeros(count) for f in ("f1", "width", "near", "offset")}
    contacts = np.zeros(count, dtype=np.int64)
    reject = np.zeros(count, dtype=np.int8)
    todo = np.arange(count)
    for _ in range(4):
        normal, _ = plane.normals(p1[todo] + mid[todo, None] * x[todo])
        angles, _ = plane_angles(x[todo], frames.z0[ids[todo]], frames.y0[ids[todo]], normal)
        angle[todo] = angles[np.arange(todo.size), side[todo]]
        cand = _explicit(pairs, normals, frames, frame_ids, group[todo], angle[todo], config,
                         support)
        found = np.nan_to_num(cand.near + 0.5 * cand.width, nan=0.0)
        settled = np.abs(found - mid[todo]) <= 1e-12
        for f in out:
            out[f][todo] = getattr(cand, f)
        contacts[todo], reject[todo] = cand.contacts, cand.reject
        mid[todo] = found
        todo = todo[~settled]
        if todo.size == 0:
            break
    reject[todo] = Reject.UNREACHABLE  # the pads kept moving with the plane: no exact pose
    good = reject == Reject.NONE
    return Candidates(ids, angle, np.where(good, out["f1"], np.inf),
                      np.where(good, out["width"], np.nan), contacts, reject,
                      np.where(good, out["near"], np.nan), out["offset"])


def make_candidates(centres: Array, normals: Array, gravity: Array, plane: ApproachPlane | None,
                    config: PlannerConfig, table: float | None = None
                    ) -> tuple[Frames, Candidates]:
    """All candidates with F1; rejected ones keep their reason (see :class:`Reject`).

    ``table``: the support plane z = table (m, cloud frame), for the pads' offsets along
    the approach (fingertip grasps, :func:`pad_offset`); None: pads centred on P1.
    """
    support = replace(Support.of(centres, table, config.voxel_size),
                      index=LatticeIndex.build(centres, config.voxel_size))
    x = -normals
    z0, y0 = reference_axes(x, gravity)
    frames = Frames(np.arange(len(centres)), x, z0, y0)
    code, sub = _frame_pairs(centres, frames, config, support,
                             rows_shift=None if plane is not None else np.zeros(len(frames)))
    live = np.flatnonzero(code == Reject.NONE)
    dead = np.flatnonzero(code != Reject.NONE)
    per_frame = config.rotations if plane is None else 2
    k = dead.size * per_frame
    out = Candidates(np.repeat(dead, per_frame),
                     np.tile(np.arange(per_frame, dtype=float), dead.size),
                     np.full(k, np.inf), np.full(k, np.nan), np.zeros(k, dtype=np.int64),
                     np.repeat(code[dead], per_frame), np.full(k, np.nan), np.zeros(k))
    if live.size == 0:
        return frames, out
    if plane is None:
        return frames, out.join(_grid(sub, centres, normals, frames, live, config, support))

    n_v, defined = plane.normals(centres[live])
    cos_snap = math.cos(config.arm_axis_snap)
    along = np.einsum("ij,ij->i", frames.x[live], n_v)
    snap = ~defined | (np.abs(along) >= cos_snap)
    fixed = ~snap
    if fixed.any():
        kept = np.flatnonzero(fixed)
        out = out.join(_in_plane(_subtable(sub, kept), centres, normals, frames, live[kept],
                                 plane, config, support))
    if snap.any():
        extra, cand = _snapped(centres, normals, gravity, plane, frames.p1[live[snap]],
                               np.sign(along[snap] + (along[snap] == 0)), config, support)
        cand = replace(cand, frame=cand.frame + len(frames))
        frames = frames.join(extra)
        out = out.join(cand)
    return frames, out


def _horizontal(v: Array, up: Array) -> Array:
    h = v - (v @ up)[:, None] * up
    return h / np.linalg.norm(h, axis=1, keepdims=True)


def _snapped(centres: Array, normals: Array, gravity: Array, plane: ApproachPlane,
             p1: NDArray[np.int64], sign: Array, config: PlannerConfig, support: Support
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
    settled after a few steps is dropped as unreachable. (Here w stands for twice the
    origin's distance from P1, d1 + d2, with finger 1's stop d1 of the last evaluation.)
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
        code, pairs = _frame_pairs(centres, frames, config, support)
        live = np.flatnonzero(code == Reject.NONE)
        found, far = _explicit_with_farthest(pairs, normals, frames, live, np.arange(live.size),
                                             theta[which][live], config, support, True)
        n = len(which)
        f1, width, near = np.full(n, np.inf), np.full(n, np.nan), np.full(n, np.nan)
        contacts, reject = np.zeros(n, dtype=np.int64), code.copy()
        farthest, offset = np.full(n, -1, dtype=np.int64), np.zeros(n)
        f1[live], width[live], contacts[live] = found.f1, found.width, found.contacts
        reject[live], farthest[live] = found.reject, far
        near[live], offset[live] = found.near, found.offset
        return x, Candidates(which, theta[which], f1, width, contacts, reject, near,
                             offset), farthest

    count = len(voxel)
    everyone = np.arange(count)
    x_final = side.copy()
    _, cand, farthest = evaluate(np.zeros(count), everyone)
    f1, width, contacts, reject = cand.f1, cand.width, cand.contacts, cand.reject.copy()
    near, offset = cand.near, cand.offset
    todo = everyone[reject == Reject.NONE]
    for _ in range(6):  # a step or two settles nearly all; the rest flip between voxels
        if todo.size == 0:
            break
        # finger 2 stops at voxel q: w(λ) = q·x(λ) = A cos λ + B sin λ; solve w = w(λ(w))
        q = centres[farthest[todo]] - centres[voxel[todo]]
        big_a = np.einsum("ij,ij->i", q, side[todo])
        big_b = np.einsum("ij,ij->i", q, toward[todo])
        r = reach[todo]
        d1 = near[todo]
        if not np.any(d1):
            u = big_a / np.sqrt((1 + big_b / (2 * r)) ** 2 + (big_a / (2 * r)) ** 2)
        else:  # u = d1 + d2 = d1 + A cos λ + B sin λ with sin λ = −u/2r: a fixed point
            u = d1 + big_a
            for _ in range(30):
                sin = np.clip(-u / (2 * r), -1.0, 1.0)
                u = d1 + big_a * np.sqrt(1 - sin**2) + big_b * sin
        target = u - d1
        lean = np.arcsin(np.clip(-0.5 * u / r, -1.0, 1.0))
        x, cand, far = evaluate(lean, todo)
        x_final[todo] = x
        f1[todo], width[todo], contacts[todo] = cand.f1, cand.width, cand.contacts
        reject[todo], farthest[todo] = cand.reject, far
        previous = near[todo].copy()
        near[todo], offset[todo] = cand.near, cand.offset
        found = np.nan_to_num(cand.near + cand.width, nan=0.0)
        settled = (cand.reject != Reject.NONE) | (
            (np.abs(found - target) <= 1e-9) & (np.abs(cand.near - previous) <= 1e-8))
        todo = todo[~settled]
    reject[todo] = Reject.UNREACHABLE  # the farthest voxel kept changing: no exact x
    good = reject == Reject.NONE
    z0, y0 = reference_axes(x_final, gravity)
    return Frames(voxel, x_final, z0, y0), Candidates(
        everyone, theta, np.where(good, f1, np.inf), np.where(good, width, np.nan), contacts,
        reject, np.where(good, near, np.nan), offset)
