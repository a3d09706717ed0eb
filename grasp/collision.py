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
from grasp.hand import approach_opening, hand_boxes, lowest_point

Array = NDArray[np.float64]
_FIT = 0.0005
"""Clearance (m) between the open pads and the voxel centres that set the grasp's width."""


def below_table(
    poses: Array, width: Array, table: float, config: PlannerConfig
) -> NDArray[np.bool_]:
    """True where some part of the hand (exact geometry, no margin; the boxes of
    :func:`grasp.hand.hand_boxes`, swept from the pregrasp) dips below the table."""
    hand = config.hand
    boxes = hand_boxes(hand, width, opening=approach_opening(hand, width),
                       approach=hand.approach_distance)
    return lowest_point(poses, boxes) < table + config.table_clearance - 1e-12


def hand_collides(
    poses: Array, width: Array, solid: Array, config: PlannerConfig,
    chunk_elements: int = 1 << 19,
) -> NDArray[np.bool_]:
    """True where the hand at ``poses`` (C×4×4 grasp frames) hits the object's voxels
    (the table is :func:`below_table`'s).

    The boxes are :func:`grasp.hand.hand_boxes`' (closed fingers, open fingers and palm
    swept from the pregrasp), grown by the margin as the module docstring says. The hand
    is symmetric in x, so the boxes are tested on |x|. Poses go in chunks that keep the
    pose × voxel arrays in cache.
    """
    hit = np.zeros(len(poses), dtype=bool)
    if len(poses) == 0:
        return hit
    hand, m = config.hand, config.margin
    recess = min(config.contact_threshold, m)
    boxes = {b.name: b for b in hand_boxes(hand, width, opening=approach_opening(hand, width),
                                           approach=hand.approach_distance)}
    closed, opened_box, palm = boxes["finger2"], boxes["open2"], boxes["palm"]
    y_lim = closed.half[0, 1] + m
    # the open pads' faces, never inside the voxels that set the width: a margin that
    # reaches in past those would reject objects the open hand fits around
    face = np.maximum(opened_box.lo[:, 0], 0.5 * width + _FIT)
    inner = np.minimum(m, face - 0.5 * width - _FIT)
    t = hand.finger_thickness
    solid_t = np.ascontiguousarray(solid.T)
    step = max(1, chunk_elements // max(1, len(solid)))
    # Each pose's boxes lie within a sphere about a point on its approach axis: poses go in
    # chunks of neighbours (sorted along the solid's longest extent), and a chunk meets
    # only the voxels in the box around its spheres, so the cost follows the voxels near
    # the hand, not poses × voxels.
    z_lo = min(b.lo[0, 2] for b in (closed, opened_box, palm)) - m
    z_hi = max(b.hi[0, 2] for b in (closed, opened_box, palm)) + m
    x_hi = np.maximum.reduce([closed.hi[:, 0] + m, face + t + m, palm.hi[:, 0] + m])
    radius = np.sqrt(x_hi**2 + y_lim**2 + (0.5 * (z_hi - z_lo)) ** 2) + 1e-6
    centre = poses[:, :3, 3] + 0.5 * (z_lo + z_hi) * poses[:, :3, 2]
    local_only = len(solid) > 4 * step  # smaller: every chunk's box holds most voxels
    order = (np.argsort(centre[:, int(np.argmax(np.ptp(solid, axis=0)))], kind="stable")
             if local_only else np.arange(len(poses)))
    for lo in range(0, len(poses), step):
        sl = order[lo:lo + step]
        near_t = solid_t
        if local_only:
            low = (centre[sl] - radius[sl, None]).min(axis=0)
            high = (centre[sl] + radius[sl, None]).max(axis=0)
            inside_box = np.all((solid >= low) & (solid <= high), axis=1)
            if not inside_box.any():
                continue
            if inside_box.mean() < 0.8:
                near_t = np.ascontiguousarray(solid_t[:, inside_box])
        rot, origin = poses[sl, :3, :3], poses[sl, :3, 3]
        offset = np.einsum("ck,ckj->cj", origin, rot)[:, :, None]  # origin in hand axes
        local = np.matmul(rot.transpose(0, 2, 1), near_t)  # C×3×S, BLAS: ~5× einsum's speed
        local -= offset
        local = local.astype(np.float32)
        ax, z = np.abs(local[:, 0]), local[:, 2]
        slab = np.abs(local[:, 1]) <= y_lim

        def along_z(b, z=z):  # the boxes' z-extents do not depend on the width
            return (z >= b.lo[0, 2] - m) & (z <= b.hi[0, 2] + m)

        inside = (
            ((ax >= (closed.lo[sl, 0] + recess)[:, None])
             & (ax <= (closed.hi[sl, 0] + m)[:, None]) & along_z(closed))
            | ((ax >= (face[sl] - inner[sl])[:, None]) & (ax <= (face[sl] + t + m)[:, None])
               & along_z(opened_box))
            | ((ax <= (palm.hi[sl, 0] + m)[:, None]) & along_z(palm))
        )
        hit[sl] |= (slab & inside).any(axis=1)
    return hit
