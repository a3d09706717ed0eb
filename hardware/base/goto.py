"""A simple controller for a relative pose goal (pure): turn to face the goal point,
drive to it steering onto the line, turn to the goal heading — the same plan
`ekf.planned_poses` assumes when it predicts the covariance at the stop pose. Poses
(x, y, theta) in one frame (the node uses odom), SI units."""

from __future__ import annotations

import math
from dataclasses import dataclass

from .geometry import Pose, relative, wrap_angle


@dataclass(frozen=True)
class GotoGains:
    """Speeds (m/s, rad/s), proportional gains (1/s), tolerances (m, rad)."""

    v_max: float = 0.4
    w_max: float = 1.0
    k_distance: float = 0.7  # × distance ≤ the deceleration the base can follow
    k_heading: float = 2.5
    position_tolerance: float = 0.01
    heading_tolerance: float = 0.01
    face_tolerance: float = 0.05  # rad: start driving when facing the goal this well
    v_min: float = 0.02  # the wire's resolution is 1 mm/s and 1 deg/s: never stall short
    w_min: float = 0.05


@dataclass(frozen=True)
class GotoStep:
    v: float
    w: float
    phase: str  # "face" | "drive" | "align" | "done"
    remaining: float  # m of drive plus 0.2 m per rad of turn still to go


TURN_WEIGHT = 0.2  # m per rad when progress adds turns to distances


def remaining_path(pose: Pose, goal: Pose, gains: GotoGains) -> float:
    dx, dy, dth = relative(pose, goal)
    dist = math.hypot(dx, dy)
    if dist <= gains.position_tolerance:
        return TURN_WEIGHT * abs(dth)
    face = abs(math.atan2(dy, dx))
    last = abs(wrap_angle(goal[2] - math.atan2(goal[1] - pose[1], goal[0] - pose[0])))
    return dist + TURN_WEIGHT * (face + last)


def step(pose: Pose, goal: Pose, phase: str, gains: GotoGains) -> GotoStep:
    """The command for the current `pose` toward `goal` in `phase` (start with "face")."""
    dx, dy, dth = relative(pose, goal)
    dist = math.hypot(dx, dy)
    bearing = math.atan2(dy, dx)
    rem = remaining_path(pose, goal, gains)

    def clip(value: float, limit: float, least: float) -> float:
        return math.copysign(min(max(abs(value), least), limit), value)

    if phase in ("face", "drive") and dist <= gains.position_tolerance:
        phase = "align"
    if phase == "face":
        if abs(bearing) <= gains.face_tolerance:
            phase = "drive"
        else:
            w = clip(gains.k_heading * bearing, gains.w_max, gains.w_min)
            return GotoStep(0.0, w, phase, rem)
    if phase == "drive":
        if dx <= 0.0:  # passed the goal point: what is left is lateral, finish by turning
            phase = "align"
        else:
            v = clip(gains.k_distance * dist, gains.v_max, gains.v_min)
            w = clip(gains.k_heading * bearing, gains.w_max, 0.0)
            return GotoStep(v, w, phase, rem)
    if abs(dth) <= gains.heading_tolerance:
        return GotoStep(0.0, 0.0, "done", 0.0)
    return GotoStep(0.0, clip(gains.k_heading * dth, gains.w_max, gains.w_min), "align", rem)
