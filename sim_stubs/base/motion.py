"""The base's motion as its firmware drives it: translational and rotational set-points
reached under acceleration limits, distance moves (MOVE) and heading moves (HEAD,
DHEAD) closed on the base's own odometry, STOP (decelerate) and ESTOP (at once). SI
units inside (m, rad, s); the wire's mm and degrees are converted by the caller."""

from __future__ import annotations

import math
from dataclasses import dataclass

from .models import RobotModel


def wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def _approach(current: float, target: float, accel: float, decel: float, h: float) -> float:
    rate = accel if abs(target) > abs(current) and target * current >= 0 else decel
    step = rate * h
    if abs(target - current) <= step:
        return target
    return current + math.copysign(step, target - current)


@dataclass
class Limits:
    """Current limits (SETV/SETRV/SETA/SETRA change them), SI."""

    v_max: float
    w_max: float
    accel: float
    decel: float
    rot_accel: float
    rot_decel: float

    @classmethod
    def of(cls, m: RobotModel) -> Limits:
        rad = math.radians
        return cls(
            m.trans_vel_max / 1000,
            rad(m.rot_vel_max),
            m.trans_accel / 1000,
            m.trans_decel / 1000,
            rad(m.rot_accel),
            rad(m.rot_decel),
        )


class Drive:
    """Set-points and current wheel-level velocities (v m/s, w rad/s)."""

    MOVE_DONE_M = 0.001
    HEAD_DONE_RAD = math.radians(0.5)

    def __init__(self, model: RobotModel) -> None:
        self.model = model
        self.limits = Limits.of(model)
        self.v = 0.0
        self.w = 0.0
        self.v_target = 0.0
        self.w_target = 0.0
        self.move_left: float | None = None  # m still to go in a MOVE
        self.head_target: float | None = None  # rad, odometric heading of a HEAD

    # -- commands ----------------------------------------------------------------------

    def vel(self, v: float) -> None:
        self.move_left = None
        self.v_target = max(-self.limits.v_max, min(self.limits.v_max, v))

    def rvel(self, w: float) -> None:
        self.head_target = None
        self.w_target = max(-self.limits.w_max, min(self.limits.w_max, w))

    def move(self, distance: float) -> None:
        """A distance move replaces the velocity set-point (0 once it is done)."""
        self.move_left = distance
        self.v_target = 0.0

    def head(self, heading: float) -> None:
        """A heading move replaces the rotational set-point (0 once it is done)."""
        self.head_target = wrap(heading)
        self.w_target = 0.0

    def stop(self) -> None:
        self.v_target = self.w_target = 0.0
        self.move_left = self.head_target = None

    def estop(self) -> None:
        self.stop()
        self.v = self.w = 0.0

    @property
    def moving(self) -> bool:
        return bool(self.v or self.w or self.move_left or self.head_target is not None)

    # -- one step ----------------------------------------------------------------------

    def step(self, h: float, heading: float, halted: bool, blocked: bool) -> tuple[float, float]:
        """Advance the velocities by `h` s. `heading`: the odometric heading (rad);
        `halted`: the watchdog holds the base (decelerate, keep the set-points);
        `blocked`: stalled wheels or motors off (velocity 0 at once). Returns (v, w)."""
        if blocked:
            self.v = self.w = 0.0
            return 0.0, 0.0
        lim = self.limits
        v_t, w_t = self.v_target, self.w_target
        if self.move_left is not None:
            left = self.move_left
            if abs(left) < self.MOVE_DONE_M and abs(self.v) < 0.02:
                self.move_left, v_t = None, 0.0
            else:
                v_t = math.copysign(min(lim.v_max, math.sqrt(2 * lim.decel * abs(left))), left)
        if self.head_target is not None:
            err = wrap(self.head_target - heading)
            if abs(err) < self.HEAD_DONE_RAD and abs(self.w) < math.radians(3):
                self.head_target, w_t = None, 0.0
            else:
                w_t = math.copysign(min(lim.w_max, math.sqrt(2 * lim.rot_decel * abs(err))), err)
        if halted:
            v_t = w_t = 0.0
        self.v = _approach(self.v, v_t, lim.accel, lim.decel, h)
        self.w = _approach(self.w, w_t, lim.rot_accel, lim.rot_decel, h)
        return self.v, self.w

    def travelled(self, odometric_distance: float) -> None:
        """Account a step's odometric distance against a running MOVE."""
        if self.move_left is not None:
            self.move_left -= odometric_distance
