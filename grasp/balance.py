"""F2, the gravity-balance term (docs/method.md §3, paper eqs. 3–4).

The grasp axis is the line through the grasp origin along x; since the origin lies on the
line through P1 along x, the axis, and so F2, depend on P1 alone, not on the rotation.
Each solid voxel i at r_i exerts the torque τ_i = ((r_i − P1) × ĝ) · x about the axis (unit
mass, unit gravity); m(u) and m(v) sum |τ| on either side of the vertical plane through the
axis, so m(u) − m(v) = Σ τ and m(u) + m(v) = Σ |τ|:

    M = K · |Σ τ| / Σ |τ|;  F2 = 1 if M ≤ M0, exp(M) if M > M0, ∞ if one side is empty.

An axis within the tolerance of gravity feels (almost) no torque: M = 0, F2 = 1.

**[ext]** The contact P1 stands for a voxel: the true axis may lie anywhere within half a
voxel of it. Shifting the axis by s along the lever direction changes every τ_i by
−s·‖ĝ × x‖, so the net torque is taken at the best such axis:
|Σ τ| → max(0, |Σ τ| − N·(v/2)·‖ĝ × x‖) for the N solid voxels (docs/method.md). This is
what lets the centred grasp of a box whose middle falls between two voxel columns score
F2 = 1.

The sums run over the solid's columns along gravity, each weighted by its voxel count
(:func:`_columns`): the same sums, over a few hundred columns instead of a thousand
voxels (docs/method.md).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from grasp.config import PlannerConfig

Array = NDArray[np.float64]


def gravity_balance(
    p1: Array, x: Array, solid: Array, gravity: Array, config: PlannerConfig,
    chunk_elements: int = 1 << 18,
) -> tuple[Array, Array]:
    """(M, F2) for grasp axes through ``p1`` along ``x`` (both P×3) over ``solid`` (S×3)."""
    count = len(solid)
    solid, mass = _columns(solid, gravity)
    lever = np.cross(gravity, x)  # τ_i = (r_i − P1) · (ĝ × x)
    vertical = np.linalg.norm(lever, axis=1) < np.sin(config.axis_gravity_tolerance)
    net = np.empty(len(p1))
    total = np.empty(len(p1))
    positive = np.empty(len(p1))
    step = max(1, chunk_elements // max(1, len(solid)))  # columns, not voxels
    for lo in range(0, len(p1), step):
        sl = slice(lo, lo + step)
        tau = solid @ lever[sl].T - np.einsum("pk,pk->p", p1[sl], lever[sl])[None, :]
        net[sl] = mass @ tau
        total[sl] = mass @ np.abs(tau)
        positive[sl] = mass @ np.clip(tau, 0.0, None)
    negative = total - positive
    slack = count * 0.5 * config.voxel_size * np.linalg.norm(lever, axis=1)
    net = np.maximum(0.0, np.abs(net) - slack)
    tiny = 1e-12 * np.maximum(total, 1e-300)
    one_sided = (positive <= tiny) | (negative <= tiny)
    with np.errstate(invalid="ignore", divide="ignore"):
        moment = config.moment_gain * np.abs(net) / total
    moment = np.where(vertical, 0.0, moment)
    f2 = np.where(moment <= config.moment_threshold, 1.0, np.exp(moment))
    f2 = np.where(one_sided & ~vertical, np.inf, f2)
    return moment, f2


def _columns(solid: Array, gravity: Array) -> tuple[Array, Array]:
    """The solid as its columns along gravity: (one centre per column, voxels in it).

    Every torque τ_i = (r_i − P1)·(ĝ × x) ignores r_i's component along ĝ, so the voxels
    of one column (the same position across gravity) all have the same τ, and each sum
    over voxels is a sum over columns weighted by their voxel counts. When gravity runs
    along a lattice axis the voxels of a column share their other coordinates exactly;
    otherwise most columns hold one voxel and nothing is gained (nor changed).
    """
    if len(solid) == 0:
        return solid, np.zeros(0)
    axis = int(np.argmax(np.abs(gravity)))
    if np.count_nonzero(gravity) != 1:
        return solid, np.ones(len(solid))
    across = np.delete(solid, axis, axis=1)
    keys, first, mass = np.unique(across, axis=0, return_index=True, return_counts=True)
    del keys
    return solid[first], mass.astype(np.float64)
