"""Hand collision (METHOD.md §6): fingers and palm at the grasp and along the approach.

In the grasp frame (origin between the pads, x closing, z approach) with planned width w,
approach opening W, margin m and contact threshold δ, a solid voxel centre collides when it
lies in one of these boxes (|y| ≤ pad_width/2 + m for all of them):

- the closed fingers at the grasp: x ∈ [−w/2 − t − m, −w/2 − δ] and mirrored, |z| ≤ L/2 + m
  (the pad faces are recessed by δ: voxels within δ of a pad are its contacts);
- the open fingers swept from the pregrasp, ``approach_distance`` back along −z:
  x ∈ [−W/2 − t − m, −W/2 + m] and mirrored, z ∈ [−L/2 − D − m, L/2 + m];
- the palm swept likewise: |x| ≤ palm_width/2 + m, z ∈ [−L/2 − depth − D − m, −L/2 + m].

Closing from W to w happens inside the pad rectangle, which F1 already keeps clear. No
corner of any of these boxes may lie below the table plane z = table (+ clearance).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from grasp.config import PlannerConfig

Array = NDArray[np.float64]


def _boxes(width: Array, config: PlannerConfig, margin: float) -> Array:
    """C×B×2×3 boxes (lower, upper corner) in the grasp frame, grown by ``margin``."""
    hand, m, delta = config.hand, margin, config.contact_threshold
    t, hl, hw = hand.finger_thickness, 0.5 * hand.pad_length, 0.5 * hand.pad_width
    reach = hand.approach_distance
    opening = np.array([hand.approach_opening(w) for w in width]) if hand.approach_margin \
        is not None else np.full_like(width, hand.max_opening)
    half_w, half_o = 0.5 * width, 0.5 * opening
    one = np.ones_like(width)
    y0, y1 = -(hw + m) * one, (hw + m) * one
    zf0, zf1 = -(hl + m) * one, (hl + m) * one
    zs0 = -(hl + reach + m) * one
    zp0, zp1 = -(hl + hand.palm_depth + reach + m) * one, (-hl + m) * one
    xp = (0.5 * hand.palm_width + m) * one
    recess = min(delta, m) if m > 0 else 0.0
    boxes = [
        ((-half_w - t - m, y0, zf0), (-half_w - recess, y1, zf1)),
        ((half_w + recess, y0, zf0), (half_w + t + m, y1, zf1)),
        ((-half_o - t - m, y0, zs0), (-half_o + m, y1, zf1)),
        ((half_o - m, y0, zs0), (half_o + t + m, y1, zf1)),
        ((-xp, y0, zp0), (xp, y1, zp1)),
    ]
    return np.stack([np.stack([np.stack(lo, -1), np.stack(hi, -1)], 1) for lo, hi in boxes], 1)


def below_table(
    poses: Array, width: Array, table: float, config: PlannerConfig
) -> NDArray[np.bool_]:
    """True where a corner of the hand (exact geometry, no margin) lies below the table."""
    boxes = _boxes(width, config, 0.0)
    sel = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)])
    corners = np.stack([boxes[:, :, sel[:, c], c] for c in range(3)], -1)  # C×B×8×3
    world_z = poses[:, None, None, 2, 3] + np.einsum("cbnk,ck->cbn", corners, poses[:, 2, :3])
    return (world_z < table + config.table_clearance - 1e-12).any(axis=(1, 2))


def hand_collides(
    poses: Array, width: Array, solid: Array, table: float | None, config: PlannerConfig,
    chunk_elements: int = 1 << 19,
) -> NDArray[np.bool_]:
    """True where the hand at ``poses`` (C×4×4 grasp frames) hits the object or the table.

    All boxes share the slab |y| ≤ pad_width/2 + m and lie at z ≤ L/2 + m; the hand is
    symmetric in x, so the boxes are tested on |x|. Poses go in chunks that keep the
    pose × voxel arrays in cache.
    """
    hit = np.zeros(len(poses), dtype=bool)
    if table is not None:
        hit |= below_table(poses, width, table, config)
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
        local = np.einsum("ckj,ks->cjs", rot, solid_t) - offset  # C×3×S: x, y, z rows
        ax, z = np.abs(local[:, 0]), local[:, 2]
        slab = (np.abs(local[:, 1]) <= y_lim) & (z <= z_lim)
        gap = ax - 0.5 * width[sl, None]  # distance outside a closed pad face
        opened = ax - half_open[sl, None]  # distance outside an open pad face
        inside = (
            ((gap >= recess) & (gap <= t + m) & (z >= -z_lim))  # closed fingers
            | ((opened >= -m) & (opened <= t + m) & (z >= sweep_z))  # open fingers, swept
            | ((ax <= palm_x) & (z <= -hl + m) & (z >= palm_z))  # palm, swept
        )
        hit[sl] |= (slab & inside).any(axis=1)
    return hit
