"""The hand's boxes in the grasp frame: the one definition used by the collision tests, the
table test, the pictures and the physics lift test (docs/method.md §6).

Grasp frame: origin midway between the pads, x closing (finger 1 at −x), z approach (palm →
fingertips), y = z × x. With pad gap ``width`` and, for the approach, the pads ``opening``
apart and the hand coming ``approach`` metres along +z:

- ``finger1``/``finger2``: boxes ``finger_thickness`` × ``pad_width`` × ``pad_length``
  whose pad faces lie at x = ∓width/2 (closed at the grasp);
- ``palm``: ``palm_width`` × ``pad_width`` × ``palm_depth`` behind the fingers
  (z from −pad_length/2 − palm_depth to −pad_length/2);
- with ``approach`` > 0, ``open1``/``open2`` and ``palm`` become the volumes swept from the
  pregrasp: the fingers at x = ∓opening/2 and the palm, each stretched back by ``approach``.

Each box is a centre and half-sizes, arrays over candidates (N) where the widths vary.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from grasp.config import HandGeometry

Array = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class Box:
    """An axis-aligned box of the grasp frame: ``centre`` and ``half`` (N×3, m)."""

    name: str
    centre: Array
    half: Array
    inner_face: str | None = None
    """For a finger: the x side that faces the object ("-" or "+"), else None."""

    @property
    def lo(self) -> Array:
        return self.centre - self.half

    @property
    def hi(self) -> Array:
        return self.centre + self.half


def hand_boxes(hand: HandGeometry, width: ArrayLike, *, opening: ArrayLike | None = None,
               approach: float = 0.0) -> tuple[Box, ...]:
    """The hand's boxes (see the module docstring) for ``width`` (N or scalar, m)."""
    w = np.atleast_1d(np.asarray(width, dtype=float))
    n = len(w)
    t, hw, hl = hand.finger_thickness, 0.5 * hand.pad_width, 0.5 * hand.pad_length

    def box(name, cx, cz, hx, hz, face=None):
        centre, half = np.zeros((n, 3)), np.empty((n, 3))
        centre[:, 0], centre[:, 2] = cx, cz
        half[:, 0], half[:, 1], half[:, 2] = hx, hw, hz
        return Box(name, centre, half, face)

    boxes = [box("finger1", -(0.5 * w + 0.5 * t), 0.0, 0.5 * t, hl, "+"),
             box("finger2", 0.5 * w + 0.5 * t, 0.0, 0.5 * t, hl, "-")]
    depth, d = hand.palm_depth, approach
    if d > 0:
        o = np.atleast_1d(np.asarray(hand.max_opening if opening is None else opening, float))
        boxes += [box("open1", -(0.5 * o + 0.5 * t), -0.5 * d, 0.5 * t, hl + 0.5 * d, "+"),
                  box("open2", 0.5 * o + 0.5 * t, -0.5 * d, 0.5 * t, hl + 0.5 * d, "-")]
    boxes.append(box("palm", 0.0, -hl - 0.5 * (depth + d), 0.5 * hand.palm_width,
                     0.5 * (depth + d)))
    return tuple(boxes)


def approach_opening(hand: HandGeometry, width: Array) -> Array:
    """The pads' gap during the approach (m) for planned widths ``width``."""
    w = np.asarray(width, dtype=float)
    if hand.approach_margin is None:
        return np.full_like(w, hand.max_opening)
    return np.minimum(hand.max_opening, w + hand.approach_margin)


def lowest_point(poses: Array, boxes: tuple[Box, ...]) -> Array:
    """Lowest z (m) of the boxes with the grasp frames at ``poses`` (N×4×4): for a box with
    centre c and half-sizes h, c·r − h·|r| above the origin, r the frame axes' z-components."""
    r = poses[:, 2, :3]
    lowest = np.full(len(poses), np.inf)
    for b in boxes:
        low = np.einsum("nk,nk->n", b.centre, r) - np.einsum("nk,nk->n", b.half, np.abs(r))
        lowest = np.minimum(lowest, low)
    return poses[:, 2, 3] + lowest
