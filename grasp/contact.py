"""F1, the contact-area term (METHOD.md §3, paper eq. 2), vectorised over candidates.

In the candidate frame with origin P1 (voxel centres as points, d = (c − P1)·x):
the *footprint* is the voxels whose (y, z) lies within the pad rectangle; a footprint voxel
with d < −δ protrudes past finger 1 (rejected); finger 2 stops at d2 = max d over the
footprint, the grasp width; the contacts are S = |{d ≤ δ}| + |{d ≥ d2 − δ}| over the
footprint; F1 = ∞ when d2 ≤ 2δ, d2 > the max opening, or finger 2's contacts do not face
finger 1 (their mean normal beyond the opposition angle of +x); else F1 = 1 when S ≥ S0 and
exp(S0 / S) below.

The work is organised as a table of (P1, voxel) *pairs* whose in-plane distance could put
the voxel in the pad rectangle at some rotation; each rotation then is one broadcast over
that table and each per-candidate quantity one ``reduceat`` over its rows.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np
from numpy.typing import NDArray

from grasp.config import PlannerConfig

Array = NDArray[np.float64]
_EPS = 1e-9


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


def pair_table(
    centres: Array, p1: NDArray[np.int64], x: Array, z0: Array, y0: Array,
    config: PlannerConfig, chunk_elements: int = 1 << 21,
) -> tuple[NDArray[np.int8], PairTable]:
    """Per P1, the rejection that holds at every rotation, and the pair rows of the others.

    Rows are the voxels within the pad rectangle's circumscribed circle (in-plane) of each
    P1, P1 itself included; the surviving P1s are the table's groups, in order. A voxel
    within the *inscribed* circle is in the footprint whatever the rotation: one behind
    finger 1 or beyond the opening rules its P1 out at once, before any row is kept.
    """
    hand, delta = config.hand, config.contact_threshold
    r2 = (0.5 * hand.pad_width) ** 2 + (0.5 * hand.pad_length) ** 2 + _EPS
    inner2 = min(hand.pad_width, hand.pad_length) ** 2 / 4
    code = np.zeros(len(p1), dtype=np.int8)
    rows: list[tuple[NDArray, ...]] = []
    n = len(centres)
    step = max(1, chunk_elements // max(1, n))
    centres_t = np.ascontiguousarray(centres.T)
    kept = 0
    for lo in range(0, len(p1), step):
        sl = slice(lo, lo + step)
        own = centres[p1[sl]]
        # (c_v − c_p)·e_p for each axis e: one matrix product and a per-row offset.
        a = z0[sl] @ centres_t
        a -= np.einsum("pk,pk->p", own, z0[sl])[:, None]
        b = y0[sl] @ centres_t
        b -= np.einsum("pk,pk->p", own, y0[sl])[:, None]
        d = x[sl] @ centres_t
        d -= np.einsum("pk,pk->p", own, x[sl])[:, None]
        rho2 = a * a + b * b
        inner = rho2 <= inner2
        chunk = code[sl]
        chunk[(inner & (d > hand.max_opening + 1e-9)).any(axis=1)] = Reject.TOO_WIDE
        chunk[(inner & (d < -delta)).any(axis=1)] = Reject.FINGER1_COLLIDES
        live = np.flatnonzero(chunk == Reject.NONE)
        flat = np.flatnonzero(rho2[live] <= r2)
        g, v = live[flat // n], flat % n
        rows.append((np.searchsorted(live, g) + kept, v, a[g, v], b[g, v], d[g, v]))
        kept += live.size
    if len(rows) == 1:
        group, voxel, a, b, d = rows[0]
    else:
        group, voxel, a, b, d = (np.concatenate([r[i] for r in rows]) for i in range(5))
    start = np.flatnonzero(np.r_[True, group[1:] != group[:-1]]) if group.size else group
    return code, PairTable(start, group, voxel, a, b, d)


def footprint(a: Array, b: Array, cos: Array, sin: Array, config: PlannerConfig
              ) -> NDArray[np.bool_]:
    """Which rows lie inside the pad rectangle at each rotation (R×E or 1×E).

    In float32, in place: this is the planner's largest array, and 0.1 µm is plenty.
    """
    a32, b32 = a.astype(np.float32)[None, :], b.astype(np.float32)[None, :]
    c32, s32 = cos.astype(np.float32), sin.astype(np.float32)
    y = b32 * c32
    y -= a32 * s32
    z = a32 * c32
    z += b32 * s32
    np.abs(y, out=y)
    np.abs(z, out=z)
    tol = 1e-7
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


def evaluate_contacts(
    pairs: PairTable,
    normals: Array,
    x: Array,
    cos: Array,
    sin: Array,
    config: PlannerConfig,
    want_farthest: bool = False,
) -> ContactResult:
    """F1 for every rotation (rows of ``cos``/``sin``) of every group.

    ``cos``/``sin`` are R×1 (the same angles for every group) or 1×E (one angle per row,
    shared within a group: one candidate per group). ``x`` holds each group's closing axis.
    """
    hand, delta = config.hand, config.contact_threshold
    d = pairs.d[None, :]
    foot = footprint(pairs.a, pairs.b, cos, sin, config)
    start, group = pairs.group_start, pairs.group
    rotations, groups = foot.shape[0], len(start)
    cells = rotations * groups

    def per_candidate(r: NDArray[np.int64], e: NDArray[np.int64], rows: NDArray[np.int64],
                      weights: Array | None = None) -> Array:
        """Sum over the (rotation r, row rows[e]) hits of each candidate (rotation, group)."""
        return np.bincount(r * groups + group[rows[e]], weights, cells).reshape(rotations, groups)

    # Rows are split once by depth: finger 1 may only touch rows near d = 0 (its contacts)
    # or behind it (a collision); finger 2's contacts lie beyond d = δ.
    d_row = pairs.d
    behind_rows = np.flatnonzero(d_row < -delta)
    near_rows = np.flatnonzero(np.abs(d_row) <= delta)
    far_rows = np.flatnonzero(d_row > delta)
    r, e = np.nonzero(foot[:, behind_rows])
    behind = per_candidate(r, e, behind_rows) > 0
    d2 = np.maximum.reduceat(np.where(foot, d, -np.inf), start, axis=1)
    r, e = np.nonzero(foot[:, near_rows])
    near1 = per_candidate(r, e, near_rows)  # every candidate has P1 itself here
    hit = foot[:, far_rows] & (d_row[far_rows] >= d2[:, group[far_rows]] - delta)
    r, e = np.nonzero(hit)
    # Hits come rotation by rotation, rows in group order: each candidate's are contiguous,
    # so one reduceat gives finger 2's contact count and normal sum per candidate.
    cell = r * groups + group[far_rows[e]]
    far = np.zeros(cells)
    sums = np.zeros((cells, 3))
    if cell.size:
        first = np.flatnonzero(np.r_[True, cell[1:] != cell[:-1]])
        owner = cell[first]
        far[owner] = np.diff(np.r_[first, cell.size])
        sums[owner] = np.add.reduceat(normals[pairs.voxel[far_rows]][e], first, axis=0)
    far = far.reshape(rotations, groups)
    sums = sums.reshape(rotations, groups, 3)
    contacts = np.rint(near1 + far).astype(np.int64)
    length = np.linalg.norm(sums, axis=-1)
    facing = np.einsum("rgk,gk->rg", sums, x) > np.cos(config.opposition_angle) * length

    reject = np.zeros(d2.shape, dtype=np.int8)
    reject[~facing] = Reject.NOT_OPPOSED
    reject[d2 > hand.max_opening + _EPS] = Reject.TOO_WIDE
    reject[d2 <= 2 * delta] = Reject.NO_FAR_SIDE
    reject[behind] = Reject.FINGER1_COLLIDES

    s0 = config.s0
    ok = reject == Reject.NONE
    f1 = np.full(d2.shape, np.inf)
    safe = np.maximum(contacts, 1)
    f1[ok] = np.where(contacts[ok] >= s0, 1.0, np.exp(s0 / safe[ok]))
    farthest = None
    if want_farthest:
        r, e = np.nonzero(foot & (d >= d2[:, group]))
        cell, first = np.unique(r * groups + group[e], return_index=True)
        farthest = np.full(cells, -1, dtype=np.int64)
        farthest[cell] = pairs.voxel[e[first]]
        farthest = farthest.reshape(rotations, groups)
    return ContactResult(f1, np.where(ok, d2, np.nan), contacts, reject, farthest)
