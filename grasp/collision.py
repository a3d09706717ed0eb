"""Hand collision (docs/method.md §6): fingers and palm at the grasp and along the approach.

In the grasp frame (origin between the pads, x closing, z approach) with planned width w,
approach opening W, margin m and contact threshold δ, a solid voxel centre collides when it
lies in one of these boxes (|y| ≤ pad_width/2 + m for all of them):

- the closed fingers at the grasp: x ∈ [−w/2 − t − m, −w/2 − δ] and mirrored, |z| ≤ L/2 + m
  (the pad faces are recessed by δ: voxels within δ of a pad are its contacts);
- the open fingers swept from the pregrasp, ``approach_distance`` back along −z:
  x ∈ [−W'/2 − t − m, −W'/2 + m'] and mirrored, z ∈ [−L/2 − D − m, L/2 + m], where
  W' = max(W, w + 1 mm) and the inner margin m' = min(m, (W' − w)/2 − 0.5 mm): **[ext]**
  the margin never reaches in past the voxels that set the width, so an object narrower
  than the opening is not rejected for voxel quantisation (docs/method.md);
- the palm swept likewise: |x| ≤ palm_width/2 + m, z ∈ [−L/2 − depth − D − m, −L/2 + m].

Closing from W to w happens inside the pad rectangle, which F1 already keeps clear. No
corner of any of these boxes may lie below the table plane z = table (+ clearance).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from grasp.config import PlannerConfig

Array = NDArray[np.float64]
_FIT = 0.0005
"""Clearance (m) between the open pads and the voxel centres that set the grasp's width."""


def below_table(
    poses: Array, width: Array, table: float, config: PlannerConfig
) -> NDArray[np.bool_]:
    """True where some part of the hand (exact geometry, no margin) dips below the table.

    Each part is a box with centre c and half-sizes h in the grasp frame; its lowest point
    is at height c·r − h·|r| relative to the grasp origin, r being the z-components of the
    frame's axes. The fingers come in mirrored pairs (±x): the lower one has −|c_x·r_x|.
    """
    hand = config.hand
    t, hw, hl = hand.finger_thickness, 0.5 * hand.pad_width, 0.5 * hand.pad_length
    reach, depth = hand.approach_distance, hand.palm_depth
    rx, ry, rz = poses[:, 2, 0], poses[:, 2, 1], poses[:, 2, 2]
    ax, ay, az = np.abs(rx), np.abs(ry), np.abs(rz)
    half_open = 0.5 * (np.full_like(width, hand.max_opening) if hand.approach_margin is None
                       else np.minimum(hand.max_opening, width + hand.approach_margin))
    parts = (  # (|centre x|, centre z, half x, half z); every part has half y = pad_width/2
        (0.5 * width + 0.5 * t, 0.0, 0.5 * t, hl),  # closed fingers at the grasp
        (half_open + 0.5 * t, -0.5 * reach, 0.5 * t, hl + 0.5 * reach),  # open, swept
        (0.0, -hl - 0.5 * (depth + reach), 0.5 * hand.palm_width, 0.5 * (depth + reach)),
    )
    lowest = np.full(len(poses), np.inf)
    for cx, cz, hx, hz in parts:
        low = -np.abs(cx * rx) + cz * rz - (hx * ax + hw * ay + hz * az)
        lowest = np.minimum(lowest, low)
    return poses[:, 2, 3] + lowest < table + config.table_clearance - 1e-12


def hand_collides(
    poses: Array, width: Array, solid: Array, config: PlannerConfig,
    chunk_elements: int = 1 << 19,
) -> NDArray[np.bool_]:
    """True where the hand at ``poses`` (C×4×4 grasp frames) hits the object's voxels
    (the table is :func:`below_table`'s).

    All boxes share the slab |y| ≤ pad_width/2 + m and lie at z ≤ L/2 + m; the hand is
    symmetric in x, so the boxes are tested on |x|. Poses go in chunks that keep the
    pose × voxel arrays in cache.
    """
    hit = np.zeros(len(poses), dtype=bool)
    if len(poses) == 0:
        return hit
    hand, m = config.hand, config.margin
    recess = min(config.contact_threshold, m)
    t, hl = hand.finger_thickness, 0.5 * hand.pad_length
    y_lim, z_lim = 0.5 * hand.pad_width + m, hl + m
    sweep_z = -(hl + hand.approach_distance + m)
    palm_z = sweep_z - hand.palm_depth
    palm_x = 0.5 * hand.palm_width + m
    half_open = 0.5 * (np.full_like(width, hand.max_opening) if hand.approach_margin is None
                       else np.minimum(hand.max_opening, width + hand.approach_margin))
    solid_t = np.ascontiguousarray(solid.T)
    step = max(1, chunk_elements // max(1, len(solid)))
    for lo in range(0, len(poses), step):
        sl = slice(lo, lo + step)
        rot, origin = poses[sl, :3, :3], poses[sl, :3, 3]
        offset = np.einsum("ck,ckj->cj", origin, rot)[:, :, None]  # origin in hand axes
        local = (np.einsum("ckj,ks->cjs", rot, solid_t) - offset).astype(np.float32)  # C×3×S
        ax, z = np.abs(local[:, 0]), local[:, 2]
        slab = (np.abs(local[:, 1]) <= y_lim) & (z <= z_lim)
        gap = ax - 0.5 * width[sl, None]  # distance outside a closed pad face
        # the open pads' faces, never inside the voxels that set the width: a margin that
        # reaches in past those would reject objects the open hand fits around
        face = np.maximum(half_open[sl], 0.5 * width[sl] + _FIT)
        inner = np.minimum(m, face - 0.5 * width[sl] - _FIT)[:, None]
        opened = ax - face[:, None]  # distance outside an open pad face
        inside = (
            ((gap >= recess) & (gap <= t + m) & (z >= -z_lim))  # closed fingers
            | ((opened >= -inner) & (opened <= t + m) & (z >= sweep_z))  # open fingers
            | ((ax <= palm_x) & (z <= -hl + m) & (z >= palm_z))  # palm, swept
        )
        hit[sl] |= (slab & inside).any(axis=1)
    return hit
