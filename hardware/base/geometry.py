"""Planar pose algebra for the base (pure): poses are (x, y, theta) in m and rad;
increments are (dx, dy, dtheta) expressed in the frame of the pose they start from."""

from __future__ import annotations

import math
from collections.abc import Sequence

Pose = tuple[float, float, float]


def wrap_angle(a: float) -> float:
    """`a` wrapped to [−π, π)."""
    return (a + math.pi) % (2 * math.pi) - math.pi


def relative(start: Sequence[float], end: Sequence[float]) -> Pose:
    """The increment that takes `start` to `end`, in `start`'s frame."""
    dx, dy = end[0] - start[0], end[1] - start[1]
    c, s = math.cos(start[2]), math.sin(start[2])
    return (c * dx + s * dy, -s * dx + c * dy, wrap_angle(end[2] - start[2]))


def compose(pose: Sequence[float], delta: Sequence[float]) -> Pose:
    """`pose` moved by the increment `delta` (given in `pose`'s frame)."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    return (
        pose[0] + c * delta[0] - s * delta[1],
        pose[1] + s * delta[0] + c * delta[1],
        wrap_angle(pose[2] + delta[2]),
    )
