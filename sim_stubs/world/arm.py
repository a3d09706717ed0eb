"""The world's own model of the Katana 6M180 arm (docs/sim.md, "The arm").

Nothing here is shared with the drivers in ``hardware/``: the simulated world keeps its own
copy of the published numbers, so that a wrong constant in a driver shows up as a pose
error instead of being silently reproduced by the simulator.

Conventions
-----------
- Joint angles ``q`` (5,) in the ROS convention of katana_description (rad): the KNI angle
  − π for joints 1, 3, 4, 5 (wrapped to [−π, π)), joint 2 unchanged. At q = 0 the arm is
  stretched out horizontally along the arm frame's +x; the elevations above the horizontal
  are q2 (upper arm), q2 + q3 (forearm) and q2 + q3 − q4 (hand).
- Arm frame ``A``: on the joint-1 axis at the shoulder (joint-2) height, z up; it stands
  ``SHOULDER_HEIGHT`` above the mounting plate.
- Tool frame ``T`` = the grasp frame: origin midway between the pads, ``TOOL_LENGTH`` from
  the wrist pitch axis; z = approach, x = closing axis (finger 1 → finger 2), y = z × x.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

UPPER_ARM = 0.190
"""m, shoulder (joint 2) axis to elbow (joint 3) axis."""
FOREARM = 0.139
"""m, elbow axis to wrist pitch (joint 4) axis."""
WRIST_TO_FLANGE = 0.1473
"""m, wrist pitch axis to the gripper flange (KNI L3)."""
FLANGE_TO_TOOL = 0.166
"""m, flange to the grasp origin (KNI L4)."""
TOOL_LENGTH = WRIST_TO_FLANGE + FLANGE_TO_TOOL
"""m, wrist pitch axis to the grasp origin (0.3133)."""
SHOULDER_HEIGHT = 0.2015
"""m, mounting plate to the shoulder axis."""

JOINT_LOWER = np.array([-3.0255, -0.1352, -2.2218, -2.0333, -2.9932])
"""rad, ROS joint limits (katana_description)."""
JOINT_UPPER = np.array([2.8911, 2.1686, 2.0542, 1.8761, 2.8710])
"""rad."""


@dataclass(frozen=True)
class MotorTable:
    """One motor's encoder geometry from the 6M180 configuration: ticks per revolution,
    encoder offset (ticks), KNI angle offset (rad), direction (±1), whether the ROS angle
    is the KNI angle − π."""

    ticks_per_rev: int
    encoder_offset: int
    angle_offset: float
    direction: int
    ros_shift: bool

    def kni_angle(self, encoder: float) -> float:
        """KNI angle (rad) of an encoder value (ticks)."""
        return self.angle_offset - (encoder - self.encoder_offset) * 2 * math.pi / (
            self.ticks_per_rev * self.direction)

    def encoder(self, kni_angle: float) -> float:
        """Encoder value (ticks, unrounded) of a KNI angle (rad)."""
        return self.encoder_offset + (self.angle_offset - kni_angle) * (
            self.ticks_per_rev * self.direction) / (2 * math.pi)


MOTORS = (
    MotorTable(51200, 31000, math.radians(6.65), 1, True),
    MotorTable(94976, -31000, math.radians(124.25), 1, False),
    MotorTable(81408, -31000, math.radians(52.7), -1, True),
    MotorTable(51200, 31000, math.radians(63.5), 1, True),
    MotorTable(51200, 31000, math.radians(8.5), 1, True),
    MotorTable(51200, 31000, math.radians(-123.2), 1, False),
)
"""Motors 1…6 (index 0…5; 5 is the gripper)."""

GRIPPER_MOTOR = 5
"""0-based index of the gripper motor."""
GRIPPER_OPEN_ENCODER = 31000
GRIPPER_CLOSED_ENCODER = -16768


def wrap(angle: ArrayLike) -> NDArray[np.float64]:
    """Angles wrapped to [−π, π)."""
    return (np.asarray(angle, dtype=float) + np.pi) % (2 * np.pi) - np.pi


def ros_from_kni(kni: ArrayLike) -> NDArray[np.float64]:
    """ROS joint angles (5,) of the first five KNI angles (rad)."""
    a = np.asarray(kni, dtype=float)[:5]
    shift = np.array([m.ros_shift for m in MOTORS[:5]])
    return np.where(shift, wrap(a - np.pi), a)


def joints_from_encoders(encoders: ArrayLike) -> NDArray[np.float64]:
    """ROS joint angles (5,) of motor encoders (≥ 5 values, ticks)."""
    enc = np.asarray(encoders, dtype=float)
    return ros_from_kni([m.kni_angle(e) for m, e in zip(MOTORS[:5], enc[:5], strict=True)])


def encoders_from_joints(q: ArrayLike) -> NDArray[np.float64]:
    """Encoder values (5,) of ROS joint angles (rad), on the branch inside the encoder range
    of the 6M180 (the one nearest the middle of the calibrated range)."""
    centres = np.array([6346.0, -12137.0, -2733.5, 14431.5, 6538.0])
    out = np.empty(5)
    for i, (m, a) in enumerate(zip(MOTORS[:5], np.asarray(q, float), strict=True)):
        kni = a + math.pi if m.ros_shift else a
        candidates = [m.encoder(kni + 2 * math.pi * k) for k in (-1, 0, 1)]
        out[i] = min(candidates, key=lambda e, c=centres[i]: abs(e - c))
    return out


def opening_from_encoder(encoder: float, max_opening: float = 0.050) -> float:
    """Gap between the pads (m) for a gripper encoder value (ticks), linear between
    closed (0) and open (``max_opening``), clipped to that range."""
    span = GRIPPER_OPEN_ENCODER - GRIPPER_CLOSED_ENCODER
    frac = (encoder - GRIPPER_CLOSED_ENCODER) / span
    return float(min(max(frac, 0.0), 1.0) * max_opening)


def encoder_from_opening(opening: float, max_opening: float = 0.050) -> int:
    """Gripper encoder (ticks) at which the pads are ``opening`` m apart."""
    frac = min(max(opening / max_opening, 0.0), 1.0)
    span = GRIPPER_OPEN_ENCODER - GRIPPER_CLOSED_ENCODER
    return round(GRIPPER_CLOSED_ENCODER + frac * span)


def forward(q: ArrayLike) -> NDArray[np.float64]:
    """Tool pose (4×4, arm frame A) of ROS joint angles q (5,), rad."""
    q1, q2, q3, q4, q5 = np.asarray(q, dtype=float)
    e1, e2 = q2, q2 + q3
    e3 = e2 - q4
    rho = UPPER_ARM * math.cos(e1) + FOREARM * math.cos(e2) + TOOL_LENGTH * math.cos(e3)
    z = UPPER_ARM * math.sin(e1) + FOREARM * math.sin(e2) + TOOL_LENGTH * math.sin(e3)
    c1, s1 = math.cos(q1), math.sin(q1)
    approach = np.array([math.cos(e3) * c1, math.cos(e3) * s1, math.sin(e3)])
    side = np.array([-s1, c1, 0.0])
    up = np.array([-math.sin(e3) * c1, -math.sin(e3) * s1, math.cos(e3)])
    c5, s5 = math.cos(q5), math.sin(q5)
    pose = np.eye(4)
    pose[:3, 0] = c5 * side - s5 * up
    pose[:3, 1] = c5 * up + s5 * side
    pose[:3, 2] = approach
    pose[:3, 3] = (rho * c1, rho * s1, z)
    return pose
