"""F1, the contact-area term (docs/method.md §3, paper eq. 2), vectorised over candidates.

In the candidate frame with origin P1 (voxel centres as points, d = (c − P1)·x):
the *footprint* is the voxels whose (y, z) lies within the pad rectangle; a footprint voxel
with d < −δ protrudes past finger 1 (rejected); finger 2 stops at d2 = max d over the
footprint, the grasp width; the contacts are S = |{d ≤ δ}| + |{d ≥ d2 − δ}| over the
footprint; F1 = ∞ when d2 ≤ 2δ, d2 > the max opening, or finger 2's contacts do not face
finger 1 (their mean normal beyond the opposition angle of +x); else F1 = 1 when S ≥ S0 and
exp(S0 / S) below.

The work is organised as a table of (P1, voxel) *pairs* whose in-plane distance could put
the voxel in the pad rectangle at some rotation (a sparse list, grouped by P1; a P1 that
a voxel inside the pad's inscribed circle rules out at every rotation gets no rows). The
pairs are found through a neighbourhood index of the voxel lattice (:mod:`grasp.lattice`):
each chunk of P1s meets only the voxels of the lattice cubes near its closing lines, so
the cost follows the pairs near the lines, not P1s × voxels. The rows are split into
those at d ≤ δ (finger 1's side) and beyond (finger 2's); each side's footprint at every
rotation is one broadcast over its rows, and each per-candidate quantity one ``reduceat``
over them. The few *extreme* rows (behind finger 1 beyond its tolerance, or beyond the
widest opening) settle many candidates alone (:func:`settled_at_once`); only the others
are evaluated in full. The definitions are checked candidate by candidate against a
direct evaluation in tests/grasp/test_grasp_contact_reference.py.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np
from numpy.typing import NDArray

from grasp.config import PlannerConfig
from grasp.lattice import LatticeIndex

Array = NDArray[np.float64]
_EPS = 1e-9
_FOOT_TOL = 1e-7
"""How far (m) outside the pad rectangle a voxel centre still counts as in it."""


class Reject(IntEnum):
    """Why a candidate failed; the planner counts these to explain an empty result."""

    NONE = 0
    FINGER1_COLLIDES = 1
    NO_FAR_SIDE = 2
    TOO_WIDE = 3
    NOT_OPPOSED = 4
    UNBALANCED = 5
    HAND_COLLIDES = 6
    UNREACHABLE = 7


@dataclass(frozen=True, eq=False)
class PairTable:
    """(P1, voxel) pairs grouped by P1; offsets in P1's reference frame (m)."""

    group_start: NDArray[np.int64]  # first row of each group
    group: NDArray[np.int64]  # group of each row
    voxel: NDArray[np.int64]  # surface voxel of each row
    a: Array  # offset along z0
    b: Array  # offset along y0
    d: Array  # offset along x (depth between the pads)


def finger1_tolerance(x: Array, config: PlannerConfig) -> Array:
    """How far (m) a footprint voxel may lie behind P1 before finger 1 "collides" with it.

    **[ext]** A flat face at an angle to the lattice becomes a staircase of voxel centres:
    they lie up to v·(‖x‖₁ − 1) apart along the face's normal x (0 for a face along the
    lattice, 0.73 v diagonally). δ plus that staircase is the tolerance (docs/method.md).
    """
    return config.contact_threshold + config.voxel_size * (np.abs(x).sum(axis=1) - 1.0)


def pad_reach(config: PlannerConfig, shift: Array | float = 0.0) -> tuple[Array, Array]:
    """(r², inner r²): the in-plane radii about P1 of the pad rectangle's circumscribed and
    inscribed circles when the pad centre may be ``shift`` (m) away from P1 along z."""
    hand = config.hand
    shift = np.asarray(shift, dtype=float)
    r2 = (0.5 * hand.pad_width) ** 2 + (0.5 * hand.pad_length + shift) ** 2 + _EPS
    inner = np.maximum(0.0, np.minimum(0.5 * hand.pad_width, 0.5 * hand.pad_length - shift))
    return r2, inner**2


NEAR_LEVEL = 1
"""The lattice index's level whose nodes (cubes of 4 × 4 × 4 voxels) select the voxels a
chunk of P1s is paired with."""
SMALL_MODEL = 1500
"""Up to this many surface voxels every chunk meets every voxel: the closing lines of an
object that small pass near most of it, and the index would cost more than it saves."""


def pair_table(
    centres: Array, p1: NDArray[np.int64], x: Array, z0: Array, y0: Array,
    config: PlannerConfig, shift: Array | None = None, rows_shift: Array | None = None,
    index: LatticeIndex | None = None, chunk: int = 64, chunk_elements: int = 1 << 16,
) -> tuple[NDArray[np.int8], PairTable]:
    """Per P1, the rejection that holds at every rotation, and the pair rows of the others.

    Rows are the voxels within the pad rectangle's circumscribed circle (in-plane) of each
    P1, P1 itself included; the surviving P1s are the table's groups, in order, and each
    group's rows are in voxel order. A voxel within the *inscribed* circle is in the
    footprint whatever the rotation: one behind finger 1 or beyond the opening rules its
    P1 out at once. ``shift``: per P1, how far its pad centre may move along z (shrinks
    the inscribed circle); ``rows_shift``: the same for the rows kept (grows the
    circumscribed circle; default ``shift``).

    Only voxels near each P1's closing line are visited: the P1s go in chunks of
    ``chunk`` (consecutive, so neighbours on the lattice), and each chunk is paired with
    the voxels of the ``index``'s cubes that come within the circle's radius of one of
    its lines (:meth:`LatticeIndex.near_lines`; built here when not given), one matrix
    product per chunk. The cost follows the voxels near the lines, not P1s × voxels.
    """
    hand = config.hand
    zero = np.zeros(len(p1))
    _, inner2_all = pad_reach(config, zero if shift is None else shift)
    r2_all, _ = pad_reach(config, (zero if shift is None else shift) if rows_shift is None
                          else rows_shift)
    if index is None:
        index = LatticeIndex.build(centres, config.voxel_size)
    tau_all = finger1_tolerance(x, config)
    too_wide = hand.max_opening + width_tolerance(config) + 1e-9
    code = np.zeros(len(p1), dtype=np.int8)
    own_all = centres[p1]
    step = max(chunk, chunk_elements // max(1, len(centres)))
    everything = len(centres) <= SMALL_MODEL
    if everything:
        perm = np.arange(len(p1))
    else:  # chunks of P1s that are neighbours on the lattice
        perm = np.argsort(index.keys[p1], kind="stable")
        line, node = index.near_lines(own_all[perm], x[perm], np.sqrt(r2_all[perm]),
                                      NEAR_LEVEL)
        bounds = np.searchsorted(line, np.arange(0, len(p1) + step, step))
    all_t = np.ascontiguousarray(centres.T)
    all_square = np.einsum("vk,vk->v", centres, centres)
    rows: list[tuple[NDArray, ...]] = []
    for c, lo in enumerate(range(0, len(p1), step)):
        sl = np.sort(perm[lo:lo + step])
        if everything:
            local, near, near_t, square = None, centres, all_t, all_square
        else:
            local = np.unique(index.voxels(np.unique(node[bounds[c]:bounds[c + 1]]),
                                           NEAR_LEVEL))
            near = centres[local]
            near_t, square = all_t[:, local], all_square[local]
        n = len(near)
        own = own_all[sl]
        # q = c_v − c_p: depth d = q·x, and the in-plane distance² |q|² − d² (the frame is
        # orthonormal), from two matrix products; a and b only for the rows kept.
        d = x[sl] @ near_t
        d -= np.einsum("pk,pk->p", own, x[sl])[:, None]
        rho2 = own @ near_t
        rho2 *= -2.0
        rho2 += square[None, :]
        rho2 += np.einsum("pk,pk->p", own, own)[:, None]
        rho2 -= d * d
        flat = np.flatnonzero(rho2 <= r2_all[sl, None])
        g, v = flat // n, flat % n
        depth = d.reshape(-1)[flat]
        inner = rho2.reshape(-1)[flat] <= inner2_all[sl][g]
        part = code[sl]
        part[g[inner & (depth > too_wide)]] = Reject.TOO_WIDE
        part[g[inner & (depth < -tau_all[sl][g])]] = Reject.FINGER1_COLLIDES
        code[sl] = part
        keep = part[g] == Reject.NONE
        g, v, depth = g[keep], v[keep], depth[keep]
        q = near[v] - own[g]
        rows.append((sl[g], v if local is None else local[v],
                     np.einsum("ik,ik->i", q, z0[sl][g]), np.einsum("ik,ik->i", q, y0[sl][g]),
                     depth))
    if len(rows) == 1:
        owner, voxel, a, b, d = rows[0]
    elif rows:
        owner, voxel, a, b, d = (np.concatenate([r[i] for r in rows]) for i in range(5))
    else:
        owner = voxel = np.zeros(0, dtype=np.int64)
        a = b = d = np.zeros(0)
    if not everything and owner.size:  # the P1s' runs of rows back in the P1s' order
        first = np.flatnonzero(np.r_[True, owner[1:] != owner[:-1]])
        runs = np.argsort(owner[first])
        length = np.diff(np.r_[first, owner.size])
        _, take = _runs(first[runs], length[runs])
        owner, voxel, a, b, d = owner[take], voxel[take], a[take], b[take], d[take]
    group = np.searchsorted(np.flatnonzero(code == Reject.NONE), owner)
    start = np.flatnonzero(np.r_[True, group[1:] != group[:-1]]) if group.size else group
    return code, PairTable(start, group, voxel, a, b, d)


def _runs(first: NDArray[np.int64], length: NDArray[np.int64]
          ) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """(run, position) of every element of the runs [first, first + length), in order."""
    offset = np.repeat(np.cumsum(length) - length, length)
    return (np.repeat(np.arange(len(first)), length),
            np.repeat(first, length) + np.arange(int(length.sum())) - offset)


def width_tolerance(config: PlannerConfig) -> float:
    """**[ext]** How much wider than the opening the voxel centres may measure (m): a
    surface lies within half a voxel of its voxels' centres on either side, so centres up to
    one voxel apart beyond the opening may still bound an object the hand opens around
    (docs/method.md)."""
    return config.voxel_size


def footprint(a: Array, b: Array, cos: Array, sin: Array, config: PlannerConfig,
              offset: Array | None = None) -> NDArray[np.bool_]:
    """Which rows lie inside the pad rectangle at each rotation (R×E or 1×E).

    ``offset`` (R×E or 1×E, m): where the pad centre lies along the approach z from P1
    (docs/method.md: fingertip grasps); None = on P1, as in the paper.
    In float32, in place: this is the planner's largest array, and 0.1 µm is plenty.
    """
    a32, b32 = a.astype(np.float32)[None, :], b.astype(np.float32)[None, :]
    c32, s32 = cos.astype(np.float32), sin.astype(np.float32)
    y = b32 * c32
    y -= a32 * s32
    z = a32 * c32
    z += b32 * s32
    if offset is not None:
        z -= offset.astype(np.float32)
    np.abs(y, out=y)
    np.abs(z, out=z)
    tol = _FOOT_TOL
    return (y <= 0.5 * config.hand.pad_width + tol) & (z <= 0.5 * config.hand.pad_length + tol)


@dataclass(frozen=True, eq=False)
class ContactResult:
    """F1 and its by-products for candidates laid out as (rotation, group) arrays."""

    f1: Array
    width: Array
    contacts: NDArray[np.int64]
    reject: NDArray[np.int8]
    farthest: NDArray[np.int64] | None = None
    """Per candidate, a surface voxel at depth d2 (finger 2's stop), when asked for."""
    near: Array | None = None
    """d1 (m, ≤ 0): where finger 1's pad face stops, along x from P1."""


def evaluate_contacts(
    pairs: PairTable,
    normals: Array,
    x: Array,
    cos: Array,
    sin: Array,
    config: PlannerConfig,
    want_farthest: bool = False,
    offset: Array | None = None,
) -> ContactResult:
    """F1 for every rotation (rows of ``cos``/``sin``) of every group.

    ``cos``/``sin`` are R×1 (the same angles for every group) or 1×E (one angle per row,
    shared within a group: one candidate per group). ``x`` holds each group's closing axis.
    ``offset``: the pad centre's place along z per candidate (R×G, or 1×G for one
    candidate per group), None for 0.

    **[ext]** Both fingers close until they touch (docs/method.md): finger 1 stops at
    d1 = min d over the footprint (P1 itself at d = 0, so d1 ≤ 0), finger 2 at d2 = max d;
    the width is d2 − d1. Finger 1 "collides" when d1 lies more than the staircase
    tolerance (:func:`finger1_tolerance`) behind P1. Contacts: the footprint voxels within
    δ of either finger.
    """
    hand, delta = config.hand, config.contact_threshold
    start, group = pairs.group_start, pairs.group
    groups = len(start)
    rotations = max(cos.shape[0], 1 if offset is None else offset.shape[0])
    cells = rotations * groups

    # Finger 1 only meets rows at d ≤ δ (its contacts, or something behind it); finger 2's
    # contacts and stop lie beyond. The two sets of rows get their footprints apart (the
    # rows' offsets gathered, not the R×E footprint). P1 itself (d = 0, in every
    # footprint) keeps each group among the near rows; a group may have no far row.
    d_row = pairs.d
    low_rows = np.flatnonzero(d_row <= delta)
    far_rows = np.flatnonzero(d_row > delta)

    def foot_of(rows: NDArray[np.int64]) -> NDArray[np.bool_]:
        def per_row(v: Array) -> Array:
            return v if v.shape[1] == 1 and len(d_row) != 1 else v[:, rows]
        return footprint(pairs.a[rows], pairs.b[rows], per_row(cos), per_row(sin), config,
                         None if offset is None else offset[:, group[rows]])

    low_group = group[low_rows]
    low_start = np.searchsorted(low_group, np.arange(groups))
    foot_low = foot_of(low_rows)
    d_low = d_row[low_rows][None, :]
    d1 = np.minimum.reduceat(np.where(foot_low, d_low, np.inf), low_start, axis=1)
    count1 = np.add.reduceat(foot_low & (d_low <= d1[:, low_group] + delta), low_start, axis=1)
    del foot_low
    far_group = group[far_rows]
    foot_far = foot_of(far_rows)
    d_far = d_row[far_rows][None, :]
    d2 = np.full((rotations, groups), -np.inf)
    if far_rows.size:
        has = np.unique(far_group)
        d2[:, has] = np.maximum.reduceat(np.where(foot_far, d_far, -np.inf),
                                         np.searchsorted(far_group, has), axis=1)
    hit = foot_far & (d_far >= d2[:, far_group] - delta)
    r, e = np.nonzero(hit)
    # Hits come rotation by rotation, rows in group order: each candidate's are contiguous,
    # so one reduceat gives finger 2's contact count and normal sum per candidate.
    cell = r * groups + far_group[e]
    count2 = np.zeros(cells)
    sums = np.zeros((cells, 3))
    if cell.size:
        first = np.flatnonzero(np.r_[True, cell[1:] != cell[:-1]])
        owner = cell[first]
        count2[owner] = np.diff(np.r_[first, cell.size])
        sums[owner] = np.add.reduceat(normals[pairs.voxel[far_rows[e]]], first, axis=0)
    count2 = count2.reshape(rotations, groups)
    sums = sums.reshape(rotations, groups, 3)
    # no far row in the footprint: d2 is the near rows' (≤ δ), which only rejects
    d2 = np.where(count2 > 0, d2, delta)
    contacts = np.rint(count1 + count2).astype(np.int64)
    length = np.linalg.norm(sums, axis=-1)
    facing = np.einsum("rgk,gk->rg", sums, x) > np.cos(config.opposition_angle) * length
    width = d2 - d1

    reject = np.zeros(d2.shape, dtype=np.int8)
    reject[~facing] = Reject.NOT_OPPOSED
    reject[width > hand.max_opening + width_tolerance(config) + _EPS] = Reject.TOO_WIDE
    reject[(width <= 2 * delta) | (count2 == 0)] = Reject.NO_FAR_SIDE
    reject[d1 < -finger1_tolerance(x, config)[None, :] - _EPS] = Reject.FINGER1_COLLIDES

    s0 = config.s0
    ok = reject == Reject.NONE
    f1 = np.full(d2.shape, np.inf)
    safe = np.maximum(contacts, 1)
    f1[ok] = np.where(contacts[ok] >= s0, 1.0, np.exp(s0 / safe[ok]))
    farthest = None
    if want_farthest:
        # the lowest-numbered voxel at d2: independent of the rows' order within a group
        r, e = np.nonzero(foot_far & (d_far >= d2[:, far_group]))
        cell = r * groups + far_group[e]  # non-decreasing: rotation-major, groups in order
        farthest = np.full(rotations * groups, -1, dtype=np.int64)
        if cell.size:
            first = np.flatnonzero(np.r_[True, cell[1:] != cell[:-1]])
            farthest[cell[first]] = np.minimum.reduceat(pairs.voxel[far_rows[e]], first)
        farthest = farthest.reshape(rotations, groups)
    return ContactResult(f1, np.where(ok, width, np.nan), np.where(ok, contacts, 0), reject,
                         farthest, np.where(ok, d1, np.nan))


def settled_at_once(pairs: PairTable, x: Array, cos: Array, sin: Array, config: PlannerConfig
                    ) -> NDArray[np.int8]:
    """The rejection (R×G) that a few rows decide alone, NONE where the rest must be seen.

    A footprint row behind finger 1 beyond its tolerance makes d1 < −τ (finger 1
    collides, the rule that outranks the others); one beyond the widest opening makes
    d2 − d1 > that opening with d1 ≤ 0 (too wide: the row is finger 2's and counts as
    its contact, so "no far side" cannot hold). Those *extreme* rows are few: their
    footprints at every rotation are cheap, and the candidates they settle need no other
    row. ``cos``/``sin``: R×1, the same rotations for every group.
    """
    groups = len(pairs.group_start)
    too_wide = config.hand.max_opening + width_tolerance(config) + _EPS
    behind_limit = -finger1_tolerance(x, config) - _EPS
    behind = pairs.d < behind_limit[pairs.group]
    wide = pairs.d > too_wide
    code = np.zeros((cos.shape[0], groups), dtype=np.int8)
    for rows, label in ((np.flatnonzero(wide), Reject.TOO_WIDE),
                        (np.flatnonzero(behind), Reject.FINGER1_COLLIDES)):
        if rows.size:
            r, e = np.nonzero(footprint(pairs.a[rows], pairs.b[rows], cos, sin, config))
            code[r, pairs.group[rows[e]]] = label
    return code


def evaluate_grid(pairs: PairTable, normals: Array, x: Array, cos: Array, sin: Array,
                  config: PlannerConfig) -> ContactResult:
    """:func:`evaluate_contacts` for every rotation (R×1 ``cos``/``sin``) of every group,
    pads centred, with the same results, on fewer rows.

    The candidates that :func:`settled_at_once` rejects keep that rejection (a group it
    rejects at every rotation is not evaluated at all). For the others no extreme row is
    in the footprint, so those rows go. And a row inside the pad's inscribed circle is in
    every footprint: on finger 2's side the farthest such row bounds d2 from below, so a
    row more than δ nearer never is finger 2's stop or contact; on finger 1's side the
    nearest bounds d1 from above, so a row more than δ beyond it never counts. Those rows
    go too; what is left gives the same d1, d2, contacts and normal sums.
    """
    code = settled_at_once(pairs, x, cos, sin, config)
    open_groups = np.flatnonzero((code == Reject.NONE).any(axis=0))
    if open_groups.size == 0:
        shape = code.shape
        return ContactResult(np.full(shape, np.inf), np.full(shape, np.nan),
                             np.zeros(shape, dtype=np.int64), code, None, np.full(shape, np.nan))
    table = pairs if open_groups.size == code.shape[1] else pairs_of(pairs, open_groups)
    delta, group, d = config.contact_threshold, table.group, table.d
    half = 0.5 * min(config.hand.pad_width, config.hand.pad_length)
    inner = table.a * table.a + table.b * table.b <= half * half
    far = d > delta
    groups = len(table.group_start)  # every group has rows (P1's own, at least)
    farthest_inner = np.maximum.reduceat(np.where(inner & far, d, -np.inf), table.group_start)
    nearest_inner = np.minimum.reduceat(np.where(inner & ~far, d, np.inf), table.group_start)
    too_wide = config.hand.max_opening + width_tolerance(config) + _EPS
    behind_limit = (-finger1_tolerance(x, config) - _EPS)[open_groups][group]
    keep = np.where(far, (d >= farthest_inner[group] - delta) & (d <= too_wide),
                    (d <= nearest_inner[group] + delta) & (d >= behind_limit))
    rows = np.flatnonzero(keep)
    kept = PairTable(np.searchsorted(group[rows], np.arange(groups)), group[rows],
                     table.voxel[rows], table.a[rows], table.b[rows], d[rows])
    res = evaluate_contacts(kept, normals, x[open_groups], cos, sin, config)
    f1 = np.full(code.shape, np.inf)
    width = np.full(code.shape, np.nan)
    near = np.full(code.shape, np.nan)
    contacts = np.zeros(code.shape, dtype=np.int64)
    reject = code.copy()
    settled = code[:, open_groups] != Reject.NONE
    f1[:, open_groups] = np.where(settled, np.inf, res.f1)
    width[:, open_groups] = np.where(settled, np.nan, res.width)
    near[:, open_groups] = np.where(settled, np.nan, res.near)
    contacts[:, open_groups] = np.where(settled, 0, res.contacts)
    reject[:, open_groups] = np.where(settled, code[:, open_groups], res.reject)
    return ContactResult(f1, width, contacts, reject, None, near)


def pairs_of(pairs: PairTable, group: NDArray[np.int64]) -> PairTable:
    """A table with one group per entry of ``group`` (indices into ``pairs``' groups,
    repeats allowed): that group's rows, in order."""
    sizes = np.diff(np.append(pairs.group_start, len(pairs.group)))
    counts = sizes[group]
    owner = np.repeat(np.arange(len(group)), counts)
    first = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
    rows = pairs.group_start[group][owner] + np.arange(counts.sum()) - first[owner]
    return PairTable(first, owner, pairs.voxel[rows], pairs.a[rows], pairs.b[rows],
                     pairs.d[rows])
